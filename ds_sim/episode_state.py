"""The per-episode arrays of a batch of B episodes, as plain data.

Everything a :class:`ds_sim.batch.SoaringBatch` needs to go on from a decision boundary lives
here or in the episodes' random generators; the wind and kinematics at the state are functions
of it and are recomputed, never stored. Units: SI, radians, Earth frame (x, y horizontal, z up).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ds_sim.scenario import Scenario
from ds_sim.wind import WindParams


@dataclass
class EpisodeState:
    """Arrays over the B episode slots (``state`` (6, B), ``target0`` and ``target_velocity``
    (2, B), the rest (B,))."""

    state: np.ndarray  # [u m/s, theta rad, psi rad, x m, y m, z m]
    wind_params: WindParams
    psi_t: np.ndarray  # rad, target direction relative to the wind
    target0: np.ndarray  # m, target position at t = 0
    target_velocity: np.ndarray  # m/s
    time: np.ndarray  # s since the episode's reset
    decisions: np.ndarray  # int64, decisions taken
    bank: np.ndarray  # rad, held bank angle
    lift_coefficient: np.ndarray  # held C_L
    episode: np.ndarray  # int64, episodes started in the slot since seeding, minus one
    clipped_actions: np.ndarray  # int64, actions of this episode outside [-1, 1]
    last_clipped: np.ndarray  # bool, the last action was outside [-1, 1]
    oversampled: np.ndarray  # bool, drawn from the weak-wind or psi_t-edge share

    @classmethod
    def empty(cls, n: int) -> "EpisodeState":
        zeros = np.zeros(n)
        return cls(np.zeros((6, n)), WindParams(zeros.copy(), np.ones(n), zeros.copy(), zeros.copy()), zeros.copy(),
                   np.zeros((2, n)), np.zeros((2, n)), zeros.copy(), np.zeros(n, dtype=np.int64), zeros.copy(),
                   zeros.copy(), np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.int64),
                   np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))

    def install(self, index: np.ndarray, sc: Scenario) -> None:
        """Start the missions ``sc`` in the slots ``index``."""
        self.state[:, index] = sc.state
        self.wind_params.assign(index, sc.wind)
        self.psi_t[index] = sc.psi_t
        self.target0[0, index], self.target0[1, index] = sc.target_x, sc.target_y
        self.target_velocity[0, index], self.target_velocity[1, index] = sc.target_vx, sc.target_vy
        self.time[index] = 0.0
        self.decisions[index] = 0
        self.bank[index] = sc.bank
        self.lift_coefficient[index] = sc.lift_coefficient
        self.episode[index] += 1
        self.clipped_actions[index] = 0
        self.oversampled[index] = sc.oversampled

    def to_dict(self) -> dict[str, Any]:
        """Copies of the arrays (the wind parameters as a dict of arrays)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = ({k: getattr(value, k).copy() for k in ("w_ref", "delta", "z0", "psi_w")}
                           if isinstance(value, WindParams) else value.copy())
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "EpisodeState":
        """Inverse of :meth:`to_dict`; missing or unknown fields raise ``ValueError``."""
        names = {f.name for f in fields(cls)}
        if set(data) != names:
            raise ValueError(f"episode state fields {sorted(data)} do not match {sorted(names)}")
        values = {k: np.array(v) for k, v in data.items() if k != "wind_params"}
        wind = data["wind_params"]
        return cls(wind_params=WindParams(*(np.array(wind[k], dtype=float) for k in ("w_ref", "delta", "z0", "psi_w"))),
                   **values)
