"""The periodic-cycle NLP: direct collocation of ``ds_sim``'s equations of motion in CasADi.

The model is the simulator's, evaluated on CasADi symbols: the logistic layer
(``ds_sim.wind.LogisticShear``, i.e. ``logistic_profile``), the kinematics and felt wind rate
(``ds_sim.dynamics.Kinematics``: ``ground_velocity``, ``felt_rate_components``), the specific
forces (``AeroControls.from_controls``), ``flight_path_rates`` and ``load_factor``. Frames as in
``ds_sim``: state [u, theta, psi, x, y, z] (m/s, rad, rad from +x counter-clockwise, m Earth
frame, z up); the wind blows towards psi_w; the travel direction is psi_w + psi_t (psi_t = 0
downwind).

One NLP serves every problem: the decision variables are the states at the interval ends and
Legendre collocation points, the held controls (phi, C_L) of each interval, the period T and
w_ref; the parameters are (delta, z0, psi_w, psi_t, w_weight, v_weight) and the objective is
``w_weight * w_ref - v_weight * travel_speed``. A cycle of given wind fixes w_ref by its bounds
and maximises the travel speed; the minimum-wind problem frees w_ref and minimises it.
Constraints: collocation and continuity; u, theta, z periodic (z up to ``climb`` m per
period: 0 for a sustained cycle, non-zero for the energy trade-off of Fig. 5 D-F), psi periodic
up to ``turns`` full turns; x(0) = y(0) = 0 and theta(0) = 0 (position and phase gauges); n <= load limit at
every collocation point (less ``load_margin``); z_min + margin <= z <= ceiling; bounds on phi, C_L (``GliderParams``), u, theta, T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ds_mission.analysis.optimal_control.config import SolverSettings
from ds_sim.config import EnvConfig
from ds_sim.dynamics import AeroControls, Kinematics, flight_path_rates, load_factor
from ds_sim.wind import LogisticShear, WindParams

# ds_sim's elementwise functions call np.exp/np.cos on CasADi symbols; keep CasADi's
# type-following behaviour for that (SX in, SX out) without its once-per-process notice.
ca.GlobalOptions.setNumpyMode(-1)

STATE_SCALE = np.array([10.0, 1.0, 1.0, 100.0, 100.0, 5.0])  # u, theta, psi, x, y, z
PERIOD_SCALE = 10.0  # s
PARAMETERS = ("delta", "z0", "psi_w", "psi_t", "w_weight", "v_weight", "climb",
              "start_u", "start_theta", "start_psi", "start_z", "goal_u", "goal_theta", "goal_psi", "goal_z",
              "goal_speed")


def state_derivative_expr(state, controls, w_ref, delta, z0, psi_w, config: EnvConfig):
    """ds/dt (a CasADi column of 6) of ``ds_sim``'s equations for a state [u, theta, psi, x, y,
    z] and controls [phi, C_L] in the logistic layer; any CasADi or numeric arguments."""
    glider = config.glider
    wind = LogisticShear().sample(WindParams(w_ref, delta, z0, psi_w), state[3], state[4], state[5])
    kin = Kinematics.of(state, wind)
    aero = AeroControls.from_controls(controls[0], controls[1], glider)
    udot, thetadot, psidot = flight_path_rates(state[0], kin.cos_theta, kin.sin_theta, kin.u_horizontal,
                                               kin.along, kin.across, aero.lift_vertical, aero.lift_side,
                                               aero.drag, glider.gravity)
    return ca.vertcat(udot, thetadot, psidot, kin.vx, kin.vy, kin.vz)


def dynamics_function(config: EnvConfig) -> ca.Function:
    """``f(state[6], controls[2], wind[4] = (w_ref, delta, z0, psi_w)) -> ds/dt[6]``."""
    s, c, w = ca.SX.sym("s", 6), ca.SX.sym("c", 2), ca.SX.sym("w", 4)
    return ca.Function("f", [s, c, w], [state_derivative_expr(s, c, w[0], w[1], w[2], w[3], config)])


@dataclass(frozen=True)
class Layout:
    """Where each block sits in the NLP's decision vector (N intervals, d collocation points):
    states at the N + 1 interval ends, then N d collocation states, then N controls, T, w_ref.
    States are stored scaled by ``STATE_SCALE`` and T by ``PERIOD_SCALE``."""

    intervals: int
    degree: int

    @property
    def ends(self) -> slice:
        return slice(0, 6 * (self.intervals + 1))

    @property
    def inner(self) -> slice:
        start = self.ends.stop
        return slice(start, start + 6 * self.intervals * self.degree)

    @property
    def controls(self) -> slice:
        start = self.inner.stop
        return slice(start, start + 2 * self.intervals)

    @property
    def period(self) -> int:
        return self.controls.stop

    @property
    def w_ref(self) -> int:
        return self.period + 1

    @property
    def size(self) -> int:
        return self.w_ref + 1


@dataclass
class CollocationNLP:
    """A built solver with its layout, collocation coefficients and fixed bounds."""

    solver: ca.Function
    layout: Layout
    tau: np.ndarray  # the d collocation points in (0, 1), with 0 prepended: shape (d + 1,)
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    config: EnvConfig
    settings: SolverSettings
    turns: int
    entry: bool

    def bounds(self, w_ref: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds with w_ref in ``w_ref`` (equal ends fix it)."""
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[self.layout.w_ref], ubx[self.layout.w_ref] = w_ref
        return lbx, ubx


def collocation_coefficients(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau, C, D) of Legendre collocation: tau = [0, tau_1 .. tau_d]; C[j, r] is the derivative
    of Lagrange polynomial j at tau_r; D[j] its value at 1."""
    tau = np.append(0.0, ca.collocation_points(degree, "legendre"))
    C = np.zeros((degree + 1, degree + 1))
    D = np.zeros(degree + 1)
    for j in range(degree + 1):
        poly = np.poly1d([1.0])
        for r in range(degree + 1):
            if r != j:
                poly *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = poly(1.0)
        dpoly = np.polyder(poly)
        C[j] = [dpoly(t) for t in tau]
    return tau, C, D


def build_nlp(config: EnvConfig, settings: SolverSettings, turns: int, entry: bool = False) -> CollocationNLP:
    """The NLP of the module docstring for ``turns`` full turns of psi per period (or the entry
    NLP)."""
    settings.validate()
    n, d = settings.intervals, settings.degree
    lay = Layout(n, d)
    tau, C, D = collocation_coefficients(d)
    f = dynamics_function(config)
    glider, scale = config.glider, ca.DM(STATE_SCALE)
    w = ca.SX.sym("w", lay.size)
    p = ca.SX.sym("p", len(PARAMETERS))
    par = {name: p[i] for i, name in enumerate(PARAMETERS)}
    delta, z0, psi_w = par["delta"], par["z0"], par["psi_w"]
    ends = ca.reshape(w[lay.ends], 6, n + 1)
    inner = ca.reshape(w[lay.inner], 6, n * d)
    controls = ca.reshape(w[lay.controls], 2, n)
    period = w[lay.period] * PERIOD_SCALE
    w_ref = w[lay.w_ref]
    wind = ca.vertcat(w_ref, delta, z0, psi_w)
    h = period / n
    g_dyn, g_load = [], []
    load_limit = config.weights.load_limit - settings.load_margin
    for k in range(n):
        points = [ends[:, k]] + [inner[:, k * d + j] for j in range(d)]
        for r in range(1, d + 1):
            slope = sum(C[j, r] * points[j] for j in range(d + 1))
            xdot = f(points[r] * scale, controls[:, k], wind)
            g_dyn.append(slope - h * xdot / scale)
        g_dyn.append(ends[:, k + 1] - sum(D[j] * points[j] for j in range(d + 1)))
        for r in range(d + 1):
            g_load.append(load_factor(points[r] * scale, controls[1, k], glider) - load_limit)
    first, last = ends[:, 0] * scale, ends[:, n] * scale
    heading = psi_w + par["psi_t"]
    progress = (last[3] - first[3]) * ca.cos(heading) + (last[4] - first[4]) * ca.sin(heading)
    if entry:
        g_ends = ca.vertcat(*(first[i] - par[f"start_{name}"] for i, name in ((0, "u"), (1, "theta"), (2, "psi"), (5, "z"))),
                            *(last[i] - par[f"goal_{name}"] for i, name in ((0, "u"), (1, "theta"), (2, "psi"), (5, "z"))))
        objective = (par["goal_speed"] * period - progress) / (par["goal_speed"] + 1.0)
    else:
        g_ends = ca.vertcat(last[0] - first[0], last[1] - first[1], last[2] - first[2] - 2 * math.pi * turns,
                            last[5] - first[5] - par["climb"])
        objective = par["w_weight"] * w_ref - par["v_weight"] * progress / period
    g = ca.vertcat(*g_dyn, g_ends, *g_load)
    solver = ca.nlpsol("cycle", "ipopt", {"x": w, "p": p, "f": objective, "g": g}, settings.ipopt_options())
    lbx, ubx = _variable_bounds(lay, config, settings, gauge_phase=not entry)
    n_eq = sum(int(e.numel()) for e in g_dyn) + int(g_ends.numel())
    n_load = len(g_load)
    lbg = np.concatenate([np.zeros(n_eq), np.full(n_load, -np.inf)])
    ubg = np.zeros(n_eq + n_load)
    return CollocationNLP(solver, lay, tau, lbx, ubx, lbg, ubg, config, settings, turns, entry)


def _variable_bounds(lay: Layout, config: EnvConfig, settings: SolverSettings, gauge_phase: bool
                     ) -> tuple[np.ndarray, np.ndarray]:
    glider = config.glider
    theta_limit = math.radians(settings.theta_limit_deg)
    low = np.array([settings.airspeed_bounds[0], -theta_limit, -np.inf, -np.inf, -np.inf,
                    config.z_min + settings.altitude_margin]) / STATE_SCALE
    high = np.array([settings.airspeed_bounds[1], theta_limit, np.inf, np.inf, np.inf,
                     settings.altitude_ceiling]) / STATE_SCALE
    lbx, ubx = np.empty(lay.size), np.empty(lay.size)
    n_points = lay.intervals + 1 + lay.intervals * lay.degree
    lbx[:6 * n_points] = np.tile(low, n_points)
    ubx[:6 * n_points] = np.tile(high, n_points)
    bank = math.radians(glider.bank_limit_deg)
    lbx[lay.controls] = np.tile([-bank, glider.cl_min], lay.intervals)
    ubx[lay.controls] = np.tile([bank, glider.cl_max], lay.intervals)
    lbx[lay.period], ubx[lay.period] = np.array(settings.period_bounds_s) / PERIOD_SCALE
    lbx[lay.w_ref], ubx[lay.w_ref] = settings.min_wind_bounds
    for i in (1, 3, 4) if gauge_phase else (3, 4):  # theta(0) = 0 (phase), x(0) = y(0) = 0 (position)
        lbx[i] = ubx[i] = 0.0
    return lbx, ubx


@lru_cache(maxsize=8)
def cached_nlp(config: EnvConfig, settings: SolverSettings, turns: int, entry: bool = False) -> CollocationNLP:
    """:func:`build_nlp`, built once per process for each (config, settings, turns, entry)."""
    return build_nlp(config, settings, turns, entry)
