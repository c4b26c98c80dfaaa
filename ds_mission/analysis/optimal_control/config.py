"""Typed settings of the optimal-control side, all in one place: the collocation mesh and IPOPT
options (:class:`SolverSettings`), the sweeps (:class:`SweepSettings`) and the cycle tracker
(:class:`TrackerSettings`). Units are SI; angles in degrees where the name ends in ``_deg``.

The glider, its control bounds, z_min and the load limit are not here: they come from
``ds_sim.config`` (:class:`~ds_sim.config.GliderParams`, :class:`~ds_sim.config.EnvConfig`,
``RewardWeights.load_limit``) so that the optimiser solves the simulator's problem.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class SolverSettings:
    """Direct collocation of one periodic cycle and the IPOPT options that solve it.

    ``intervals`` collocation intervals per period, ``degree`` Legendre points in each (controls
    held over an interval, as the simulator holds an action); the period T is free within
    ``period_bounds_s``. ``altitude_margin`` (m) raises the floor above z_min and
    ``load_margin`` lowers the load limit, so that ``ds_sim``'s Euler flight of the cycle, which
    departs slightly from the collocation polynomials between their points, stays within the
    simulator's limits; ``altitude_ceiling`` (m) and ``airspeed_bounds``, ``theta_limit_deg``
    keep the search inside the model's validity. ``samples`` is the number of time points written per period (both ends
    included).
    """

    intervals: int = 40
    degree: int = 3
    period_bounds_s: tuple[float, float] = (1.5, 20.0)
    airspeed_bounds: tuple[float, float] = (3.0, 60.0)
    theta_limit_deg: float = 75.0
    altitude_margin: float = 0.25
    load_margin: float = 0.03
    altitude_ceiling: float = 60.0
    min_wind_bounds: tuple[float, float] = (0.05, 40.0)  # m/s, w_ref searched by min-wind
    max_iter: int = 600
    tol: float = 1e-6
    acceptable_tol: float = 1e-4
    linear_solver: str = "mumps"
    samples: int = 201
    defect_tolerance: tuple[float, float, float] = (0.3, 0.02, 0.1)
    cold_start_psi_t_deg: float = 90.0
    cold_start_step_deg: float = 30.0
    min_wind_periods_s: tuple[float, ...] = (3.0, 6.0)

    def ipopt_options(self) -> dict[str, Any]:
        """Options for ``casadi.nlpsol(..., "ipopt", ...)``: quiet, single-threaded MUMPS."""
        return {
            "ipopt.max_iter": self.max_iter,
            "ipopt.tol": self.tol,
            "ipopt.acceptable_tol": self.acceptable_tol,
            "ipopt.linear_solver": self.linear_solver,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
        }

    def validate(self) -> None:
        if self.intervals < 4 or self.degree < 1:
            raise ValueError("SolverSettings needs intervals >= 4 and degree >= 1")
        if not 0 < self.period_bounds_s[0] < self.period_bounds_s[1]:
            raise ValueError(f"period_bounds_s must be 0 < low < high, got {self.period_bounds_s}")
        if self.samples < 2:
            raise ValueError("samples must be >= 2")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SweepSettings:
    """Envelope and minimum-wind sweeps. Envelopes start at ``start_psi_t_deg`` (a cold start)
    and step outwards to both ends of [0, 180] deg, each point warm-started from its
    neighbour; ``psi_t_step_deg`` is the step. The minimum wind is solved at the fixed centre
    height ``min_wind_z0`` for every delta (a layer clear of the floor z_min, as the thin-shear
    theory assumes), on a mesh of ``min_wind_intervals`` intervals (thin layers need it),
    starting cold at ``start_delta`` and stepping outwards through ``deltas``, each warm-started
    from its neighbour."""

    w_refs: tuple[float, ...] = (6.0, 10.0, 18.0)
    delta: float = 0.8
    z0: float = 4.0
    psi_t_step_deg: float = 10.0
    start_psi_t_deg: float = 90.0
    deltas: tuple[float, ...] = (0.1, 0.15, 0.2, 0.3, 0.4, 0.55, 0.7, 0.85, 1.0, 1.17, 1.4, 1.6)
    start_delta: float = 0.55
    min_wind_z0: float = 4.0
    min_wind_intervals: int = 80
    workers: int = 2


@dataclass(frozen=True)
class TrackerSettings:
    """The cycle-tracking controller (``tracker.CycleTracker``).

    Plans are solved on the mesh ``solver`` with ``altitude_margin`` m above z_min (room for
    tracking errors) and airspeed at most ``airspeed_cap`` m/s, and cached on a grid of
    ``w_ref_step`` m/s, ``delta_step`` m, ``z0_step`` m and ``psi_t_step_deg``; a new plan is
    taken when the bearing to the target or the local wind leaves its cell. An entry onto the
    cycle is planned at the start and whenever the bird's distance to the cycle (in units of
    2 m/s, 0.1 rad, 0.3 rad, 0.5 m) exceeds ``reentry_distance``, at most every
    ``reentry_every_s``. The feedback is LQR on (u, theta, psi, z) with state weights
    ``state_weights`` (per (m/s)^2, rad^2, rad^2, m^2) and control weights ``control_weights``
    (per rad^2 of bank, per unit C_L^2), periodic over ``riccati_periods`` periods on a cycle;
    the cycle's phase is re-synchronised every decision to the nearest point within
    ``phase_window`` of a period. A floor guard overrides the plan where z, extrapolated
    ``guard_horizon_s`` ahead, falls below z_min + ``guard_height`` (wings within
    ``guard_bank_deg`` of level, largest lift within the load limit). ``noise_model`` adds the
    environment's observation noise to what the tracker senses (docs/optimal-control.md).
    """

    altitude_margin: float = 1.0
    airspeed_cap: float = 22.0
    w_ref_step: float = 1.0
    delta_step: float = 0.05
    z0_step: float = 0.25
    psi_t_step_deg: float = 10.0
    reentry_distance: float = 3.0
    reentry_every_s: float = 3.0
    state_weights: tuple[float, float, float, float] = (1.0, 20.0, 5.0, 2.0)
    control_weights: tuple[float, float] = (2.0, 20.0)
    phase_window: float = 0.25
    riccati_periods: int = 6
    guard_horizon_s: float = 0.5
    guard_height: float = 0.5
    guard_bank_deg: float = 20.0
    noise_model: bool = True
    solver: SolverSettings = SolverSettings(intervals=60, max_iter=200)
