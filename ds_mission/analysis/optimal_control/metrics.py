"""Numbers of a solved cycle: load factor, lowest point, the ground-speed samples of the
envelope and the energy/travel efficiencies of Fig. 5 D-F (definitions in docs/evaluation.md,
"Optimal cycles"). Units SI; headings in degrees relative to the wind folded onto [0, 180].
"""

from __future__ import annotations

import math

import numpy as np

from ds_mission.analysis.optimal_control.cycles import Cycle
from ds_sim.config import EnvConfig
from ds_sim.dynamics import Kinematics, harvest_rate, load_factor
from ds_sim.wind import LogisticShear, WindParams


def kinematics(cycle: Cycle) -> Kinematics:
    """``ds_sim``'s kinematics (ground velocity, felt wind rate) at the cycle's samples."""
    w = cycle.wind
    n = cycle.t.size
    params = WindParams(*(np.full(n, v) for v in (w.w_ref, w.delta, w.z0, math.radians(w.psi_w_deg))))
    wind = LogisticShear().sample(params, *cycle.state[3:])
    return Kinematics.of(cycle.state, wind)


def max_load_factor(cycle: Cycle, config: EnvConfig = EnvConfig()) -> float:
    return float(load_factor(cycle.state, cycle.lift_coefficient, config.glider).max())


def efficiencies(cycle: Cycle, config: EnvConfig = EnvConfig()) -> tuple[float, float]:
    """(eta, epsilon) over one period: eta = integral(harvest) / integral(D u), epsilon =
    integral(v_net) / integral(|v_h|) with v_net the ground speed along psi_w + psi_t
    (trapezoidal integrals over the samples). A sustained cycle has eta = 1 exactly."""
    g = config.glider
    kin = kinematics(cycle)
    u = cycle.state[0]
    drag_power = 0.5 * g.air_density * g.wing_area * u**3 * (g.cd0 + g.induced_drag_k * cycle.lift_coefficient**2)
    heading = math.radians(cycle.wind.psi_w_deg + cycle.psi_t_deg)
    v_net = kin.vx * math.cos(heading) + kin.vy * math.sin(heading)
    v_h = np.hypot(kin.vx, kin.vy)
    harvest, drag, net, path = (float(np.trapezoid(f, cycle.t)) for f in (harvest_rate(kin, g), drag_power, v_net, v_h))
    return harvest / drag, net / path


def ground_speed_samples(cycle: Cycle) -> tuple[np.ndarray, np.ndarray]:
    """(heading relative to the wind folded onto [0, 180] deg, horizontal ground speed m/s) at
    every sample: the quantity of the policy's envelope (ds_mission's generalization suite)."""
    kin = kinematics(cycle)
    rel = np.degrees(np.angle(np.exp(1j * (cycle.state[2] - math.radians(cycle.wind.psi_w_deg)))))
    return np.abs(rel), np.hypot(kin.vx, kin.vy)
