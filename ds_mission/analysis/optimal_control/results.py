"""The committed optimal-control results (docs/results/optimal_control/): envelopes, minimum
wind, the eta-epsilon trade-off, and the numbers of the summary.

    python -m ds_mission.optimal_control results --out docs/results/optimal_control --workers 2

Each part writes a JSON (every number, failed solves listed) and a PNG (converged solves only).
The policy's side comes from the evaluation report (``--policy-report``, the generalization
suite's ``envelope`` and ``eta_epsilon``) and, for the success map along the minimum-wind
boundary, from flying the policy at low winds (``boundary_map``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ds_mission.analysis.optimal_control.config import SolverSettings, SweepSettings
from ds_mission.analysis.optimal_control.cycles import WindCase, solve_cycle
from ds_mission.analysis.optimal_control.metrics import efficiencies, max_load_factor
from ds_mission.analysis.optimal_control.sweeps import envelopes, min_wind_curve, run_tasks
from ds_sim.config import EnvConfig, GliderParams, make_config

Progress = Callable[[str], None]
PAPER_IDEALIZED_MIN_WIND = 3.7  # m/s, the paper's Methods: "the idealized value of ~3.7 m/s"
RANGE_FIGURE = "min_wind_range.png"


def thin_shear_min_wind(glider: GliderParams = GliderParams()) -> float:
    """Bousquet et al.'s thin-shear minimum wind W* = 3^(3/4) v_c / (sqrt(2) max(C_L^1.5 / C_D))
    in m/s, the maximum taken over the glider's C_L range (reference card)."""
    cl = np.linspace(max(glider.cl_min, 1e-3), glider.cl_max, 2001)
    ratio = cl**1.5 / (glider.cd0 + glider.induced_drag_k * cl**2)
    return 3 ** 0.75 * glider.v_c / (math.sqrt(2.0) * float(ratio.max()))


def min_wind_range_figure(min_wind: dict[str, Any], out: Path, config: EnvConfig = EnvConfig()) -> Path:
    """Fig. 1E's picture (``out/min_wind_range.png``) from ``results.json``'s ``min_wind``: the
    minimum-wind curve beside ``config``'s (w_ref, delta) training and test range."""
    from ds_mission.analysis.optimal_control import figures

    return figures.min_wind_range(min_wind["curve"], min_wind["thin_shear_theory"], config.scenario.w_ref_range,
                                  config.scenario.delta_range, out / RANGE_FIGURE, PAPER_IDEALIZED_MIN_WIND)


@dataclass(frozen=True)
class TradeOffSettings:
    """The optimal side of Fig. 5 D-F: cycles of largest travel speed for every (w_ref, psi_t,
    climb): climb (m per period) > 0 stores energy (eta > 1), < 0 spends it (eta < 1)."""

    w_refs: tuple[float, ...] = (6.0, 10.0, 14.0, 18.0)
    psi_ts_deg: tuple[float, ...] = (60.0, 75.0, 90.0, 105.0, 120.0)
    climbs: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, -1.0, -2.0, -3.0, -4.0, -6.0)
    delta: float = 0.8
    z0: float = 4.0


def trade_off_chain(w_ref: float, psi_t: float, t: TradeOffSettings, settings: SolverSettings,
                    config: EnvConfig) -> list[dict[str, Any]]:
    """(eta, epsilon) of the cycles of one (w_ref, psi_t) over ``t.climbs`` in order, each
    warm-started from the previous converged one (the climb-0 cycle for a change of sign)."""
    wind = WindCase(w_ref, t.delta, t.z0)
    out, level = [], None
    warm = None
    for climb in t.climbs:
        if climb < 0 <= (out[-1]["climb_m"] if out else 0):
            warm = level
        cycle = solve_cycle(wind, psi_t, settings, config, warm, climb=climb)
        row: dict[str, Any] = {"w_ref": w_ref, "psi_t_deg": psi_t, "climb_m": climb, "status": cycle.status,
                               "solver": cycle.solver_status}
        if cycle.ok:
            eta, eps = efficiencies(cycle, config)
            row.update(eta=eta, epsilon=eps, travel_speed=cycle.travel_speed, period_s=cycle.period_s,
                       max_load_factor=max_load_factor(cycle, config))
            warm = cycle
            level = cycle if climb == 0 else level
        out.append(row)
    return out


def trade_off(t: TradeOffSettings, settings: SolverSettings, config: EnvConfig, workers: int,
              progress: Progress) -> list[dict[str, Any]]:
    tasks = [(w, p, t, settings, config) for w in t.w_refs for p in t.psi_ts_deg]
    return [row for part in run_tasks(trade_off_chain, tasks, workers, progress, "eta-epsilon") for row in part]


@dataclass(frozen=True)
class BoundarySettings:
    """The policy's success rate on a (w_ref, delta) grid that reaches below the training range
    (psi_t ~ U[0, 180] deg, z0 ~ U[3, 6] delta), ``episodes`` per cell."""

    w_refs: tuple[float, ...] = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    deltas: tuple[float, ...] = (0.55, 0.7, 0.85, 1.0, 1.17)
    episodes: int = 100
    seed: int = 0


def boundary_map(policy: str, b: BoundarySettings, progress: Progress) -> dict[str, Any]:
    """Fly the policy on every cell of ``b`` (in this process) and return the success map."""
    from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
    from ds_sim.rollout import run_batch

    handle = resolve_policy(policy)
    rate = np.zeros((len(b.w_refs), len(b.deltas)))
    for i, w in enumerate(b.w_refs):
        for j, d in enumerate(b.deltas):
            config = make_config(evaluation_config(handle), w_ref_range=(w, w), delta_range=(d, d))
            episodes = run_batch(handle.act, config, list(range(b.seed, b.seed + b.episodes))).episodes
            rate[i, j] = float(episodes.is_("success").mean())
        progress(f"[boundary] w_ref {w:g} m/s: success {np.round(rate[i], 2).tolist()} over delta {list(b.deltas)}")
    from ds_mission.analysis.optimal_control.compare import policy_label

    return {"policy": policy_label(policy), "w_ref": list(b.w_refs), "delta": list(b.deltas), "episodes_per_cell": b.episodes,
            "success_rate": rate.tolist()}


OPTIMAL_PARTS = ("envelopes", "eta_epsilon", "solver_settings")  # results.json's solver side (with min_wind's curve)


def solve_all(out: Path, workers: int, progress: Progress, policy: str, policy_report: dict[str, Any] | None,
              sweep: SweepSettings = SweepSettings(), settings: SolverSettings = SolverSettings(),
              config: EnvConfig = EnvConfig()) -> dict[str, Any]:
    """Every optimal-control result; figures into ``out``; returns the JSON-ready numbers."""
    sweep = SweepSettings(**{**sweep.__dict__, "workers": workers})
    env = [e.to_json() for e in envelopes(sweep, settings, config, progress)]
    curve = [m.to_json() for m in min_wind_curve(sweep, settings, config, progress)]
    for row in curve:
        row["cycle"] = {k: row["cycle"][k] for k in ("status", "w_ref", "period_s", "turns", "solver")}
    rows = trade_off(TradeOffSettings(), settings, config, workers, progress)
    solved = {"envelopes": env, "min_wind": {"z0": sweep.min_wind_z0, "curve": curve}, "eta_epsilon": rows,
              "solver_settings": settings.to_dict()}
    return add_policy_side(solved, out, progress, policy, policy_report, config)


def reused_solves(previous: dict[str, Any], settings: SolverSettings = SolverSettings()) -> dict[str, Any]:
    """The solver side of an earlier ``results.json`` (envelopes, the minimum-wind curve, the
    eta-epsilon cycles, and ``solves_command``, the command that solved them), for
    ``results --reuse-solves``; raises ``ValueError`` where it is missing
    or was solved with other solver settings than today's."""
    missing = [k for k in OPTIMAL_PARTS if k not in previous]
    missing += [] if "curve" in previous.get("min_wind", {}) else ["min_wind"]
    if missing:
        raise ValueError(f"results.json has no {', '.join(missing)}: run `results` without --reuse-solves")
    if previous["solver_settings"] != json.loads(json.dumps(settings.to_dict())):  # tuples as JSON lists
        raise ValueError("results.json was solved with other solver settings than today's "
                         f"({previous['solver_settings']} against {settings.to_dict()}): run `results` without --reuse-solves")
    return {**{k: previous[k] for k in OPTIMAL_PARTS}, "min_wind": {k: previous["min_wind"][k] for k in ("z0", "curve")},
            "solves_command": previous.get("solves_command", previous.get("command"))}


def add_policy_side(solved: dict[str, Any], out: Path, progress: Progress, policy: str,
                    policy_report: dict[str, Any] | None, config: EnvConfig = EnvConfig(),
                    boundary_cells: BoundarySettings = BoundarySettings()) -> dict[str, Any]:
    """``solved`` (the solver side) with the RL policy's side added: ``policy`` flown along the
    minimum-wind boundary (``boundary_map`` on ``boundary_cells``), the envelope and eta-epsilon of ``policy_report``
    (named by ``policy_report_label``); every figure drawn into ``out``."""
    from ds_mission.analysis.optimal_control import figures
    from ds_mission.analysis.optimal_control.compare import policy_label

    generalization = (policy_report or {}).get("suites", {}).get("generalization", {})
    figures.envelope_polar(solved["envelopes"], generalization.get("envelope"), out / "envelope.png")
    boundary = boundary_map(policy, boundary_cells, progress)
    theory = thin_shear_min_wind(config.glider)
    low = config.scenario.w_ref_range[0]
    figures.min_wind_curve(solved["min_wind"]["curve"], theory, low, out / "min_wind.png", boundary)
    min_wind = {**solved["min_wind"], "thin_shear_theory": theory, "training_range_low": low,
                "policy_boundary_map": boundary}
    min_wind_range_figure(min_wind, out, config)
    figures.eta_epsilon([r for r in solved["eta_epsilon"] if r["status"] == "optimal"],
                        generalization.get("eta_epsilon"), out / "eta_epsilon.png")
    rl_eta = {k: v for k, v in generalization.get("eta_epsilon", {}).items() if k.endswith(("mean", "correlation"))}
    label = policy_label(policy_report["policy"]) if policy_report and "policy" in policy_report else None
    return {"envelopes": solved["envelopes"], "policy_envelope": generalization.get("envelope", {}).get("w_ref"),
            "policy_eta_epsilon": rl_eta, "policy_report_label": label, "min_wind": min_wind,
            "eta_epsilon": solved["eta_epsilon"], "solver_settings": solved["solver_settings"],
            **({"solves_command": solved["solves_command"]} if solved.get("solves_command") else {})}
