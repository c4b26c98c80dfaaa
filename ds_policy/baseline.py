"""A hand-written reference controller: glide towards the target, no soaring.

For E1 observations (dx_e, dy_e first; any scaling): bank phi = 80 deg * clip(gain *
atan2(dy_e, dx_e) / pi, +-max_bank_fraction) turns towards the target, C_L is held constant.
It is what a policy must beat, and a deterministic stand-in for a trained policy in tests
(exportable with :func:`ds_policy.export_policy`).
"""

from __future__ import annotations

import math

import numpy as np
import torch


class SteerToTarget(torch.nn.Module):
    """obs (B, n) float32 -> actions (B, 2) in [-1, 1]; see the module docstring."""

    def __init__(self, gain: float = 3.0, max_bank_fraction: float = 0.6, lift_action: float = 0.4) -> None:
        super().__init__()
        self.gain = gain
        self.max_bank_fraction = max_bank_fraction
        self.lift_action = lift_action  # C_L = -0.2 + 0.85 (a + 1); 0.4 -> C_L = 0.99

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        bearing = torch.atan2(obs[:, 1], obs[:, 0])
        bank = torch.clamp(self.gain * bearing / math.pi, -self.max_bank_fraction, self.max_bank_fraction)
        lift = torch.full_like(bank, self.lift_action)
        return torch.stack([bank, lift], dim=1)


def baseline_policy(module: SteerToTarget | None = None):
    """The controller as a numpy callable (B, n) -> (B, 2)."""
    net = (module or SteerToTarget()).eval()

    def steer_to_target(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy()

    return steer_to_target
