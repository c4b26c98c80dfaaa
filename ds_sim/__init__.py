"""ds_sim: glider physics, wind fields and the DynamicSoaring-v0 Gymnasium environments.

``import ds_sim`` registers ``DynamicSoaring-v0`` (single env :class:`DynamicSoaringEnv`, native
batched env :class:`DynamicSoaringVectorEnv` through ``vector_entry_point``).
"""

from gymnasium.envs.registration import register, registry

from ds_sim.config import (
    EnvConfig,
    GliderParams,
    MovingTarget,
    RewardWeights,
    ScenarioRanges,
    WindModulation,
    make_config,
)
from ds_sim.env import DynamicSoaringEnv
from ds_sim.observations import OBSERVATION_SETS, ObservationSpec, observation_spec
from ds_sim.vector_env import DynamicSoaringVectorEnv

ENV_ID = "DynamicSoaring-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="ds_sim.env:DynamicSoaringEnv",
        vector_entry_point="ds_sim.vector_env:DynamicSoaringVectorEnv",
    )

__all__ = [
    "ENV_ID",
    "EnvConfig",
    "GliderParams",
    "MovingTarget",
    "RewardWeights",
    "ScenarioRanges",
    "WindModulation",
    "make_config",
    "DynamicSoaringEnv",
    "DynamicSoaringVectorEnv",
    "OBSERVATION_SETS",
    "ObservationSpec",
    "observation_spec",
]
