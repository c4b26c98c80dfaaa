"""Solve periodic soaring cycles: the fastest cycle along a travel direction, and the smallest
wind for which any periodic cycle exists.

Results keep IPOPT's status. ``status`` is ``"optimal"`` (IPOPT converged, also to its
acceptable level, and each collocation interval flown in ``ds_sim``'s integrator ends within
``SolverSettings.defect_tolerance`` of the collocation's state: a check against solutions that
exploit a mesh too coarse for the layer), ``"infeasible"`` (the request's w_ref lies below the minimum wind solved for its
layer, :func:`solve_request`) or ``"failed"`` (anything else: IPOPT's local infeasibility
verdict, iteration limit, restoration failure, a cycle that does not close). Only an optimal
result carries a cycle that may be used or plotted.

Frames and units are ``ds_sim``'s (see :mod:`ds_mission.analysis.optimal_control.problem`):
SI, radians, psi_t relative to the wind (0 downwind), travel speed the mean ground speed along
psi_w + psi_t in m/s.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ds_mission.analysis.optimal_control.config import SolverSettings
from ds_mission.analysis.optimal_control.problem import PERIOD_SCALE, STATE_SCALE, CollocationNLP, cached_nlp
from ds_sim.config import EnvConfig
from ds_sim.dynamics import STATE_NAMES, AeroControls, euler_step
from ds_sim.wind import LogisticShear, WindParams, logistic_profile

SUCCEEDED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class WindCase:
    """One logistic layer: w_ref (m/s), delta (m), z0 (m), psi_w (deg, the direction the wind
    blows towards)."""

    w_ref: float
    delta: float
    z0: float
    psi_w_deg: float = 90.0

    def validate(self, need_w_ref: bool = True) -> None:
        """Raise ``ValueError`` with a one-line message for a malformed layer."""
        if need_w_ref and not (math.isfinite(self.w_ref) and self.w_ref >= 0):
            raise ValueError(f"w_ref must be a finite number >= 0 m/s, got {self.w_ref}")
        if not (math.isfinite(self.delta) and self.delta > 0):
            raise ValueError(f"delta must be a finite number > 0 m, got {self.delta}")
        if not math.isfinite(self.z0):
            raise ValueError(f"z0 must be finite, got {self.z0}")
        if not math.isfinite(self.psi_w_deg):
            raise ValueError(f"psi_w must be finite, got {self.psi_w_deg}")


def check_psi_t(psi_t_deg: float) -> None:
    if not math.isfinite(psi_t_deg):
        raise ValueError(f"psi_t must be a finite angle in degrees, got {psi_t_deg}")


@dataclass
class Cycle:
    """One solve of the cycle problem. ``t`` (s, both ends of the period included), ``state``
    (6, len(t)) and the held ``bank`` (rad) / ``lift_coefficient`` per sample (the value of the
    interval each sample starts, the last sample repeating the first interval's); ``interval_*``
    are the N held controls themselves. Empty arrays unless the solve converged."""

    status: str
    wind: WindCase
    psi_t_deg: float
    period_s: float
    travel_speed: float
    t: np.ndarray
    state: np.ndarray
    bank: np.ndarray
    lift_coefficient: np.ndarray
    interval_bank: np.ndarray
    interval_lift: np.ndarray
    interval_states: np.ndarray  # (6, N + 1) at the interval ends
    turns: int
    solver_status: str
    iterations: int
    solve_time_s: float
    vector: np.ndarray | None = field(default=None, repr=False)  # the NLP solution, for warm starts

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    def to_json(self) -> dict[str, Any]:
        """The ``cycle`` command's JSON (the issue's format plus the solver's report)."""
        return {
            "status": self.status,
            "w_ref": self.wind.w_ref,
            "delta": self.wind.delta,
            "z0": self.wind.z0,
            "psi_w_deg": self.wind.psi_w_deg,
            "psi_t_deg": self.psi_t_deg,
            "period_s": _number(self.period_s),
            "travel_speed": _number(self.travel_speed),
            "t": self.t.tolist(),
            "state": {name: self.state[i].tolist() for i, name in enumerate(STATE_NAMES)} if self.ok else {},
            "controls": {"bank_rad": self.bank.tolist(), "lift_coefficient": self.lift_coefficient.tolist()},
            "turns": self.turns,
            "solver": {"return_status": self.solver_status, "iterations": self.iterations,
                       "solve_time_s": self.solve_time_s},
        }


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def initial_guess(nlp: CollocationNLP, wind: WindCase, psi_t_deg: float, period_s: float = 6.0) -> np.ndarray:
    """A cold start: a weave about the travel direction that climbs heading upwind and descends
    heading downwind across the layer (u = max(v_c, w_ref) + 2 m/s, height swing 2 delta about
    z0 kept above the floor, heading swing 50 deg); x, y integrated along it."""
    lay, config = nlp.layout, nlp.config
    glider = config.glider
    tau = nlp.tau
    times = np.concatenate([(k + tau) / lay.intervals for k in range(lay.intervals)] + [np.ones(1)]) * period_s
    omega = 2 * math.pi / period_s
    floor = config.z_min + nlp.settings.altitude_margin
    amplitude = min(2.0 * wind.delta, max(0.2, wind.z0 - floor - 0.3))
    centre = max(wind.z0, floor + amplitude + 0.3)
    u = np.full(times.size, max(glider.v_c, wind.w_ref) + 2.0)
    zdot = amplitude * omega * np.cos(omega * times)
    theta = np.arcsin(np.clip(zdot / u, -0.9, 0.9))
    psi_w = math.radians(wind.psi_w_deg)
    swing = math.radians(50.0) * (1.0 if 0.0 <= psi_t_deg % 360.0 <= 180.0 else -1.0)
    psi = psi_w + math.radians(psi_t_deg) + swing * np.cos(omega * times) + 2 * math.pi * nlp.turns * times / period_s
    z = centre + amplitude * np.sin(omega * times)
    speed, _ = logistic_profile(z, wind.w_ref, wind.delta, wind.z0)
    vx = u * np.cos(theta) * np.cos(psi) + speed * math.cos(psi_w)
    vy = u * np.cos(theta) * np.sin(psi) + speed * math.sin(psi_w)
    x, y = (np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(times))]) for r in (vx, vy))
    states = np.stack([u, theta, psi, x, y, z]) / STATE_SCALE[:, None]
    is_end = np.zeros(times.size, dtype=bool)
    is_end[:: lay.degree + 1] = True
    vector = np.zeros(lay.size)
    vector[lay.ends] = states[:, is_end].T.ravel()
    vector[lay.inner] = states[:, ~is_end].T.ravel()
    vector[lay.controls] = np.tile([0.0, 1.0], lay.intervals)
    vector[lay.period] = period_s / PERIOD_SCALE
    vector[lay.w_ref] = wind.w_ref
    return vector


def solve_cycle(
    wind: WindCase,
    psi_t_deg: float,
    settings: SolverSettings = SolverSettings(),
    config: EnvConfig = EnvConfig(),
    warm: Cycle | None = None,
    turns: int = 0,
    climb: float = 0.0,
) -> Cycle:
    """The periodic cycle of largest mean ground speed along psi_w + psi_t in ``wind``
    (``climb`` m of height gained per period: 0 for a sustained cycle).

    ``warm`` (a converged cycle of the same settings and turns) starts IPOPT from its solution.
    A cold start solves from :func:`initial_guess` at ``settings.cold_start_psi_t_deg`` and
    steps to psi_t by at most ``cold_start_step_deg``, each step warm-started (its time is the
    sum). Bad input raises ``ValueError``; a solve that does not converge is "failed" here
    (:func:`solve_request` decides "infeasible").
    """
    wind.validate()
    check_psi_t(psi_t_deg)
    nlp = cached_nlp(config, settings, turns)
    if warm is not None and warm.vector is not None:
        x0 = warm.vector.copy()
        x0[nlp.layout.w_ref] = wind.w_ref
        return _solve(nlp, wind, psi_t_deg, x0, (wind.w_ref, wind.w_ref), (0.0, 1.0), climb)
    start = settings.cold_start_psi_t_deg
    steps = max(1, math.ceil(abs(psi_t_deg - start) / settings.cold_start_step_deg))
    cycle = _solve(nlp, wind, start, initial_guess(nlp, wind, start), (wind.w_ref, wind.w_ref), (0.0, 1.0), climb)
    spent = cycle.solve_time_s
    for psi in np.linspace(start, psi_t_deg, steps + 1)[1:]:
        if not cycle.ok:
            break
        cycle = _solve(nlp, wind, float(psi), cycle.vector, (wind.w_ref, wind.w_ref), (0.0, 1.0), climb)
        spent += cycle.solve_time_s
    cycle.psi_t_deg = psi_t_deg
    cycle.solve_time_s = spent
    return cycle


def _solve(nlp: CollocationNLP, wind: WindCase, psi_t_deg: float, x0: np.ndarray,
           w_bounds: tuple[float, float], weights: tuple[float, float], climb: float = 0.0,
           ends: tuple[float, ...] = (0.0,) * 9) -> Cycle:
    """One IPOPT solve; ``ends`` are the entry NLP's start, goal and goal speed."""
    lbx, ubx = nlp.bounds(w_bounds)
    params = [wind.delta, wind.z0, math.radians(wind.psi_w_deg), math.radians(psi_t_deg), *weights, climb, *ends]
    started = time.perf_counter()
    sol = nlp.solver(x0=np.clip(x0, lbx, ubx), p=params, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    elapsed = time.perf_counter() - started
    stats = nlp.solver.stats()
    cycle = decode(nlp, np.asarray(sol["x"]).ravel(), wind, psi_t_deg, str(stats["return_status"]),
                   int(stats.get("iter_count", -1)), elapsed)
    if cycle.ok and not consistent(cycle, nlp.config, nlp.settings.defect_tolerance):
        cycle.status = "failed"
    return cycle


def decode(nlp: CollocationNLP, vector: np.ndarray, wind: WindCase, psi_t_deg: float, solver_status: str,
           iterations: int, solve_time_s: float) -> Cycle:
    """A :class:`Cycle` from an NLP solution vector, sampled at ``settings.samples`` times."""
    lay = nlp.layout
    status = "optimal" if solver_status in SUCCEEDED and np.isfinite(vector).all() else "failed"
    solved = WindCase(float(vector[lay.w_ref]), wind.delta, wind.z0, wind.psi_w_deg)
    if status != "optimal":
        empty = np.zeros(0)
        return Cycle(status, solved, psi_t_deg, math.nan, math.nan, empty, np.zeros((6, 0)), empty, empty, empty,
                     empty, np.zeros((6, 0)), nlp.turns, solver_status, iterations, solve_time_s)
    period = float(vector[lay.period]) * PERIOD_SCALE
    ends = vector[lay.ends].reshape(lay.intervals + 1, 6).T * STATE_SCALE[:, None]
    inner = vector[lay.inner].reshape(lay.intervals * lay.degree, 6).T * STATE_SCALE[:, None]
    controls = vector[lay.controls].reshape(lay.intervals, 2).T
    t = np.linspace(0.0, period, nlp.settings.samples)
    state = sample_states(nlp, ends, inner, t / period)
    k = np.minimum((t / period * lay.intervals).astype(int), lay.intervals - 1)
    k[-1] = 0  # the period's last point is its first: the first interval's controls follow
    psi_w, psi_t = math.radians(wind.psi_w_deg), math.radians(psi_t_deg)
    shift = state[3:5, -1] - state[3:5, 0]
    travel = float(shift[0] * math.cos(psi_w + psi_t) + shift[1] * math.sin(psi_w + psi_t)) / period
    return Cycle(status, solved, psi_t_deg, period, travel, t, state, controls[0, k], controls[1, k], controls[0],
                 controls[1], ends, nlp.turns, solver_status, iterations, solve_time_s, vector)


def sample_states(nlp: CollocationNLP, ends: np.ndarray, inner: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """The collocation polynomials' states (6, len(phase)) at phases in [0, 1] of the period."""
    lay, tau = nlp.layout, nlp.tau
    k = np.minimum((phase * lay.intervals).astype(int), lay.intervals - 1)
    local = phase * lay.intervals - k
    out = np.zeros((6, phase.size))
    for j in range(lay.degree + 1):
        basis = np.ones(phase.size)
        for r in range(lay.degree + 1):
            if r != j:
                basis *= (local - tau[r]) / (tau[j] - tau[r])
        points = ends[:, k] if j == 0 else inner[:, k * lay.degree + j - 1]
        out += basis * points
    return out


@dataclass
class MinWind:
    """The smallest w_ref (m/s) with a periodic cycle in the layer (delta, z0), the cycle that
    attains it (a loiter or a travelling cycle, whichever turn count gives the smaller wind)
    and the per-turn-count solves."""

    status: str
    delta: float
    z0: float
    w_ref_min: float
    cycle: Cycle
    attempts: list[Cycle]

    def to_json(self) -> dict[str, Any]:
        return {"status": self.status, "delta": self.delta, "z0": self.z0, "w_ref_min": _number(self.w_ref_min),
                "cycle": self.cycle.to_json(),
                "attempts": [{"turns": c.turns, "status": c.status, "w_ref": _number(c.wind.w_ref) if c.ok else None,
                              "solver": c.solver_status} for c in self.attempts]}


def solve_min_wind(
    delta: float,
    z0: float,
    settings: SolverSettings = SolverSettings(),
    config: EnvConfig = EnvConfig(),
    turns: tuple[int, ...] = (0, 1),
    start_w_ref: float = 8.0,
    psi_w_deg: float = 90.0,
    warm: MinWind | None = None,
) -> MinWind:
    """Minimise w_ref over periodic cycles of ``turns`` full turns each (0: a travelling
    cycle, 1: a loiter), with the travel direction free (v_weight = 0). Cold: from each period
    in ``settings.min_wind_periods_s``; ``warm`` (a neighbouring layer's result): from each of
    its converged attempts instead. The smallest converged solve wins."""
    wind = WindCase(start_w_ref, delta, z0, psi_w_deg)
    wind.validate(need_w_ref=False)
    attempts = []
    for k in turns:
        nlp = cached_nlp(config, settings, k)
        starts = [c.vector for c in (warm.attempts if warm is not None else []) if c.ok and c.turns == k]
        if not starts:
            starts = [initial_guess(nlp, wind, 90.0, period) for period in settings.min_wind_periods_s]
        for x0 in starts:
            attempts.append(_solve(nlp, wind, 90.0, x0, settings.min_wind_bounds, (1.0, 0.0)))
    solved = [c for c in attempts if c.ok]
    if not solved:
        return MinWind("failed", delta, z0, math.nan, attempts[0], attempts)
    best = min(solved, key=lambda c: c.wind.w_ref)
    return MinWind("optimal", delta, z0, best.wind.w_ref, best, attempts)


def solve_request(
    wind: WindCase,
    psi_t_deg: float,
    settings: SolverSettings = SolverSettings(),
    config: EnvConfig = EnvConfig(),
    warm: Cycle | None = None,
    margin: float = 0.02,
) -> Cycle:
    """:func:`solve_cycle`, and if it does not converge, the minimum wind of the layer decides:
    below it (by more than ``margin`` relative) the request is "infeasible", else "failed".
    The minimum is a local optimum of IPOPT's, so "infeasible" means "below the smallest wind
    for which this solver finds a cycle"."""
    cycle = solve_cycle(wind, psi_t_deg, settings, config, warm)
    if cycle.ok:
        return cycle
    floor = solve_min_wind(wind.delta, wind.z0, settings, config, psi_w_deg=wind.psi_w_deg)
    if floor.status == "optimal" and wind.w_ref < floor.w_ref_min * (1.0 - margin):
        cycle.status = "infeasible"
    return cycle


def fly_open_loop(cycle: Cycle, config: EnvConfig = EnvConfig(), periods: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Fly the cycle's held controls (each interval's (phi, C_L)) in ``ds_sim``'s integrator
    (explicit Euler at t_sim, the logistic layer) from its first state for ``periods`` periods.
    Returns times (s) and states (6, steps + 1); the last step is shortened to end on time."""
    if not cycle.ok:
        raise ValueError(f"cannot fly a cycle whose solve is {cycle.status!r}")
    glider = config.glider
    w = cycle.wind
    params = WindParams(*(np.array([v]) for v in (w.w_ref, w.delta, w.z0, math.radians(w.psi_w_deg))))
    field_ = LogisticShear()
    end = periods * cycle.period_s
    steps = int(math.ceil(end / glider.t_sim - 1e-9))
    times = np.minimum(np.arange(steps + 1) * glider.t_sim, end)
    states = np.zeros((6, steps + 1))
    states[:, 0] = cycle.state[:, 0]
    n = cycle.interval_bank.size
    for i in range(steps):
        k = int((times[i] % cycle.period_s) / cycle.period_s * n) % n
        controls = AeroControls.from_controls(cycle.interval_bank[k:k + 1], cycle.interval_lift[k:k + 1], glider)
        states[:, i + 1:i + 2] = euler_step(states[:, i:i + 1], controls, field_, params, glider.gravity,
                                            times[i + 1] - times[i])
    return times, states


def interval_defects(cycle: Cycle, config: EnvConfig) -> np.ndarray:
    """Each interval flown in ``ds_sim``'s integrator (explicit Euler at t_sim, the last step
    shortened) from the collocation's state at its start under its held controls, minus the
    collocation's state at its end: shape (6, N), all intervals at once."""
    glider, n = config.glider, cycle.interval_bank.size
    w = cycle.wind
    params = WindParams(*(np.full(n, v) for v in (w.w_ref, w.delta, w.z0, math.radians(w.psi_w_deg))))
    controls = AeroControls.from_controls(cycle.interval_bank, cycle.interval_lift, glider)
    h = cycle.period_s / n
    state = cycle.interval_states[:, :-1].copy()
    done = 0.0
    while done < h - 1e-12:
        dt = min(glider.t_sim, h - done)
        state = euler_step(state, controls, LogisticShear(), params, glider.gravity, dt)
        done += dt
    return state - cycle.interval_states[:, 1:]


def consistent(cycle: Cycle, config: EnvConfig, tolerance: tuple[float, float, float]) -> bool:
    """Whether every interval's defect (:func:`interval_defects`) in (u, theta, z) lies within
    ``tolerance`` (m/s, rad, m): the collocation solution is one that ``ds_sim`` flies."""
    error = np.abs(interval_defects(cycle, config)[[0, 1, 5]])
    return bool(np.isfinite(error).all() and (error.max(axis=1) <= np.asarray(tolerance)).all())


def rotated_vector(nlp: CollocationNLP, cycle: Cycle, k: int) -> np.ndarray:
    """The cycle's NLP vector started k intervals later (one period, positions from 0 again)."""
    lay = nlp.layout
    n, d = lay.intervals, lay.degree
    vector = cycle.vector.copy()
    ends = vector[lay.ends].reshape(n + 1, 6).T
    inner = vector[lay.inner].reshape(n, d, 6).transpose(2, 0, 1)
    controls = vector[lay.controls].reshape(n, 2).T
    step = ends[:, n] - ends[:, 0]  # what one period adds (x, y, psi turns; 0 for u, theta, z)
    order = (np.arange(n + 1) + k) % n
    wrapped = (np.arange(n + 1) + k) >= n
    new_ends = ends[:, order] + np.outer(step, wrapped)
    new_ends[:, n] = new_ends[:, 0] + step
    inner_order, inner_wrapped = order[:n], wrapped[:n]
    new_inner = inner[:, inner_order] + step[:, None, None] * inner_wrapped[None, :, None]
    origin = new_ends[:, 0].copy()
    origin[[0, 1, 2, 5]] = 0.0
    new_ends -= origin[:, None]
    new_inner -= origin[:, None, None]
    vector[lay.ends] = new_ends.T.ravel()
    vector[lay.inner] = new_inner.transpose(1, 2, 0).reshape(-1)
    vector[lay.controls] = controls[:, order[:n]].T.ravel()
    return vector


def solve_entry(start: np.ndarray, cycle: Cycle, k: int, settings: SolverSettings = SolverSettings(),
                config: EnvConfig = EnvConfig()) -> Cycle:
    """The fastest way from ``start`` = (u, theta, psi, z) into ``cycle`` at the start of its
    interval k: a trajectory of free duration H (``period_s``) ending on that point of the cycle
    (heading unwrapped to the one nearest the start's), maximising the progress along the
    cycle's travel direction less what the cycle makes in H. Warm-started from the cycle
    itself begun at interval k; ``settings`` must be the cycle's. Frames as the cycle's."""
    nlp = cached_nlp(config, settings, cycle.turns, entry=True)
    x0 = rotated_vector(nlp, cycle, k)
    goal = cycle.interval_states[:, k]
    goal_psi = start[2] + math.remainder(goal[2] - start[2], 2 * math.pi)
    x0[nlp.layout.w_ref] = cycle.wind.w_ref
    ends = (*start, goal[0], goal[1], goal_psi, goal[5], cycle.travel_speed)
    w = cycle.wind.w_ref
    return _solve(nlp, cycle.wind, cycle.psi_t_deg, x0, (w, w), (0.0, 0.0), 0.0, ends)
