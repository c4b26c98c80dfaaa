"""How an episode ends: outcome and crash-reason codes (int8 per episode), their names, and the
one rule that classifies an episode's end from its state (used by the batch and the mission
judge; the compiled kernel of :mod:`ds_sim.kernel` mirrors it, tests/test_kernel.py checks that).

Checked after every physics step: **success** when the bird is within the target radius
(horizontal distance), else **crash** when z < z_min, u <= u_min or |theta| >= theta_limit (NaN
fails every comparison, so a non-finite u, theta or z is a crash; psi, x and y cannot turn
non-finite while those stay finite); the reason is the first of non-finite state, altitude,
airspeed, flight-path angle that holds.
**Timeout** is the batch's: N decisions without either.
"""

from __future__ import annotations

import numpy as np

RUNNING, SUCCESS, CRASH, TIMEOUT = 0, 1, 2, 3
OUTCOME_NAMES = ("success", "crash", "timeout")
OUTCOMES = np.array(["", *OUTCOME_NAMES])  # indexed by code

NO_REASON, ALTITUDE, AIRSPEED, STEEP, NONFINITE = 0, 1, 2, 3, 4
CRASH_REASONS = np.array(
    ["", "altitude below z_min", "airspeed at or below u_min", "flight-path angle beyond theta_limit", "non-finite state"]
)


def end_conditions(
    state: np.ndarray, target_x: np.ndarray, target_y: np.ndarray, radius2: float, z_min: float, u_min: float,
    theta_limit: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Masks (success, below z_min, airspeed <= u_min, |theta| >= theta_limit, non-finite) of
    states (6, B) [u, theta, psi, x, y, z] with targets at (target_x, target_y) m, squared
    success radius ``radius2`` m^2, limits in m, m/s and rad. Non-finite is only looked at where
    it can matter, in states that are low, slow or steep (it names a crash's reason); elsewhere
    it is False."""
    dx, dy = target_x - state[3], target_y - state[4]
    success = dx * dx + dy * dy <= radius2
    low = ~(state[5] >= z_min)
    slow = ~(state[0] > u_min)
    steep = ~(np.abs(state[1]) < theta_limit)
    candidates = low | slow | steep
    nonfinite = np.zeros(candidates.shape, dtype=bool)
    if candidates.any():
        nonfinite[candidates] = ~np.isfinite(state[:, candidates]).all(axis=0)
    return success, low, slow, steep, nonfinite


def classify_end(
    success: np.ndarray, low: np.ndarray, slow: np.ndarray, steep: np.ndarray, nonfinite: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(outcome code, crash reason code) int8 arrays from the masks of :func:`end_conditions`:
    success before crash; a crash's reason is non-finite, else altitude, else airspeed, else steep."""
    crash = ~success & (low | slow | steep)
    code = np.where(success, SUCCESS, np.where(crash, CRASH, RUNNING)).astype(np.int8)
    reason = np.select([~crash, nonfinite, low, slow], [NO_REASON, NONFINITE, ALTITUDE, AIRSPEED], STEEP)
    return code, reason.astype(np.int8)
