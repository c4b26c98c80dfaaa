"""The mission's referee: success, crash and timeout from the state stream, as the env judges.

:class:`MissionJudge` keeps its own :class:`ds_sim.batch.SoaringBatch` with the mission's episode
(same seed and reset options as the simulator's) for the target and the end conditions
(``SoaringBatch.end_conditions``), classified by the env's own rule
(:func:`ds_sim.outcomes.classify_end`); timeout after N decisions. The reset state is not judged (the env does not judge it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ds_msgs_py.topics import StateSample
from ds_sim.batch import SoaringBatch
from ds_sim.config import EnvConfig
from ds_sim.dynamics import energy
from ds_sim.outcomes import CRASH_REASONS, OUTCOMES, RUNNING, classify_end


@dataclass(frozen=True)
class Verdict:
    """How a mission ended: ``outcome`` success | crash | timeout, and why."""

    outcome: str
    reason: str
    time: float  # s
    decisions: int


class MissionJudge:
    """Judges one episode of ``config`` recreated from ``seed`` and reset ``options``."""

    def __init__(self, config: EnvConfig, seed: int, options: dict[str, Any] | None) -> None:
        self.config = config
        self.batch = SoaringBatch(config, 1)
        self.batch.seed([seed])
        self.batch.reset_slots(np.array([0]), options or None)
        self.k = config.glider.steps_per_decision
        self.initial_state = self.batch.episodes.state[:, 0].copy()
        self.initial_energy = float(energy(self.batch.episodes.state, config.glider)[0])

    @property
    def target(self) -> tuple[float, float]:
        """Target position (m, world) at t = 0."""
        return float(self.batch.episodes.target0[0, 0]), float(self.batch.episodes.target0[1, 0])

    @property
    def target_velocity(self) -> tuple[float, float]:
        """Target velocity (m/s, world); zero for a static target."""
        return float(self.batch.episodes.target_velocity[0, 0]), float(self.batch.episodes.target_velocity[1, 0])

    def target_at(self, seconds: float) -> tuple[float, float]:
        tx, ty = self.batch.target(np.array([seconds]))
        return float(tx[0]), float(ty[0])

    def distance(self, sample: StateSample) -> float:
        """Horizontal distance (m) from the bird to the target at the sample's time."""
        tx, ty = self.target_at(sample.time)
        return float(np.hypot(tx - sample.state[3], ty - sample.state[4]))

    def energy_gained(self, sample: StateSample) -> float:
        """Air-relative energy gained since the start, J."""
        return float(energy(sample.state[:, None], self.config.glider)[0]) - self.initial_energy

    def judge(self, sample: StateSample) -> Verdict | None:
        """The verdict after the physics step of ``sample``, or None while the flight goes on."""
        if sample.step == 0:
            return None
        b = self.batch
        b.episodes.state[:, 0] = sample.state
        b.episodes.time[0] = sample.time
        decisions = -(-sample.step // self.k)  # the decision under way counts, as in the env
        with np.errstate(invalid="ignore"):
            success, low, slow, steep, nonfinite = b.end_conditions()
            hit = bool(success[0] or low[0] or slow[0] or steep[0])  # classify only an ending (as the batch does)
            code, reason = (int(c[0]) for c in classify_end(success, low, slow, steep, nonfinite)) if hit else (RUNNING, 0)
        if code != RUNNING:
            return Verdict(str(OUTCOMES[code]), str(CRASH_REASONS[reason]), sample.time, decisions)
        if sample.step % self.k == 0 and decisions >= self.config.max_decisions:
            return Verdict("timeout", f"{self.config.max_decisions} decisions without reaching the target",
                           sample.time, decisions)
        return None
