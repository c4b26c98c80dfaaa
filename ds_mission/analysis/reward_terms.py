"""How large each reward term is on real flights: the check behind the reward weights.

The paper gives no values for xi_edot and xi_v. With weights where one term is orders of
magnitude below the other, Rwd.1 (both terms) is in effect Rwd.2 (progress only) and the reward
ablation says nothing. :func:`reward_term_magnitudes` flies a policy over missions of a config
and returns, per term of that config's reward, its mean, mean absolute value and std per
decision (the weighted terms, as the reward adds them; terminal rewards apart).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ds_sim.config import EnvConfig
from ds_sim.rollout import Policy, run_batch


def reward_term_magnitudes(policy: Policy, config: EnvConfig, episodes: int, seed: int = 0) -> dict[str, dict[str, float]]:
    """``{term: {"mean", "mean_abs", "std"}}`` over every decision of ``episodes`` flights."""
    collected: dict[str, list[np.ndarray]] = {}

    def collect(index: np.ndarray, result: dict[str, Any]) -> None:
        for name, values in result["info"]["reward_terms"].items():
            collected.setdefault(name, []).append(values[index])

    run_batch(policy, config, list(range(seed, seed + episodes)), observer=collect)
    out = {}
    for name, parts in collected.items():
        values = np.concatenate(parts)
        out[name] = {"mean": float(values.mean()), "mean_abs": float(np.abs(values).mean()), "std": float(values.std())}
    return out
