"""Rewards of the paper's Table 2 (numbered as in the table, see docs/physics.md).

r_t = r_terminal + r_constraint + r_process, where on the step that ends an episode the terminal
reward (+20 success, -20 crash, -15 timeout) replaces the step reward.

    rwd1: xi_edot edot / (e_norm sigma_norm) + xi_v v_net / u
    rwd2: xi_v v_net / u                      (directional progress only)
    rwd3: xi_edot edot / (e_norm sigma_norm)  (energy harvest only)
    rwd4: xi_e Delta e / e_norm + xi_d Delta d / l_c   (state changes over one decision)

with e_norm = m v_c^2 / 2, sigma_norm = v_c / delta_min, edot the shear harvest (W), v_net the
ground speed towards the target (m/s), Delta e the change of air-relative energy (J) and Delta d
the decrease of the distance to the target (m) over the decision. v_net / u is clipped to
+-v_ratio_clip. r_constraint = -xi_load (n - load_penalty_offset) where n > load_limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ds_sim.config import EnvConfig


@dataclass(frozen=True)
class RewardTerms:
    """Per-decision quantities the reward is made of, arrays of shape (B,), SI units."""

    harvest_rate: np.ndarray  # edot, W
    v_net: np.ndarray  # m/s
    airspeed: np.ndarray  # m/s
    energy_change: np.ndarray  # J over the decision
    progress: np.ndarray  # m closer to the target over the decision
    load_factor: np.ndarray  # n


class RewardFunction:
    """Step reward of one of Rwd.1-4 with the weights of ``config.weights``."""

    def __init__(self, config: EnvConfig) -> None:
        g = config.glider
        self.kind = config.reward
        self.w = config.weights
        e_norm = 0.5 * g.mass * g.v_c**2
        self.harvest_norm = e_norm * (g.v_c / self.w.delta_min)
        self.energy_norm = e_norm
        self.distance_norm = g.l_c

    def process_terms(self, t: RewardTerms) -> dict[str, np.ndarray]:
        """The weighted process terms of this reward, by name (``harvest`` and ``progress`` for
        Rwd.1-3, ``energy_change`` and ``distance_change`` for Rwd.4)."""
        w = self.w
        if self.kind == "rwd4":
            return {"energy_change": w.xi_e * t.energy_change / self.energy_norm,
                    "distance_change": w.xi_d * t.progress / self.distance_norm}
        terms: dict[str, np.ndarray] = {}
        if self.kind in ("rwd1", "rwd3"):
            terms["harvest"] = w.xi_edot * t.harvest_rate / self.harvest_norm
        if self.kind in ("rwd1", "rwd2"):
            ratio = np.clip(t.v_net / np.maximum(t.airspeed, 1e-6), -w.v_ratio_clip, w.v_ratio_clip)
            terms["progress"] = w.xi_v * ratio
        return terms

    def constraint(self, t: RewardTerms) -> np.ndarray:
        w = self.w
        excess = t.load_factor > w.load_limit
        return np.where(excess, -w.xi_load * (t.load_factor - w.load_penalty_offset), 0.0)

    def components(self, t: RewardTerms) -> dict[str, np.ndarray]:
        """The step reward's parts by name: the process terms and ``constraint``."""
        return {**self.process_terms(t), "constraint": self.constraint(t)}

    def step(self, components: dict[str, np.ndarray], success: np.ndarray, crash: np.ndarray,
             timeout: np.ndarray) -> np.ndarray:
        """Reward of one decision for each episode from its :meth:`components` (terminal rewards
        replace the step reward)."""
        process = sum((v for k, v in components.items() if k != "constraint"), np.zeros_like(success, dtype=float))
        reward = process + components["constraint"]
        reward = np.where(success, self.w.success, reward)
        reward = np.where(crash, self.w.crash, reward)
        return np.where(timeout & ~success & ~crash, self.w.timeout, reward)
