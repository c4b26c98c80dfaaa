"""Out-of-distribution tests (paper, Discussions "Generalization" and Methods "Generalization
setup"), as evaluation cells and their analysis.

Sweeps (each cell a config; missions otherwise from the test distribution):

- ``modulated_<Phi>``: the modulated layer Phi(p) = Phi_0 + A_Phi M cos(pi x/l) cos(pi y/l) for
  Phi in (psi_w, w_ref, delta), nominal (90 deg, 13 m/s, 0.85 m), the paper's amplitudes
  (90 deg, 7 m/s, 0.35 m), over (l, M); psi_t ~ U[0, 180] deg.
- ``target_distance``: static targets at d_t (m, a reset option, so the observation scaling
  stays the trained one), binned over psi_t.
- ``moving_target``: psi_t = 90 deg, target speed v_t,m (m/s) and heading psi_t,m (deg from the
  start-to-target bearing; -90 = downwind for psi_t = 90).
- ``noise``: Gaussian noise of std sigma on the normalised observation.
- ``wind_direction``: psi_w (deg), binned over psi_t; an egocentric policy should not care.
- ``envelope``: w_ref fixed at 6, 10, 18 m/s; ground speed |v_h| (m/s) against the heading
  relative to the wind psi - psi_w folded onto [0, 180] deg (mirror symmetry), every decision
  of the successful flights; the envelope is the mean and the 10-90 % band per heading bin.
- ``eta_epsilon``: psi_t ~ U[60, 120] deg; each successful flight is cut into windows of
  6 t_c (~8.9 s, about one soaring cycle) and each window gives one sample of
  eta = integral(harvest) / integral(D u) (energy taken from the shear per energy lost to drag;
  1 = sustained) and epsilon = integral(v_net) / integral(|v_h|) (progress towards the target
  per unit of ground path; 1 = straight at it).
- ``example_*``: a few flights kept whole for the figures: one per modulated parameter at one
  (l, M) (Fig. 4 A-C, beside the map of H(p)), static targets (Fig. 4 G), a fast target moving
  downwind and upwind (Fig. S4-2 E-L), wind directions (Fig. S1-2 C-F).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from ds_mission.analysis.config import GeneralizationSettings, MapSettings
from ds_sim.rollout import Evaluation
from ds_mission.analysis.parallel import Cell, CellResult
from ds_mission.analysis.phases import flight_record
from ds_mission.analysis.statistics import binned_rates, wilson_interval
from ds_sim.config import EnvConfig, MovingTarget, WindModulation, make_config
from ds_sim.dynamics import drag_power, ground_speed
from ds_sim.outcomes import OUTCOME_NAMES



def modulated_config(base: EnvConfig, g: GeneralizationSettings, parameter: str, length: float,
                     intensity: float) -> EnvConfig:
    """The modulated layer of ``parameter`` at scale ``length`` (m) and intensity M, the other
    wind parameters at their nominal values."""
    return make_config(base, wind="modulated", wind_modulation=WindModulation(parameter, intensity, length),
                       w_ref_range=(g.nominal_w_ref,) * 2, delta_range=(g.nominal_delta,) * 2,
                       psi_w_range_deg=(g.nominal_psi_w_deg,) * 2)


def moving_config(base: EnvConfig, g: GeneralizationSettings, speed: float, heading_deg: float) -> EnvConfig:
    """A target moving at ``speed`` (m/s) and ``heading_deg`` from the start-to-target bearing,
    psi_t fixed at ``g.moving_psi_t_deg``."""
    return make_config(base, moving_target=MovingTarget((speed, speed), (heading_deg, heading_deg)),
                       psi_t_range_deg=(g.moving_psi_t_deg, g.moving_psi_t_deg))


def wind_cells(base: EnvConfig, g: GeneralizationSettings, seed: int) -> dict[str, list[Cell]]:
    """One sweep per modulated parameter, cells keyed (l, M)."""
    return {
        f"modulated_{p}": [
            Cell(f"wind {p} l={l:g} m M={m:g}", modulated_config(base, g, p, l, m), g.episodes_per_cell, seed,
                 key=(l, m))
            for l in g.lengths for m in g.intensities
        ]
        for p in g.modulated_parameters
    }


def task_cells(base: EnvConfig, g: GeneralizationSettings, seed: int) -> dict[str, list[Cell]]:
    """Static far targets, moving targets, observation noise and wind direction."""
    return {
        "target_distance": [Cell(f"target d_t={d:g} m", base, g.episodes_per_line, seed, key=(d,),
                                 reset_options={"target_distance": d}) for d in g.target_distances],
        "moving_target": [
            Cell(f"moving target v={v:g} m/s heading={h:g} deg", moving_config(base, g, v, h), g.episodes_per_cell,
                 seed, key=(v, h))
            for h in g.moving_headings_deg for v in g.moving_speeds
        ],
        "noise": [Cell(f"noise sigma={s:g}", make_config(base, obs_noise=s), g.episodes_per_line, seed, key=(s,))
                  for s in g.noise_levels],
        "wind_direction": [Cell(f"wind direction psi_w={p:g} deg", make_config(base, psi_w_range_deg=(p, p)),
                                g.episodes_per_line, seed, key=(p,)) for p in g.wind_directions_deg],
    }


def flight_cells(base: EnvConfig, g: GeneralizationSettings, seed: int) -> dict[str, list[Cell]]:
    """Cells that need trajectories: the ground-speed envelope and the eta/epsilon samples."""
    return {
        "envelope": [Cell(f"envelope w_ref={w:g} m/s", make_config(base, w_ref_range=(w, w)), g.episodes_per_line,
                          seed, key=(w,), reducer=envelope_samples) for w in g.envelope_w_refs],
        "eta_epsilon": [Cell("eta/epsilon", make_config(base, psi_t_range_deg=g.eta_psi_t_range_deg),
                             g.episodes_per_line, seed, key=(),
                             reducer=partial(eta_epsilon_samples, window_over_tc=g.eta_window_over_tc))],
    }


def example_cells(base: EnvConfig, g: GeneralizationSettings, seed: int) -> dict[str, list[Cell]]:
    """Small cells whose flights are kept for the example figures, keyed (panel title, outcome
    wanted): the modulated layers (Fig. 4 A-C), static targets (Fig. 4 G), moving targets
    (Fig. S4-2) and wind directions (Fig. S1-2 C-F)."""
    n, l, m = g.example_episodes, g.example_length, g.example_intensity

    def cell(title: str, config: EnvConfig, outcome: str = "success", **reset: float) -> Cell:
        return Cell(f"example {title}", config, n, seed, key=(title, outcome), reset_options=reset or None, keep=True)

    return {
        "example_modulated": [cell(f"modulated {p}, l = {l:g} m, M = {m:g}", modulated_config(base, g, p, l, m))
                              for p in g.modulated_parameters],
        "example_targets": [cell(f"psi_t = {p:g} deg, d_t = {d:g} m", make_config(base, psi_t_range_deg=(p, p)),
                                 target_distance=d) for p, d in g.example_targets],
        "example_moving": [cell(f"v_t,m = {v:g} m/s, psi_t,m = {h:g} deg", moving_config(base, g, v, h), outcome)
                           for v, h, outcome in g.example_moving],
        "example_wind_direction": [cell(f"psi_w = {p:g} deg", make_config(base, psi_w_range_deg=(p, p)))
                                   for p in g.example_wind_directions_deg],
    }


def all_cells(base: EnvConfig, g: GeneralizationSettings, seed: int) -> dict[str, list[Cell]]:
    return {**wind_cells(base, g, seed), **task_cells(base, g, seed), **flight_cells(base, g, seed),
            **example_cells(base, g, seed)}


def example_flights(results: list[CellResult]) -> dict[str, dict[str, Any] | None]:
    """Per example cell (by panel title): its first flight with the outcome wanted, else its
    first flight, as a :func:`ds_mission.analysis.phases.flight_record`; None for an empty cell."""
    out: dict[str, dict[str, Any] | None] = {}
    for r in results:
        title, outcome = r.cell.key
        ev = r.evaluation
        assert ev is not None, "example cells keep their flights"
        wanted = np.flatnonzero(ev.episodes.is_(outcome))
        index = int(wanted[0]) if wanted.size else 0
        out[title] = flight_record(ev, index) if len(ev.episodes) else None
    return out


def harmonic_field(x: np.ndarray, y: np.ndarray, length: float) -> np.ndarray:
    """The disturbance pattern H(p) = cos(pi x / l) cos(pi y / l) of the modulated layer
    (dimensionless, in [-1, 1]; x, y and l in m)."""
    return np.cos(np.pi * np.asarray(x) / length) * np.cos(np.pi * np.asarray(y) / length)


# ---------------------------------------------------------------------------- reducers
def _successful(evaluation: Evaluation):
    for i in np.flatnonzero(evaluation.episodes.is_("success")):
        yield int(i), {k: np.asarray(v, dtype=float) for k, v in evaluation.flight(int(i)).items()}


def _ground_speed(f: dict[str, np.ndarray]) -> np.ndarray:
    return ground_speed(f["u"], f["theta"], f["psi"], f["wind_x"], f["wind_y"])


def envelope_samples(evaluation: Evaluation) -> dict[str, np.ndarray]:
    """Heading relative to the wind folded onto [0, 180] deg and ground speed (m/s) of every
    decision point of the successful flights."""
    heading, speed = [np.zeros(0)], [np.zeros(0)]
    for i, f in _successful(evaluation):
        psi_w = np.radians(evaluation.episodes.psi_w_deg[i])
        rel = np.degrees(np.angle(np.exp(1j * (f["psi"] - psi_w))))
        heading.append(np.abs(rel))
        speed.append(_ground_speed(f))
    return {"heading_deg": np.concatenate(heading), "ground_speed": np.concatenate(speed)}


def eta_epsilon_samples(evaluation: Evaluation, window_over_tc: float = 6.0) -> dict[str, np.ndarray]:
    """(eta, epsilon) of consecutive windows of ``window_over_tc`` t_c of every successful flight
    (a last partial window is dropped); definitions in the module docstring."""
    g = evaluation.config.glider
    window = window_over_tc * g.t_c
    eta, eps, owner = [np.zeros(0)], [np.zeros(0)], [np.zeros(0, dtype=np.int64)]
    for i, f in _successful(evaluation):
        held = np.isfinite(f["lift_coefficient"])
        drag = drag_power(f["u"], f["lift_coefficient"], g)
        label = np.floor(f["time"] / window).astype(np.int64)
        full = label[held] < np.floor(f["time"][-1] / window)
        lab = label[held][full]
        if lab.size == 0:
            continue
        sums = {name: np.bincount(lab, weights=values[held][full])
                for name, values in (("harvest", f["harvest_rate"]), ("drag", drag),
                                     ("v_net", f["v_net"]), ("speed", _ground_speed(f)))}
        present = np.bincount(lab) > 0
        eta.append((sums["harvest"] / sums["drag"])[present])
        eps.append((sums["v_net"] / sums["speed"])[present])
        owner.append(np.full(int(present.sum()), i))
    return {"eta": np.concatenate(eta), "epsilon": np.concatenate(eps), "episode": np.concatenate(owner)}


# ---------------------------------------------------------------------------- analysis
def pooled_check(results: list[CellResult], target: float | None) -> dict[str, Any]:
    """Success of the pooled episodes of ``results`` with its Wilson 95 % interval, crash and
    timeout counts, and whether the rate reaches ``target`` (None: no bar)."""
    trials = sum(len(r.episodes) for r in results)
    counts = {o: int(sum(r.episodes.is_(o).sum() for r in results)) for o in OUTCOME_NAMES}
    low, high = wilson_interval(counts["success"], trials)
    rate = counts["success"] / trials if trials else float("nan")
    return {"trials": trials, "success_rate": rate, "ci_low": float(low), "ci_high": float(high),
            "crashes": counts["crash"], "timeouts": counts["timeout"], "target": target,
            "met": None if target is None else bool(trials and rate >= target)}


def robustness_checks(by_sweep: dict[str, list[CellResult]], g: GeneralizationSettings) -> dict[str, Any]:
    """The paper's robustness claims as pooled checks (``GeneralizationSettings.check_*``): SR at
    noise sigma; each modulated layer over l >= l_min and every M; static targets over the
    distance range (failures should be timeouts); the downwind-moving target; and the cells of
    the moving-target grid where crashes outnumber timeouts (the paper: failures are timeouts)."""
    bar = g.check_success_rate
    checks: dict[str, Any] = {
        f"noise sigma = {g.check_noise_sigma:g}": pooled_check(
            [r for r in by_sweep["noise"] if np.isclose(r.cell.key[0], g.check_noise_sigma)], bar)}
    for name in (n for n in by_sweep if n.startswith("modulated_")):
        cells = [r for r in by_sweep[name] if r.cell.key[0] >= g.check_min_length - 1e-9]
        checks[f"modulated {name.removeprefix('modulated_')}, l >= {g.check_min_length:g} m"] = pooled_check(cells, bar)
    lo, hi = g.check_distance_range
    far = [r for r in by_sweep["target_distance"] if lo - 1e-9 <= r.cell.key[0] <= hi + 1e-9]
    checks[f"static targets {lo:g}-{hi:g} m"] = pooled_check(far, bar)
    speed, heading = g.check_intercept
    checks[f"moving target {speed:g} m/s at {heading:g} deg (downwind)"] = pooled_check(
        [r for r in by_sweep["moving_target"] if np.allclose(r.cell.key, (speed, heading))], None)
    crashing = [[*r.cell.key, int(r.episodes.is_("crash").sum()), int(r.episodes.is_("timeout").sum())]
                for r in by_sweep["moving_target"] if r.episodes.is_("crash").sum() > r.episodes.is_("timeout").sum()]
    checks["moving-target cells where crashes outnumber timeouts"] = {
        "cells": crashing, "of": len(by_sweep["moving_target"]), "met": not crashing}
    return checks


@dataclass
class SweepGrid:
    """Outcome rates over a grid: ``rate[o][j, i]`` for y value j and x value i."""

    x_name: str
    x_values: list[float]
    y_name: str
    y_values: list[float]
    trials: np.ndarray
    rate: dict[str, np.ndarray]
    ci_low: np.ndarray  # of the success rate
    ci_high: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"x": self.x_name, "x_values": list(self.x_values), "y": self.y_name, "y_values": list(self.y_values),
                "trials": self.trials.tolist(), "ci_low": _plain(self.ci_low), "ci_high": _plain(self.ci_high),
                "rate": {k: _plain(v) for k, v in self.rate.items()}}


def _plain(array: np.ndarray) -> list:
    return np.where(np.isfinite(array), array, np.nan).astype(object).tolist() if array.size else []


def keyed_grid(results: list[CellResult], x_name: str, y_name: str) -> SweepGrid:
    """Grid of cells keyed (x, y)."""
    xs = sorted({r.cell.key[0] for r in results})
    ys = sorted({r.cell.key[1] for r in results})
    trials = np.zeros((len(ys), len(xs)))
    counts = {o: np.full((len(ys), len(xs)), np.nan) for o in OUTCOME_NAMES}
    for r in results:
        i, j = xs.index(r.cell.key[0]), ys.index(r.cell.key[1])
        trials[j, i] = len(r.episodes)
        for o in OUTCOME_NAMES:
            counts[o][j, i] = r.episodes.is_(o).sum()
    low, high = wilson_interval(counts["success"], trials)
    with np.errstate(invalid="ignore"):
        rate = {o: counts[o] / trials for o in OUTCOME_NAMES}
    return SweepGrid(x_name, xs, y_name, ys, trials, rate, low, high)


def psi_t_grid(results: list[CellResult], y_name: str, maps: MapSettings) -> SweepGrid:
    """Grid of psi_t bins (x) against the cells' one-value keys (y)."""
    edges = maps.psi_t_edges_deg
    xs = list(0.5 * (np.asarray(edges[1:]) + np.asarray(edges[:-1])))
    rows = {o: [] for o in OUTCOME_NAMES}
    trials, lows, highs = [], [], []
    for r in results:
        binned = {o: binned_rates(r.episodes.psi_t_deg, r.episodes.is_(o), edges) for o in OUTCOME_NAMES}
        for o in OUTCOME_NAMES:
            rows[o].append(binned[o].rate)
        trials.append(binned["success"].trials)
        lows.append(binned["success"].ci_low)
        highs.append(binned["success"].ci_high)
    return SweepGrid("psi_t_deg", xs, y_name, [r.cell.key[0] for r in results], np.array(trials),
                     {o: np.array(v) for o, v in rows.items()}, np.array(lows), np.array(highs))


def rate_curve(results: list[CellResult], name: str) -> dict[str, Any]:
    """Success rate with Wilson interval against a one-value key (e.g. the noise level)."""
    count = np.array([r.episodes.is_("success").sum() for r in results], dtype=float)
    trials = np.array([len(r.episodes) for r in results], dtype=float)
    low, high = wilson_interval(count, trials)
    return {"x": name, "x_values": [r.cell.key[0] for r in results], "trials": trials.tolist(),
            "success_rate": (count / trials).tolist(), "ci_low": low.tolist(), "ci_high": high.tolist(),
            "crash_rate": [float(r.episodes.is_("crash").mean()) for r in results],
            "timeout_rate": [float(r.episodes.is_("timeout").mean()) for r in results]}


def envelope(results: list[CellResult], bins: int) -> dict[str, Any]:
    """Per w_ref: mean, 10 % and 90 % ground speed (m/s) in ``bins`` heading bins over [0, 180]."""
    edges = np.linspace(0.0, 180.0, bins + 1)
    out: dict[str, Any] = {"heading_edges_deg": edges.tolist(), "w_ref": {}}
    for r in results:
        h, v = r.reduced["heading_deg"], r.reduced["ground_speed"]
        index = np.clip(np.searchsorted(edges, h, side="right") - 1, 0, bins - 1)
        stats = {"mean": [], "p10": [], "p90": [], "samples": []}
        for b in range(bins):
            sel = v[index == b]
            stats["samples"].append(int(sel.size))
            for key, fn in (("mean", np.mean), ("p10", lambda a: np.percentile(a, 10)),
                            ("p90", lambda a: np.percentile(a, 90))):
                stats[key].append(float(fn(sel)) if sel.size else None)
        stats["mean_ground_speed"] = float(v.mean()) if v.size else None
        out["w_ref"][f"{r.cell.key[0]:g}"] = stats
    return out


def eta_epsilon_density(result: CellResult, bins: int) -> dict[str, Any]:
    """2-D histogram (density) of the (eta, epsilon) samples over their 1-99 % range, with the
    means and the Pearson correlation (the trade-off the paper reports is a negative one)."""
    eta, eps = result.reduced["eta"], result.reduced["epsilon"]
    finite = np.isfinite(eta) & np.isfinite(eps)
    eta, eps = eta[finite], eps[finite]
    if eta.size < 2:
        return {"samples": int(eta.size), "eta_edges": [], "epsilon_edges": [], "density": [],
                "eta_mean": None, "epsilon_mean": None, "correlation": None}
    e_lo, e_hi = np.percentile(eta, [1, 99])
    density, xe, ye = np.histogram2d(eta, eps, bins=bins, range=[[e_lo, e_hi + 1e-9], [-1.0, 1.0]], density=True)
    corr = float(np.corrcoef(eta, eps)[0, 1]) if eta.std() > 0 and eps.std() > 0 else None
    return {"samples": int(eta.size), "eta_edges": xe.tolist(), "epsilon_edges": ye.tolist(),
            "density": density.T.tolist(), "eta_mean": float(eta.mean()), "epsilon_mean": float(eps.mean()),
            "correlation": corr}
