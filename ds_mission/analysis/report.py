"""The evaluation report: ``report.json`` (every number) and ``report.md`` (the paper's claim
next to ours, with the figures).

The paper's numbers are quoted from its Results, Discussions and Tables (E1 observations,
Rwd.1 reward); where the paper states only a qualitative finding the claim is quoted as text.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ds_policy.config import OUTSIDE_PAPER_DISTRIBUTION
from ds_policy.policy_card import checks_table

PAPER = {
    "test_sr": "97.3 % +- 0.8 % (Table 1, E1; 5 checkpoints x 1000 trials)",
    "training_sr": "95.5 % +- 0.7 % (Table 1, E1)",
    "maps": "SR > 90 % over most of (psi_t, w_ref) and (w_ref, delta); lower only at weak wind / thick shear "
            "(Fig. 1 I-J)",
    "sir": "> 96 % of trajectories (Fig. 2 E)",
    "energy": "Delta e_k ~ O(10^3) J, Delta e_p ~ O(10^2) J (Fig. 2 I-N)",
    "z_star": "z(t*) > z0 for psi_t <~ 60 deg, z(t*) < z0 for psi_t >~ 60 deg (Fig. 2 H)",
    "t_star": "downwind targets transition earlier and with less airspeed (Fig. 2 F-G)",
    "vnet": "v_net low during DS, higher during TG (Fig. 2 O-P)",
    "control_tg": "phi ~ 0 in the TG phase (Fig. S3-1)",
    "control_cl": "DS: larger C_L in low wind, smaller in high wind (Fig. 3 J, L)",
    "control_phi": "DS: phi > 0 in low wind (upwind turn), phi < 0 in high wind (downwind turn) (Fig. 3 K)",
    "wind": "SR > 95 % in spatially varying wind; degrades only for l below l_min ~ 87 m (Fig. 4 D-F)",
    "target_distance": "degrades at large d_t, by timeouts rather than crashes (Fig. 4 H, S4-1)",
    "moving_target": "tracks moving targets; failures (strong headwind) are timeouts (Fig. 4 I, S4-2)",
    "noise": "SR maintained up to sigma = 0.1 (Fig. 4 J)",
    "wind_direction": "egocentric policies > 99 % for every psi_w; geocentric ones fall to 0 % (Fig. S1-2)",
    "envelope": "butterfly-shaped envelope, close to albatross data at w_ref = 6 and 10 m/s (Fig. 5 A)",
    "albatross_ground_speed": "albatross ground speed about 16 m/s (the project's reference card, "
                              "'Observed cycles'; not a number of the paper)",
    "wind_examples": "representative trajectories in a spatially varying wind with coupled speed and shear "
                     "variations, and the map of H(p) (Fig. 4 A-C)",
    "navigation_examples": "representative trajectories for navigation tasks (Fig. 4 G); a fast target moving "
                           "downwind is intercepted, one moving upwind is chased until the timeout (Fig. S4-2 E-L)",
    "wind_direction_examples": "trajectories at psi_w = -90, 0, 90, 180 deg, Obs.E1 (Fig. S1-2 C-F)",
    "scenarios": "five scenarios: psi_t = 0 / 180 deg at w_ref = 10 m/s; psi_t = 90 deg at w_ref = 6 and 20 m/s; "
                 "psi_t = 90 deg, w_ref = 10 m/s, delta = 1.33 m (Fig. S2-1)",
    "eta_epsilon": "trade-off: epsilon decreases as eta increases (Fig. 5 D)",
}


def clean(value: Any) -> Any:
    """JSON-ready copy: numpy scalars and arrays to Python, NaN and inf to None."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    return str(value)


def _pct(rate: float | None, digits: int = 1) -> str:
    return "n/a" if rate is None else f"{100 * rate:.{digits}f} %"


def _ci(summary: dict[str, Any]) -> str:
    if summary.get("rate") is None:
        return "n/a"
    return f"{_pct(summary['rate'])} [{_pct(summary['ci_low'])}, {_pct(summary['ci_high'])}] (n = {summary['trials']})"


def _num(value: float | None, unit: str = "", digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}{(' ' + unit) if unit else ''}"


def _table(rows: list[tuple[str, str, str]]) -> list[str]:
    out = ["| quantity | paper | this policy |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return out + [""]


def _figures(names: list[str]) -> list[str]:
    return [f"![{n}]({n})" for n in names] + [""]


def _test(n: dict[str, Any]) -> list[str]:
    sr = n["success_rate"]
    spread = "one policy: no spread" if sr["std"] is None else f"+- {_pct(sr['std'])}"
    policies = f"{sr['n']} polic{'y' if sr['n'] == 1 else 'ies'}"
    rows = [("Test SR, mean +- std over policies", PAPER["test_sr"],
             f"{_pct(sr['mean'])} ({spread}; {policies} x {n['episodes_per_policy']} episodes)")]
    for p in n["policies"]:
        rows.append((f"{p['policy']}: success / crash / timeout", "",
                     f"{_ci(p['success'])}; crash {_pct(p['crash']['rate'])}; timeout {_pct(p['timeout']['rate'])}; "
                     f"{p['wall_time_s']:.1f} s"))
    reasons = ", ".join(f"{k}: {v}" for k, v in n["policies"][0]["crash_reasons"].items()) or "none"
    return ["## Test success rate", ""] + _table(rows) + [f"Crash reasons (first policy): {reasons}.", ""] + \
        _figures(n["figures"])


def _maps(n: dict[str, Any]) -> list[str]:
    rows = [("overall SR", "", _ci(n["overall"]["success"]))]
    for name, plane in n["planes"].items():
        rows.append((f"({name.replace('|', ', ')}): cells with SR >= 90 %", PAPER["maps"],
                     f"{_pct(plane['share_of_cells_at_or_above_contour'])} of populated cells; "
                     f"lowest cell {_pct(plane['min_cell_success_rate'])}"))
    return ["## Outcome maps", ""] + _table(rows) + _figures(n["figures"])


def _phases(n: dict[str, Any]) -> list[str]:
    down, up = n["downwind_psi_t_below_60"], n["cross_upwind_psi_t_60_and_above"]
    rows = [
        ("SiR (KS p < 0.01), over all successful flights", PAPER["sir"], _ci(n["sir"])),
        ("SiR (KS p < 0.01), over the successful flights with a t*", "", _ci(n["sir_with_t_star"])),
        ("share of successful flights with a t*", "", _ci(n["with_t_star"])),
        ("mean Delta e_k DS / TG", PAPER["energy"],
         f"{_num(n['dek_ds']['mean'], 'J', 0)} / {_num(n['dek_tg']['mean'], 'J', 0)}"),
        ("mean Delta e_p DS / TG", "", f"{_num(n['dep_ds']['mean'], 'J', 0)} / {_num(n['dep_tg']['mean'], 'J', 0)}"),
        ("mean z(t*) - z0, psi_t < 60 / >= 60 deg", PAPER["z_star"],
         f"{_num(down['z_star_rel'], 'm')} ({down['flights']}) / {_num(up['z_star_rel'], 'm')} ({up['flights']})"),
        ("mean t*, u(t*), psi_t < 60 / >= 60 deg", PAPER["t_star"],
         f"{_num(down['t_star'], 's', 1)}, {_num(down['u_star'], 'm/s', 1)} / "
         f"{_num(up['t_star'], 's', 1)}, {_num(up['u_star'], 'm/s', 1)}"),
        ("mean v_net DS / TG", PAPER["vnet"],
         f"{_num(n['vnet_ds']['mean'], 'm/s', 1)} / {_num(n['vnet_tg']['mean'], 'm/s', 1)}"),
    ]
    return ["## Two phases: dynamic soaring then targeted gliding", "",
            f"{n['successful_flights']} successful flights of {n['episodes']} episodes. A flight without a t* "
            "has no TG phase to test, so the first SiR counts it as not significant and the second leaves it out.",
            "", f"Scenarios: {PAPER['scenarios']}; `phases_scenarios.png` draws the first successful flight with a t* "
            "of each (the first successful one where none has a t*; its title says so): ground track coloured by "
            "altitude, kinematics, angles, controls.", ""] + _table(rows) + \
        _figures(n["figures"])


def _control(n: dict[str, Any]) -> list[str]:
    ds, tg = n["phases"]["DS"], n["phases"]["TG"]
    c, w = n["condition"], n["wind_thresholds"]
    low, high = (f"{f:g} w_ref" for f in w["fractions_of_w_ref"])
    band = f"|w| < {low} / > {high}"
    rows = [
        ("TG mean |phi|", PAPER["control_tg"], _num(tg["mean_abs_bank_deg"], "deg", 1)),
        (f"DS mean C_L, {band}", PAPER["control_cl"],
         f"{_num(ds['mean_lift_coefficient_low_wind'])} / {_num(ds['mean_lift_coefficient_high_wind'])}"),
        (f"DS mean phi, {band}", PAPER["control_phi"],
         f"{_num(ds['mean_bank_deg_low_wind'], 'deg', 1)} / {_num(ds['mean_bank_deg_high_wind'], 'deg', 1)}"),
        ("samples DS / TG", "cells with > 100 samples from 1000 flights", f"{ds['samples']} / {tg['samples']}"),
    ]
    return ["## Control law", "",
            f"Condition psi_t = {c['psi_t_deg']:g} deg, w_ref = {c['w_ref']:g} m/s, delta = {c['delta']:g} m; "
            f"success {_ci(n['outcomes']['success'])}.", "",
            f"Low and high wind are relative to w_ref: {low} = {_num(w['low'], 'm/s', 1)} (below the layer's "
            f"middle, z < z0) and {high} = {_num(w['high'], 'm/s', 1)} (above z0 + 2.2 delta). The logistic "
            "layer's wind only approaches w_ref, so |w| > w_ref (the paper's 10 m/s circle at w_ref = 10 m/s) "
            "never happens; the dashed circles in the (w_x_e, w_y_e) plane are these two and w_ref.",
            ""] + _table(rows) + _figures(n["figures"])


# how each field of OUTSIDE_PAPER_DISTRIBUTION reads in a report, from the stored EnvSettings
_IN_DISTRIBUTION = {
    "far_target_fraction": lambda env: (f"static targets at {env['far_target_range'][0]:g}-"
                                        f"{env['far_target_range'][1]:g} m ({env['far_target_fraction']:.0%} of its static targets)"),
    "moving_target_fraction": lambda env: (f"moving targets at {env['moving_target_speed'][0]:g}-"
                                           f"{env['moving_target_speed'][1]:g} m/s ({env['moving_target_fraction']:.0%} of its targets)"),
    "obs_noise": lambda env: f"observation noise up to sigma = {env['obs_noise']:g}",
}


def training_distribution_lines(env: dict[str, Any] | None) -> list[str]:
    """Which generalization tests a policy's training made in-distribution, from the
    ``EnvSettings`` stored in its metadata (``training.config.env``; None: not known). The paper
    trains on static targets at 512 m, clean observations, the unmodulated layer at psi_w = 90 deg,
    so for a policy trained like that every test below is out of distribution."""
    if env is None:
        return ["Training distribution: not recorded in the policy file, so which tests are out of "
                "distribution is not known.", ""]
    inside = [_IN_DISTRIBUTION[key](env) for key in OUTSIDE_PAPER_DISTRIBUTION if env.get(key, 0) > 0]
    if not inside:
        return ["Training distribution: the paper's (static targets at 512 m, no observation noise, the "
                "unmodulated layer at psi_w = 90 deg): every test of this section is out of distribution, as "
                "in the paper.", ""]
    return [f"Training distribution: this policy trained with {'; '.join(inside)}. Those tests are in "
            "distribution for it, not generalization tests; the spatially varying wind and the other wind "
            "directions stay out of distribution.", ""]


def _generalization(n: dict[str, Any], training_env: dict[str, Any] | None = None) -> list[str]:
    rows = []
    for name, grid in n["wind"].items():
        rows.append((f"{name.replace('_', ' ')}: lowest SR, all l / l >= 87 m", PAPER["wind"],
                     f"{_pct(grid['min_success_rate'])} / {_pct(grid['min_success_rate_l_at_least_87m'])}"))
    curve = n["target_distance"]["curve"]
    rows.append(("static targets: SR (timeout) by d_t", PAPER["target_distance"],
                 "; ".join(f"{d:g} m: {_pct(s, 0)} ({_pct(t, 0)})" for d, s, t in
                           zip(curve["x_values"], curve["success_rate"], curve["timeout_rate"]))))
    moving = n["moving_target"]
    timeouts, crashes = np.nansum(_array(moving["rate"]["timeout"])), np.nansum(_array(moving["rate"]["crash"]))
    rows.append(("moving targets: lowest cell SR; failures timeout vs crash", PAPER["moving_target"],
                 f"{_pct(float(np.nanmin(_array(moving['rate']['success']))))}; "
                 f"timeout share of failures {_pct(timeouts / (timeouts + crashes) if timeouts + crashes else None)}"))
    noise = n["noise"]
    rows.append(("SR by noise sigma", PAPER["noise"],
                 "; ".join(f"{s:g}: {_pct(r, 0)}" for s, r in zip(noise["x_values"], noise["success_rate"]))))
    wd = n["wind_direction"]["curve"]
    rows.append(("SR by psi_w (this policy; E1 against G1: ablations/report.md)",
                 PAPER["wind_direction"],
                 "; ".join(f"{p:g} deg: {_pct(r, 0)}" for p, r in zip(wd["x_values"], wd["success_rate"]))))
    env = n["envelope"]["w_ref"]
    rows.append(("mean ground speed by w_ref", f"{PAPER['envelope']}; {PAPER['albatross_ground_speed']}",
                 "; ".join(f"{w} m/s: {_num(s['mean_ground_speed'], 'm/s', 1)}" for w, s in env.items())))
    d = n["eta_epsilon"]
    rows.append(("eta-epsilon correlation (means)", PAPER["eta_epsilon"],
                 f"r = {_num(d['correlation'])} (eta {_num(d['eta_mean'])}, epsilon {_num(d['epsilon_mean'])}, "
                 f"{d['samples']} windows)"))
    examples = [(title, e) for flights in n["examples"].values() for title, e in flights.items()]
    rows.append(("example flights (outcome)", "; ".join(PAPER[k] for k in
                                                          ("wind_examples", "navigation_examples",
                                                           "wind_direction_examples")),
                 "; ".join(f"{t}: {'none' if e is None else e['outcome']}" for t, e in examples)))
    return ["## Generalization", "", *training_distribution_lines(training_env),
            "### Robustness checks", "",
            "Pooled over the cells below (`GeneralizationSettings.check_*`): success with its Wilson 95 % "
            "interval, and crashes against timeouts among the failures.", ""] + checks_table(n.get("checks", {})) + [
            "", "### Every sweep", "",
            f"{n['episodes_per_cell']} episodes per grid cell, {n['episodes_per_line']} per psi_t-binned cell.", "",
            "Example flights: the first flight with the wanted outcome (success; a timeout for the upwind-moving "
            "target) of a few episodes per condition. The paper's Fig. 4 A/C flight has speed and shear varying "
            "together; `ds_sim.config.WindModulation` modulates one parameter per layer, so "
            "`generalization_wind_examples.png` flies each modulated layer on its own over the map of H(p). "
            "Fig. S1-2 B (a geocentric G1 policy against psi_w, beside egocentric E1 ones) is in "
            "`ablations/report.md`, with the observation study's policies (`python -m ds_mission.sweep "
            "--study obs ... --publish docs/results/ablations`).", ""] + \
        _table(rows) + _figures(n["figures"])


def _array(rows: list) -> np.ndarray:
    return np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)


SECTIONS = {"test": _test, "maps": _maps, "phases": _phases, "control": _control, "generalization": _generalization}


def write_report(out: Path, results: dict[str, Any], header: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``report.json`` (header + every suite's numbers) and ``report.md``."""
    out.mkdir(parents=True, exist_ok=True)
    data = clean({**header, "paper": PAPER, "suites": results})
    json_path = out / "report.json"
    json_path.write_text(json.dumps(data, indent=1))
    lines = ["# Evaluation report", "",
             f"Policy: `{header['policy']}` ({header.get('policy_note', '')})", "",
             f"Command: `{header['command']}`", "",
             f"Seed {header['seed']}, git commit `{header['git_commit']}`, wall time {header['wall_time_s']:.0f} s. "
             "Definitions and protocol: `docs/evaluation.md`. Every number is in `report.json`.", ""]
    training = (header.get("policy_metadata") or {}).get("training") or {}
    training_env = (training.get("config") or {}).get("env")
    for name, numbers in data["suites"].items():
        lines += _generalization(numbers, training_env) if name == "generalization" else SECTIONS[name](numbers)
    md_path = out / "report.md"
    md_path.write_text("\n".join(lines))
    return json_path, md_path
