"""Training configuration: every hyperparameter named once, grouped in typed dataclasses.

A *profile* is a named :class:`TrainConfig`. ``paper`` is the paper's SAC recipe (Methods,
"Algorithm"); the others are the CPU-fast paths measured on this 2-core machine (see
docs/training.md for what each changes and why).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from ds_sim.config import EnvConfig, MovingTarget, RewardWeights, from_plain, make_config


@dataclass(frozen=True)
class EnvSettings:
    """The training environment (keyword arguments of ``DynamicSoaring-v0``) and its batch size."""

    observation_set: str = "E1"
    reward: str = "rwd1"
    num_envs: int = 1024
    z_min: float = 0.5
    max_decisions: int = 2000
    weak_wind_fraction: float = 0.3  # share of episodes with w_ref ~ weak_wind_range
    weak_wind_range: tuple[float, float] = (6.0, 10.0)
    psi_t_edge_fraction: float = 0.3  # share of episodes at the ends of the psi_t range
    psi_t_edge_width: float = 0.3
    far_target_fraction: float = 0.0  # share of static-target episodes with d_t ~ far_target_range (m)
    far_target_range: tuple[float, float] = (300.0, 800.0)
    # reward weights of the harvest and progress terms (ds_sim.config.RewardWeights); on the
    # shipped policy's flights the harvest term at xi_edot = 0.02 is ~1/270 of the progress term
    # (scripts/reward_terms.py), at 5.0 about equal
    xi_edot: float = 0.02
    xi_v: float = 0.05
    # how the observation is normalised (ds_sim.observations) and the std of the Gaussian noise
    # added to the normalised training observation (a robustness aid; evaluation is noise-free)
    obs_scaling: str = "magnitude"
    obs_noise: float = 0.0
    # share of training episodes whose target moves (speed, heading from the start-to-target
    # bearing, uniform in the ranges; a robustness aid, 0: static targets only as in the paper)
    moving_target_fraction: float = 0.0
    moving_target_speed: tuple[float, float] = (0.0, 16.0)
    moving_target_heading_deg: tuple[float, float] = (-180.0, 180.0)
    # the observation noise and the moving targets apply from this fraction of the run on (0: from
    # the start); before it the training episodes are clean and static
    aids_from: float = 0.0


# EnvSettings fields that, when > 0, put tests the paper keeps out of distribution (far and
# moving targets, observation noise) into the training distribution
OUTSIDE_PAPER_DISTRIBUTION = ("far_target_fraction", "moving_target_fraction", "obs_noise")


@dataclass(frozen=True)
class CurriculumConfig:
    """psi_t range: start at ``start_deg``, widen by ``step_deg`` on each side whenever the
    success rate over the last ``window`` uniformly sampled episodes of the stage reaches
    ``threshold``, up to ``final_deg``."""

    start_deg: tuple[float, float] = (80.0, 100.0)
    final_deg: tuple[float, float] = (-20.0, 200.0)
    step_deg: float = 10.0
    threshold: float = 0.8
    window: int = 2000


@dataclass(frozen=True)
class NetworkConfig:
    """MLP sizes and activation; ``log_std_min`` floors the Gaussian's log std (PPO)."""

    actor_hidden: tuple[int, ...] = (128, 128)
    critic_hidden: tuple[int, ...] = (128, 128)
    activation: str = "tanh"  # tanh | leaky_relu (slope 0.01)
    log_std_init: float = -0.5
    log_std_min: float = -2.5


@dataclass(frozen=True)
class PPOConfig:
    """Clipped-objective PPO with GAE over the batched env (CleanRL-style)."""

    rollout_steps: int = 64  # T decisions per env per iteration
    epochs: int = 4
    minibatch_size: int = 4096
    learning_rate: float = 3e-4
    final_learning_rate: float = 3e-5  # linear anneal over total_steps
    gamma: float = 0.995
    gae_lambda: float = 0.95
    # a longer horizon for the rest of the run once this fraction of total_steps is done (1: never);
    # flights take ~550 decisions and 0.995^550 = 6 %: the success reward is invisible at first
    long_horizon_from: float = 1.0
    gamma_long: float = 0.999
    gae_lambda_long: float = 0.98
    clip_coef: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.001
    max_grad_norm: float = 0.5
    normalize_returns: bool = True


@dataclass(frozen=True)
class SACConfig:
    """Soft actor-critic with twin critics, tanh-squashed Gaussian actor, automatic alpha."""

    buffer_size: int = 1_000_000
    batch_size: int = 256
    learning_rate: float = 3e-4
    weight_decay: float = 0.0
    max_grad_norm: float = 0.0  # 0: no clipping
    gamma: float = 0.995
    # a longer horizon from this fraction of the run on (1: never); what lifted the first SAC
    # policy from 92.6 % to 96.2 % as a second stage
    long_horizon_from: float = 1.0
    gamma_long: float = 0.998
    # the actor's and critics' learning rate falls linearly to final_learning_rate over the run's
    # last (1 - anneal_from) share (1: constant, as in the paper)
    anneal_from: float = 1.0
    final_learning_rate: float = 3e-5
    tau: float = 0.005
    target_entropy: float = -2.0
    initial_alpha: float = 0.2
    updates_per_env_step: float = 2.0  # gradient updates per vector step
    warmup_steps: int = 20_000  # random actions before learning (environment steps)


# settings that must be > 0 (every number of every section must be finite; the others >= 0
# where a negative value means nothing: seeds, budgets, step counts)
POSITIVE_SETTINGS = {
    "": ("total_steps", "threads", "eval_every_steps", "eval_episodes", "checkpoint_every_steps"),
    "env.": ("num_envs", "max_decisions"),
    "curriculum.": ("window",),
    "network.": ("actor_hidden", "critic_hidden"),
    "ppo.": ("rollout_steps", "epochs", "minibatch_size", "learning_rate", "final_learning_rate", "gamma",
             "gae_lambda", "gamma_long", "gae_lambda_long"),
    "sac.": ("buffer_size", "batch_size", "learning_rate", "final_learning_rate", "gamma", "gamma_long", "tau",
             "updates_per_env_step"),
}
NON_NEGATIVE_SETTINGS = {"": ("stop_at_steps", "budget_minutes", "seed", "training_sr_fraction", "log_every_seconds"),
                         "sac.": ("warmup_steps", "weight_decay", "max_grad_norm"),
                         "ppo.": ("max_grad_norm", "entropy_coef", "value_coef", "clip_coef")}


def _check_numbers(section: Any, where: str) -> None:
    """Raise ``ValueError`` naming the first setting of ``section`` (prefix ``where``) that is not
    finite, or not > 0 / >= 0 where :data:`POSITIVE_SETTINGS` / :data:`NON_NEGATIVE_SETTINGS` say so."""
    for f in fields(section):
        value = getattr(section, f.name)
        numbers = [v for v in (value if isinstance(value, tuple) else (value,))
                   if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"{where}{f.name} must be finite, got {value!r}")
        if f.name in POSITIVE_SETTINGS.get(where, ()) and not (numbers and all(v > 0 for v in numbers)):
            raise ValueError(f"{where}{f.name} must be > 0, got {value!r}")
        if f.name in NON_NEGATIVE_SETTINGS.get(where, ()) and not all(v >= 0 for v in numbers):
            raise ValueError(f"{where}{f.name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    algorithm: str = "ppo"  # ppo | sac
    total_steps: int = 60_000_000  # environment decision steps
    stop_at_steps: int = 0  # >0: checkpoint and pause there (resume later with --resume)
    budget_minutes: float = 0.0  # >0: the run ends after this much training time (or total_steps)
    budget_clock: str = "wall"  # wall | cpu: the process's CPU time, immune to pauses and other load (sweeps)
    seed: int = 1
    threads: int = 1
    device: str = "auto"  # networks and updates: auto (CUDA when available) | cpu | cuda[:N]; the simulator is on the CPU
    env: EnvSettings = field(default_factory=EnvSettings)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    eval_every_steps: int = 2_000_000
    eval_episodes: int = 1000
    eval_seed: int = 900_000  # selection seeds; the final report uses others
    checkpoint_every_steps: int = 5_000_000
    # the paper's protocol: policy files exported at these fractions of total_steps (its Test SR
    # averages five fixed late checkpoints); Training SR counts the episodes that end in the last
    # training_sr_fraction of the steps
    snapshot_fractions: tuple[float, ...] = (0.8, 0.85, 0.9, 0.95, 1.0)
    training_sr_fraction: float = 0.25
    log_every_seconds: float = 30.0
    tensorboard: bool = True  # event files next to log.csv (tensorboard --logdir runs)

    def __post_init__(self) -> None:
        if self.algorithm not in ("ppo", "sac"):
            raise ValueError(f"algorithm must be ppo or sac, got {self.algorithm!r}")
        if self.budget_clock not in ("wall", "cpu"):
            raise ValueError(f"budget_clock must be wall or cpu, got {self.budget_clock!r}")
        for where, section in (("", self), ("env.", self.env), ("curriculum.", self.curriculum),
                               ("network.", self.network), ("ppo.", self.ppo), ("sac.", self.sac)):
            _check_numbers(section, where)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _sac_paper() -> TrainConfig:
    return TrainConfig(
        algorithm="sac",
        total_steps=200_000_000,
        env=EnvSettings(num_envs=64, weak_wind_fraction=0.0, psi_t_edge_fraction=0.0),
        curriculum=CurriculumConfig(window=300),
        network=NetworkConfig(actor_hidden=(512, 512, 512), critic_hidden=(512, 512, 512),
                              activation="leaky_relu"),
        sac=SACConfig(batch_size=4096, learning_rate=3e-5, weight_decay=1e-5, max_grad_norm=0.5,
                      updates_per_env_step=1.0),
    )


def _sac_default() -> TrainConfig:
    """The shipped default's recipe: the 2-core SAC (below) in one run, gamma 0.995 while the
    curriculum widens and 0.998 from 40 % of the run, and a fifth of the targets moving (up to
    16 m/s, any heading) from half-way. No observation noise: sigma = 0.1 on the training
    observation, from the start or from half-way, broke SAC training; 2x128 networks, half the
    update time, learned slower per minute (docs/training.md)."""
    return TrainConfig(
        algorithm="sac",
        total_steps=16_000_000,
        budget_minutes=175.0,
        env=EnvSettings(num_envs=64, moving_target_fraction=0.2, aids_from=0.5),
        curriculum=CurriculumConfig(window=300),
        network=NetworkConfig(actor_hidden=(256, 256), critic_hidden=(256, 256), activation="leaky_relu"),
        sac=SACConfig(long_horizon_from=0.4),
        eval_every_steps=1_000_000,
        checkpoint_every_steps=500_000,
    )


def _sac_two_cores() -> TrainConfig:
    """SAC sized for 2 CPU cores: 64 envs, 2x256 Leaky ReLU, batch 256, 10 M steps."""
    return TrainConfig(
        algorithm="sac",
        total_steps=10_000_000,
        env=EnvSettings(num_envs=64),
        curriculum=CurriculumConfig(window=300),
        network=NetworkConfig(actor_hidden=(256, 256), critic_hidden=(256, 256), activation="leaky_relu"),
        eval_every_steps=250_000,
        checkpoint_every_steps=500_000,
    )


PROFILES: dict[str, TrainConfig] = {
    # The one-run SAC recipe meant to become the shipped default ("default" names the shipped policy only).
    "sac_recipe": _sac_default(),
    # The CPU-fast default: PPO over 1024 batched envs with weak-wind and edge oversampling.
    "ppo": TrainConfig(),
    # The fast recipe, one run: PPO with gamma 0.995 while the curriculum widens, then gamma 0.999
    # and GAE lambda 0.98 (what lifted the shipped PPO policy from 94 % to 97.7 %), weak wind and
    # the psi_t ends sampled harder, a tenth of the static targets at 300-900 m, a fifth of the
    # targets moving from half-way, the learning rate annealed to 1e-5.
    "fast": TrainConfig(
        total_steps=150_000_000,
        threads=2,  # alone on the 2 cores it ran at ~63-70 k steps/s (docs/performance.md)
        env=EnvSettings(weak_wind_fraction=0.4, psi_t_edge_fraction=0.5, far_target_fraction=0.1,
                        far_target_range=(300.0, 900.0), moving_target_fraction=0.2, aids_from=0.5),
        ppo=PPOConfig(final_learning_rate=1e-5, long_horizon_from=0.2),
    ),
    # The paper track (the ablation studies and paper.pt): the fast recipe on the paper's distribution
    # only (static targets at 512 m, no observation noise, no far or moving targets) and one thread
    # (two trials share the two cores). Weak wind and the psi_t ends are sampled harder, a
    # re-weighting inside the paper's own distribution that the cards name. 80 M steps (the studies'
    # --budget-steps): the aid-free fast run that reached 94.1 % had 78.8 M. The selection evaluation
    # runs every 10 M steps, not 2 M: at 2 M it took 12.7 % of a trial's CPU (docs/performance.md),
    # and the paper's protocol scores the late snapshots, not the selected file.
    "paper_track": TrainConfig(
        total_steps=80_000_000,
        eval_every_steps=10_000_000,
        env=EnvSettings(weak_wind_fraction=0.4, psi_t_edge_fraction=0.5),
        ppo=PPOConfig(final_learning_rate=1e-5, long_horizon_from=0.2),
    ),
    # SAC on the paper track (the algorithm study): the 2-core SAC recipe with its gamma switch to
    # 0.998 from 40 % of the run, no training aids.
    "paper_track_sac": replace(_sac_two_cores(), total_steps=60_000_000, sac=SACConfig(long_horizon_from=0.4),
                               eval_every_steps=1_000_000),
    # Fine-tuning stage: full psi_t range, bigger batches, lower annealed learning rate.
    "ppo_finetune": TrainConfig(
        total_steps=50_000_000,
        curriculum=CurriculumConfig(start_deg=(-20.0, 200.0)),
        ppo=PPOConfig(rollout_steps=128, minibatch_size=8192, learning_rate=1e-4, final_learning_rate=1e-5),
    ),
    # SAC sized for 2 CPU cores: 64 envs, 2x256 Leaky ReLU, batch 256.
    "sac": _sac_two_cores(),
    # The paper's SAC recipe (Methods, "Algorithm"): meant for a GPU cluster.
    "paper": _sac_paper(),
    # A few seconds of training, for tests and smoke runs.
    "tiny": TrainConfig(
        total_steps=40_000,
        env=EnvSettings(num_envs=64),
        ppo=PPOConfig(rollout_steps=32, minibatch_size=512, epochs=2),
        sac=SACConfig(batch_size=64, warmup_steps=500, buffer_size=20_000),
        network=NetworkConfig(actor_hidden=(32, 32), critic_hidden=(32, 32)),
        eval_every_steps=20_000,
        eval_episodes=32,
        checkpoint_every_steps=20_000,
    ),
}


def training_aids(settings: EnvSettings) -> tuple[float, MovingTarget | None]:
    """(observation noise std, moving-target share) of the training episodes once the aids apply."""
    moving = None if settings.moving_target_fraction <= 0 else MovingTarget(
        settings.moving_target_speed, settings.moving_target_heading_deg, settings.moving_target_fraction)
    return settings.obs_noise, moving


def training_env_config(settings: EnvSettings, psi_t_range: tuple[float, float], aids: bool = True) -> EnvConfig:
    """The env the agent trains in (oversampling shares included; with ``aids``, the observation
    noise and moving targets of :func:`training_aids`)."""
    obs_noise, moving = training_aids(settings) if aids else (0.0, None)
    return make_config(
        observation_set=settings.observation_set,
        reward=settings.reward,
        z_min=settings.z_min,
        max_decisions=settings.max_decisions,
        psi_t_range_deg=psi_t_range,
        weak_wind_fraction=settings.weak_wind_fraction,
        weak_wind_range=settings.weak_wind_range,
        psi_t_edge_fraction=settings.psi_t_edge_fraction,
        psi_t_edge_width=settings.psi_t_edge_width,
        far_target_fraction=settings.far_target_fraction,
        far_target_range=settings.far_target_range,
        weights=_weights(settings),
        obs_scaling=settings.obs_scaling,
        obs_noise=obs_noise,
        moving_target=moving,
    )


def test_env_config(settings: EnvSettings) -> EnvConfig:
    """The paper's test distribution for the trained observation set and reward."""
    return make_config(observation_set=settings.observation_set, reward=settings.reward,
                       z_min=settings.z_min, max_decisions=settings.max_decisions, weights=_weights(settings),
                       obs_scaling=settings.obs_scaling)


def _weights(settings: EnvSettings) -> RewardWeights:
    return RewardWeights(xi_edot=settings.xi_edot, xi_v=settings.xi_v)


def _coerce(template: Any, text: str) -> Any:
    if isinstance(template, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"expected true/false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(template, int):
        return int(float(text))
    if isinstance(template, float):
        return float(text)
    if isinstance(template, tuple):
        parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
        kind = type(template[0]) if template else float
        return tuple(kind(float(p)) if kind is int else kind(p) for p in parts)
    return text


def apply_overrides(config: TrainConfig, overrides: list[str]) -> TrainConfig:
    """Apply ``section.field=value`` (or ``field=value``) strings; unknown names raise ValueError."""
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like name=value (e.g. ppo.learning_rate=1e-4)")
        name, text = item.split("=", 1)
        path = name.strip().split(".")
        if len(path) == 1:
            if path[0] not in {f.name for f in fields(TrainConfig)}:
                raise ValueError(f"unknown setting {name!r}; top-level: {[f.name for f in fields(TrainConfig)]}")
            config = replace(config, **{path[0]: _coerce(getattr(config, path[0]), text)})
        elif len(path) == 2:
            section = getattr(config, path[0], None)
            if section is None or not hasattr(section, "__dataclass_fields__"):
                raise ValueError(f"unknown section {path[0]!r} in override {item!r}")
            if path[1] not in section.__dataclass_fields__:
                raise ValueError(f"unknown setting {name!r}; {path[0]} has {list(section.__dataclass_fields__)}")
            value = _coerce(getattr(section, path[1]), text)
            config = replace(config, **{path[0]: replace(section, **{path[1]: value})})
        else:
            raise ValueError(f"override {item!r}: at most one dot")
    return config


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of :meth:`TrainConfig.to_dict` (for checkpoints); ``ValueError`` for keys that no
    setting has (:func:`ds_sim.config.from_plain` for each section)."""
    sections = {"env": EnvSettings, "curriculum": CurriculumConfig, "network": NetworkConfig,
                "ppo": PPOConfig, "sac": SACConfig}
    top = {key: tuple(value) if isinstance(value, list) else value for key, value in data.items() if key not in sections}
    return from_plain(TrainConfig, {**top, **{key: from_plain(cls, data[key], f"training config {key}")
                                              for key, cls in sections.items() if key in data}}, "training config")


# The shipped PPO policy (ppo.pt, the default before the SAC one): five PPO stages, each starting
# from the previous one's networks
# (``scripts/train_ppo_policy.py`` runs them; stage name -> (profile, overrides)).
PPO_POLICY_STAGES: dict[str, tuple[str, list[str]]] = {
    "a": ("ppo", []),
    "b": ("ppo_finetune", []),
    "c": ("ppo_finetune", ["total_steps=25000000", "ppo.entropy_coef=0", "network.log_std_min=-3",
                           "ppo.learning_rate=5e-5", "ppo.final_learning_rate=5e-6",
                           "env.weak_wind_fraction=0.2", "env.psi_t_edge_fraction=0.2"]),
    # the weak spot after c: downwind targets in weak wind; sample the ends and weak wind harder
    "d": ("ppo_finetune", ["total_steps=40000000", "ppo.entropy_coef=0", "network.log_std_min=-3",
                           "ppo.learning_rate=3e-5", "ppo.final_learning_rate=3e-6",
                           "env.weak_wind_fraction=0.4", "env.psi_t_edge_fraction=0.5"]),
    # b-d plateaued at ~94 %: the last failures are slow energy bleed-outs on ~550-decision flights,
    # which gamma 0.995 (horizon ~200 decisions) cannot see; gamma 0.999 and lambda 0.98 can
    "e": ("ppo_finetune", ["total_steps=80000000", "ppo.gamma=0.999", "ppo.gae_lambda=0.98",
                           "env.weak_wind_fraction=0.4", "env.psi_t_edge_fraction=0.5"]),
}


def stage_command(root: str, name: str, resume: bool = False) -> list[str]:
    """The ``python -m ds_policy.train`` arguments of stage ``name`` under run root ``root``."""
    profile, overrides = PPO_POLICY_STAGES[name]
    names = list(PPO_POLICY_STAGES)
    command = ["--config", profile, "--run-dir", f"{root}/{name}"]
    if resume:
        command.append("--resume")
    elif names.index(name) > 0:
        command += ["--init-from", f"{root}/{names[names.index(name) - 1]}/last.ckpt"]
    return command + overrides



# The paper's ablations (Tables 1, 2 and S1): study -> configuration name -> overrides of the
# study's profile (names as in the paper; ``python -m ds_mission.sweep --study NAME`` runs one).
# E4_sincos is not the paper's: E4 with its wind angle as sine and cosine (ds_sim.observations).
STUDIES: dict[str, dict[str, list[str]]] = {
    "obs": {name: [f"env.observation_set={name}"] for name in ("E1", "E2", "E3", "E4", "G1", "E0", "E0'", "E4_sincos")},
    # xi_edot = 5 makes the harvest term as large as the progress term (docs/training.md); Rwd.1 at
    # the project's first weight (0.02), where it is nearly Rwd.2, is the observation study's E1
    "reward": {name: [f"env.reward={name}", "env.xi_edot=5"] for name in ("rwd1", "rwd2", "rwd3", "rwd4")},
    # the discount: the paper's constant 0.995 against the paper track's switch to 0.999 (from 20 % of
    # the run), which is the observation study's E1 (the report shows that row beside this one)
    "gamma": {"0.995 constant": ["ppo.long_horizon_from=1.0"]},
    # the paper's algorithm on the paper track (profile paper_track_sac, STUDY_PROFILES)
    "algorithm": {"sac": []},
    "arch": {
        "512x512x512": ["network.actor_hidden=(512,512,512)", "network.critic_hidden=(512,512,512)"],
        "512x512": ["network.actor_hidden=(512,512)", "network.critic_hidden=(512,512)"],
        "256x256x256": ["network.actor_hidden=(256,256,256)", "network.critic_hidden=(256,256,256)"],
        "128x128": ["network.actor_hidden=(128,128)", "network.critic_hidden=(128,128)"],
    },
}

# The profiles of the paper track: the paper's distribution by the paper's protocol (docs/training.md).
PAPER_TRACK_PROFILES = ("paper_track", "paper_track_sac")

# Configurations of a study that train with another profile than the sweep's (study -> name -> profile).
STUDY_PROFILES: dict[str, dict[str, str]] = {"algorithm": {"sac": "paper_track_sac"}}
