"""Compiled physics for the logistic shear layer: n Euler steps of every episode in one call.

The numpy path (``ds_sim.dynamics.euler_step`` over arrays) spends its time in temporaries and
in numpy's float64 trigonometry (scalar libm, ~8 ns a value here). This kernel runs the same
equations with numba in two loops per physics step: a branch-free loop over the episodes that
the compiler vectorises (4 episodes per AVX2 instruction), and a scalar loop for the end
conditions. Figures in docs/performance.md.

Same source, same numbers: the elementwise functions of ``ds_sim.dynamics``
(``ground_velocity``, ``felt_rate_components``, ``flight_path_rates``) and
``ds_sim.wind.logistic_profile`` are compiled here as they are. Two things differ from the
numpy path, each by an ulp or a few: ``exp`` is libm's where numpy has its own, and cos/sin of
theta and psi are carried from step to step by the angle-addition formulas (``_turned``)
instead of being recomputed (the carried values start each decision from numpy's exact ones,
``SoaringBatch.begin_decision``). tests/test_kernel.py bounds the difference.

Episode end mirrors :func:`ds_sim.outcomes.classify_end` (tests/test_kernel.py checks that they
agree): after every step, success within the target radius, else crash below z_min, at or
below u_min or beyond theta_limit (NaN fails each comparison), with the reason of the first that
holds of non-finite state, altitude, airspeed, steep. An episode that ended, or whose ``code`` was
already non-zero, stays where it is.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ds_sim.dynamics import felt_rate_components, flight_path_rates, ground_velocity
from ds_sim.outcomes import AIRSPEED, ALTITUDE, CRASH, NONFINITE, RUNNING, STEEP, SUCCESS
from ds_sim.wind import logistic_profile

_ground_velocity = njit(ground_velocity, inline="always", error_model="numpy")
_felt_rate_components = njit(felt_rate_components, inline="always", error_model="numpy")
_flight_path_rates = njit(flight_path_rates, inline="always", error_model="numpy")
_logistic_profile = njit(logistic_profile, inline="always", error_model="numpy")

SMALL_TURN = 0.05  # rad: angle steps below this use the series of _turned, larger ones libm
# Taylor coefficients of cos (d^0 .. d^10) and sin / d (d^0 .. d^8) in powers of d^2
_COS = (1.0, -1.0 / 2, 1.0 / 24, -1.0 / 720, 1.0 / 40320, -1.0 / 3628800)
_SIN = (1.0, -1.0 / 6, 1.0 / 120, -1.0 / 5040, 1.0 / 362880)


@njit(inline="always")
def _turned(cosine: float, sine: float, step: float) -> tuple[float, float]:
    """(cos, sin) of a + ``step`` (rad) from (cos a, sin a): the angle-addition formulas with
    the Taylor series of cos(step) and sin(step) to the 10th and 9th order, whose next terms
    are below 1e-20 for |step| < SMALL_TURN."""
    d2 = step * step
    cos_step = _COS[0] + d2 * (_COS[1] + d2 * (_COS[2] + d2 * (_COS[3] + d2 * (_COS[4] + d2 * _COS[5]))))
    sin_step = step * (_SIN[0] + d2 * (_SIN[1] + d2 * (_SIN[2] + d2 * (_SIN[3] + d2 * _SIN[4]))))
    return cosine * cos_step - sine * sin_step, sine * cos_step + cosine * sin_step


@njit(cache=True, error_model="numpy")
def advance_logistic(
    state: np.ndarray,  # (6, B) [u, theta, psi, x, y, z], updated in place
    time: np.ndarray,  # (B,) s, updated in place
    code: np.ndarray,  # (B,) int8: RUNNING, SUCCESS or CRASH, updated in place
    reason: np.ndarray,  # (B,) int8 crash reason (ds_sim.outcomes), updated in place
    trig: np.ndarray,  # (4, B) cos theta, sin theta, cos psi, sin psi of the state, updated in place
    lift_vertical: np.ndarray,  # (B,) 1/m, see ds_sim.dynamics.AeroControls
    lift_side: np.ndarray,
    drag: np.ndarray,
    w_ref: np.ndarray,  # (B,) wind parameters of ds_sim.wind.WindParams
    delta: np.ndarray,
    z0: np.ndarray,
    cos_psi_w: np.ndarray,
    sin_psi_w: np.ndarray,
    target0: np.ndarray,  # (2, B) m, target position at t = 0
    target_velocity: np.ndarray,  # (2, B) m/s
    gravity: float,
    dt: float,
    steps: int,
    z_min: float,
    u_min: float,
    theta_limit: float,  # rad
    radius2: float,  # m^2, squared success radius
) -> None:
    """Advance every running episode ``steps`` Euler steps of ``dt`` seconds."""
    n = state.shape[1]
    # The vectorised loop steps every episode in place and those that had ended are put back
    # after it. (It reads and writes no other arrays: with more, the compiler's run-time overlap
    # checks pass its limit and it stops vectorising.)
    frozen, saved, count = np.empty(n, np.int64), np.empty((10, n)), 0
    for i in range(n):
        if code[i] != RUNNING:
            count = _freeze(i, state, trig, frozen, saved, count)
    angles_before = np.empty((2, n))
    for _ in range(steps):
        angles_before[:] = state[1:3]
        for i in range(n):
            u, theta, psi, x, y, z = state[0, i], state[1, i], state[2, i], state[3, i], state[4, i], state[5, i]
            cos_theta, sin_theta, cos_psi, sin_psi = trig[0, i], trig[1, i], trig[2, i], trig[3, i]
            speed, gradient = _logistic_profile(z, w_ref[i], delta[i], z0[i])
            u_horizontal, vx, vy, vz = _ground_velocity(
                u, cos_theta, sin_theta, cos_psi, sin_psi, speed * cos_psi_w[i], speed * sin_psi_w[i])
            along, across = _felt_rate_components(
                gradient * cos_psi_w[i] * vz, gradient * sin_psi_w[i] * vz, cos_psi, sin_psi)
            udot, thetadot, psidot = _flight_path_rates(
                u, cos_theta, sin_theta, u_horizontal, along, across, lift_vertical[i], lift_side[i], drag[i], gravity)
            turn_theta, turn_psi = dt * thetadot, dt * psidot
            state[0, i], state[1, i], state[2, i] = u + dt * udot, theta + turn_theta, psi + turn_psi
            state[3, i], state[4, i], state[5, i] = x + dt * vx, y + dt * vy, z + dt * vz
            trig[0, i], trig[1, i] = _turned(cos_theta, sin_theta, turn_theta)
            trig[2, i], trig[3, i] = _turned(cos_psi, sin_psi, turn_psi)
        for j in range(count):
            for row in range(6):
                state[row, frozen[j]] = saved[row, j]
            for row in range(4):
                trig[row, frozen[j]] = saved[6 + row, j]
        for i in range(n):  # end conditions, and libm where a turn was too large for the series
            if code[i] != RUNNING:
                continue
            time[i] = time[i] + dt
            if not abs(state[1, i] - angles_before[0, i]) < SMALL_TURN:
                trig[0, i], trig[1, i] = np.cos(state[1, i]), np.sin(state[1, i])
            if not abs(state[2, i] - angles_before[1, i]) < SMALL_TURN:
                trig[2, i], trig[3, i] = np.cos(state[2, i]), np.sin(state[2, i])
            dx = target0[0, i] + target_velocity[0, i] * time[i] - state[3, i]
            dy = target0[1, i] + target_velocity[1, i] * time[i] - state[4, i]
            u, theta, z = state[0, i], state[1, i], state[5, i]
            low, slow, steep = not z >= z_min, not u > u_min, not abs(theta) < theta_limit
            if dx * dx + dy * dy <= radius2:
                code[i] = SUCCESS
            elif low or slow or steep:
                code[i] = CRASH
                total = u + theta + z + state[2, i] + state[3, i] + state[4, i]
                nonfinite = not total - total == 0.0  # NaN or +-inf anywhere (finite values never overflow here)
                reason[i] = NONFINITE if nonfinite else (ALTITUDE if low else (AIRSPEED if slow else STEEP))
            if code[i] != RUNNING:
                count = _freeze(i, state, trig, frozen, saved, count)


@njit(inline="always")
def _freeze(i: int, state: np.ndarray, trig: np.ndarray, frozen: np.ndarray, saved: np.ndarray, count: int) -> int:
    """Remember episode i's state and trigonometry as they are now (it ended); the new count."""
    frozen[count] = i
    for row in range(6):
        saved[row, count] = state[row, i]
    for row in range(4):
        saved[6 + row, count] = trig[row, i]
    return count + 1
