"""``summary.md``: the paper's statement next to each optimal-control number, with the command
that produced it, from ``results.json`` (the ``results`` command) and ``comparison.json`` (the
``compare`` command) in the same folder; a missing file leaves its section out."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

PAPER = {
    "envelope": "Fig. 5 C: numerically optimal envelopes (IPOPT, chen2025optimal) for w_ref = 6, 10, 18 m/s; "
                "\"Compared to IPOPT-based optimal solutions, the RL policy more closely matches experimentally "
                "observed trends\" (Fig. 5 A-C)",
    "min_wind": "Fig. 1 E: \"the minimum wind-speed boundary (left region infeasible)\"; Methods: w_ref >= 6 m/s "
                "because \"realistic thresholds exceed the idealized value of ~3.7 m/s by 50 %\"",
    "theory": "thin-shear theory (Bousquet et al. 2017, reference card): W* = 3^(3/4) v_c / (sqrt(2) "
              "max(C_L^1.5/C_D)) ~ 1 m/s as delta -> 0; finite thickness raises it",
    "range": "Fig. 1 E: the minimum wind-speed boundary beside the (w_ref, delta) range of training and test; "
             "the paper cites Bousquet et al. 2017 (\"Optimal dynamic soaring consists of successive shallow arcs\", "
             "J. R. Soc. Interface 14:20170496) for the boundary",
    "eta_epsilon": "Fig. 5 D, F: \"both the RL policy and IPOPT solutions exhibit a clear trade-off structure, "
                   "with epsilon decreasing as eta increases\"",
    "planning": "\"dynamic soaring does not require explicit cycle-level planning\"; \"predefined cyclic "
                "trajectories may become suboptimal, dynamically infeasible, or fail altogether when the flow "
                "deviates from assumed structures\" (Introduction, Discussion)",
}


def _f(value: float | None, digits: int = 1, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}{(' ' + unit) if unit else ''}"


def _pct(summary: dict[str, Any]) -> str:
    return (f"{100 * summary['rate']:.1f} % [{100 * summary['ci_low']:.1f}, {100 * summary['ci_high']:.1f}] "
            f"(n = {summary['trials']})")


def _report_policy(data: dict[str, Any]) -> str:
    """The RL policy of the evaluation report that the envelope and eta-epsilon rows quote."""
    label = data.get("policy_report_label")
    return f"RL policy {label}" if label else "RL policy"


def _envelope(data: dict[str, Any]) -> list[str]:
    out = ["## Ground-speed envelope (Fig. 5 A against C)", "", f"Paper: {PAPER['envelope']}.", "",
           "![envelope](envelope.png)", "",
           "| w_ref (m/s) | optimal travel speed: psi_t = 0 / 90 / 180 deg (m/s) | fastest (psi_t) | "
           f"{_report_policy(data)} mean ground speed (m/s) | points optimal | failed psi_t (deg) |",
           "|---|---|---|---|---|---|"]
    policy = data.get("policy_envelope") or {}
    for env in data["envelopes"]:
        ok = {p["psi_t_deg"]: p["travel_speed"] for p in env["points"] if p["status"] == "optimal"}
        best = max(ok, key=ok.get) if ok else None
        rl = policy.get(f"{env['w_ref']:g}", {}).get("mean_ground_speed")
        out.append(f"| {env['w_ref']:g} | {_f(ok.get(0.0))} / {_f(ok.get(90.0))} / {_f(ok.get(180.0))} | "
                   f"{_f(ok.get(best)) if best is not None else 'n/a'} ({_f(best, 0)} deg) | {_f(rl)} | "
                   f"{len(ok)}/{len(env['points'])} | {env['failed_psi_t_deg'] or 'none'} |")
    return out + ["", "The optimal cycles fly at the load limit n = 3 with airspeeds of 35-45 m/s (the model has no "
                  "other speed limit); the policy's envelope is its ground speed against its instantaneous heading "
                  "(docs/evaluation.md), the optimal one the mean travel speed against the travel direction.", ""]


def _range_sentence(ok: list[dict[str, Any]], m: dict[str, Any]) -> str:
    """Where the minimum-wind curve lies against the study's range (``EnvConfig``'s)."""
    from ds_sim.config import EnvConfig

    lo, hi = EnvConfig().scenario.delta_range
    inside = [c["w_ref_min"] for c in ok if lo <= c["delta"] <= hi]
    if not inside:
        return "No converged minimum lies within the study's delta range."
    return (f"Over the study's delta range ({lo:g}-{hi:g} m) the minimum is {min(inside):.2f}-{max(inside):.2f} m/s, "
            f"against the range's lower end w_ref = {m['training_range_low']:g} m/s: the whole training and test "
            f"box lies {m['training_range_low'] / max(inside):.1f}x or more above this simulator's boundary.")


def _min_wind(data: dict[str, Any]) -> list[str]:
    m = data["min_wind"]
    ok = [c for c in m["curve"] if c["status"] == "optimal"]
    failed = [c["delta"] for c in m["curve"] if c["status"] != "optimal"]
    rows = " ".join(f"{c['delta']:g}: {c['w_ref_min']:.2f};" for c in ok)
    out = ["## Minimum wind for sustained soaring (Fig. 1 E-F)", "", f"Paper: {PAPER['min_wind']}.",
           f"Theory: {PAPER['theory']}.", "", "![minimum wind](min_wind.png)", "",
           f"- minimum w_ref (m/s) by delta (m) at z0 = {m['z0']:g} m: {rows} failed at delta = {failed or 'none'}",
           f"- thin-shear theory for this bird: W* = {m['thin_shear_theory']:.2f} m/s; training range lower end: "
           f"{m['training_range_low']:g} m/s"]
    b = m.get("policy_boundary_map")
    if b:
        row = {w: r for w, r in zip(b["w_ref"], b["success_rate"])}
        cells = "; ".join(f"{w:g} m/s: {min(r) * 100:.0f}-{max(r) * 100:.0f} %" for w, r in row.items())
        out.append(f"- RL policy ({b['policy']}) success over delta in [{min(b['delta']):g}, {max(b['delta']):g}] m, "
                   f"{b['episodes_per_cell']} missions per cell: {cells}")
    out += ["", f"Paper: {PAPER['range']}.", "", "![minimum wind beside the range](min_wind_range.png)", "",
            "`python -m ds_mission.optimal_control min-wind-range --out docs/results/optimal_control` (from "
            "`results.json`, no solve). The curve is this project's own minimum (IPOPT on `ds_sim`'s model, "
            f"z0 = {m['z0']:g} m). Of Bousquet et al. 2017 only the abstract and introduction could be read offline "
            "(the stored PMC page, PMC5665832): no numbers for how their minimum grows with the thickness, so no "
            "curve of theirs is drawn; the dotted line is their thin-shear limit W* evaluated for this bird by the "
            f"formula above (not checked against the article's text). {_range_sentence(ok, m)}"]
    return out + [""]


def _eta_epsilon(data: dict[str, Any]) -> list[str]:
    rows = [r for r in data["eta_epsilon"] if r["status"] == "optimal"]
    n_failed = len(data["eta_epsilon"]) - len(rows)
    out = ["## Travel efficiency against energy efficiency (Fig. 5 D-F)", "", f"Paper: {PAPER['eta_epsilon']}.", "",
           "![eta-epsilon](eta_epsilon.png)", ""]
    if len(rows) >= 2:
        import numpy as np

        eta, eps = np.array([r["eta"] for r in rows]), np.array([r["epsilon"] for r in rows])
        corr = float(np.corrcoef(eta, eps)[0, 1])
        out.append(f"- optimal cycles (psi_t 60-120 deg, w_ref 6-18 m/s, climb -6..4 m per period): {len(rows)} "
                   f"converged, {n_failed} failed; eta {eta.min():.2f}-{eta.max():.2f}, epsilon "
                   f"{eps.min():.2f}-{eps.max():.2f}, correlation(eta, epsilon) = {corr:+.2f}")
    rl = data.get("policy_eta_epsilon")
    if rl:
        source = data.get("policy_report", "docs/results/report.json")
        out.append(f"- {_report_policy(data)} windows ({source}): eta mean {_f(rl.get('eta_mean'), 2)}, epsilon "
                   f"mean {_f(rl.get('epsilon_mean'), 2)}, correlation {_f(rl.get('correlation'), 2)}")
    return out + ["- definitions: docs/evaluation.md, \"Optimal cycles: travel and energy efficiency\"", ""]


def _flown(row: dict[str, Any] | None) -> str:
    if row is None:
        return "not flown: `compare` without `--no-planner-flights` flies it"
    f = row["flown"]
    how = "stale cache entry" if row["stale"] else "cache" if row["reused"] else "flown in this run"
    note = f"; {f['note']}" if f.get("note") else ""
    return f"{how}: {f['commit']}, {f['date']}{note}"


def _stale_checks(folder: Path, digest: str) -> list[str]:
    """Cells of ``planner_cache.json`` flown both with today's planner sources (``digest``) and
    with others: both rows side by side (a check of the stale ones)."""
    path = folder / "planner_cache.json"
    if not path.exists():
        return []
    groups: dict[str, list[dict[str, Any]]] = {}
    for entry in json.loads(path.read_text())["entries"].values():
        bare = {k: v for k, v in entry["definition"].items() if k != "planner_source"}
        groups.setdefault(json.dumps(bare, sort_keys=True), []).append(entry)
    out = []
    for entries in groups.values():
        now = [e for e in entries if e["definition"]["planner_source"] == digest]
        for e in (e for e in entries if now and e["definition"]["planner_source"] != digest):
            a, b = now[0], e

            def said(x: dict[str, Any]) -> str:
                r = x["row"]
                return (f"{r['success']['count']}/{r['success']['trials']}, mean success time "
                        f"{_f(r['mean_success_time_s'], 3, 's')}")

            out.append(f"- {a['row']['label']}: today's sources ({a['flown']['commit']}) {said(a)}; "
                       f"stale entry ({b['flown']['commit']}) {said(b)}")
    return out


def _comparison(cmp: dict[str, Any], folder: Path) -> list[str]:
    from ds_mission.analysis.optimal_control.compare import display_rows

    labels = [p["label"] for p in cmp["policies"]]
    names = ", ".join(f"`{p['label']}` ({p['obs_scaling']} observation scaling)" for p in cmp["policies"])
    out = ["## The planner against the RL policies", "", f"Paper: {PAPER['planning']}.", "",
           "![comparison](comparison.png)", "",
           f"RL policies: {names}. Same missions for every controller (seeds from {cmp['seed']}, chunks of "
           f"{cmp['batch_size']}), {cmp['episodes_per_controller']} missions per controller. Success with Wilson "
           "95 % intervals; verdict (planner against each policy) where the intervals do not overlap. A noise "
           "cell draws its noise in the policy's observation scaling, so policies of different scalings face "
           "different planner rows there.", "",
           "| suite | cell | " + " | ".join(labels) + " | planner (cycle-tracker) | "
           + " | ".join(f"planner - {label}: verdict" for label in labels) + " |",
           "|---|---|" + "---|" * (2 * len(labels) + 1)]
    lines = display_rows(cmp)
    for r in lines:
        rl = [_pct(r["policies"][m]["policy"]["success"]) if m in r["policies"] else "(other scaling)" for m in labels]
        diff = [("not flown" if r["planner"] is None else
                 f"{100 * r['policies'][m]['difference']:+.1f} pp: {r['policies'][m]['verdict']}")
                if m in r["policies"] else "" for m in labels]
        plan = "not flown" if r["planner"] is None else _pct(r["planner"]["success"])
        out.append(f"| {r['suite']} | {r['label']} | " + " | ".join(rl) + f" | {plan} | " + " | ".join(diff) + " |")
    out += ["", f"Planner rows and where they come from (`{cmp.get('planner_cache', 'planner_cache.json')}` beside "
            f"this file, keyed by each cell's full definition and the planner's source digest "
            f"`{cmp['planner_source'][:12]}`; docs/optimal-control.md):", ""]
    sources: dict[str, list[str]] = {}
    for r in lines:
        sources.setdefault(_flown(r["planner"]), []).append(f"{r['suite']}: {r['label']}")
    out += [f"- {source}: " + "; ".join(names) for source, names in sources.items()]
    stale = [r for r in lines if r["planner"] is not None and r["planner"]["stale"]]
    if stale:
        out += ["", f"{len(stale)} planner rows are stale: flown with other planner or simulator sources than "
                "today's (see each row's commit); `compare` without `--reuse-stale` re-flies them."]
    if "paper.pt" not in [p["file"] for p in cmp["policies"]]:
        also = " ".join(f"--policy {p['name']}" for p in cmp["policies"])
        out += ["", "The paper-track policy `paper.pt` is not in this table (it was not shipped when this ran); "
                f"`python -m ds_mission.optimal_control compare --out docs/results/optimal_control --workers 2 {also} "
                "--policy paper --reuse-stale --no-planner-flights` adds its column and flies only the RL policies "
                "(its planner rows come from the cache where its cells' definitions match, e.g. the noise cells of "
                "a policy of the same observation scaling); without the two flags it also flies every planner cell "
                "missing or stale."]
    checks = _stale_checks(folder, cmp["planner_source"])
    if checks:
        out += ["", "Cells flown with both today's sources and older ones (a check of the stale rows):", "", *checks]
    return out + [""]


def write_summary(folder: Path) -> Path:
    """Write ``folder/summary.md`` from the JSON files there."""
    lines = ["# Optimal control against the RL policy", "",
             "Method: docs/optimal-control.md. Every number below is in `results.json` / `comparison.json` beside "
             "this file and comes from the command given.", ""]
    results, comparison = folder / "results.json", folder / "comparison.json"
    if results.exists():
        data = json.loads(results.read_text())
        if data.get("solves_command"):
            lines += [f"Envelopes, minimum wind, eta-epsilon solved by `{data['solves_command']}`; the RL policy's side "
                      f"(its boundary map, envelope and eta-epsilon) by `{data['command']}`", ""]
        else:
            lines += [f"Envelopes, minimum wind, eta-epsilon: `{data['command']}`", ""]
        lines += _envelope(data) + _min_wind(data) + _eta_epsilon(data)
    if comparison.exists():
        cmp = json.loads(comparison.read_text())
        lines += [f"Planner against policies: `{cmp['command']}` ({cmp['wall_time_s'] / 60:.0f} min)", ""]
        lines += _comparison(cmp, folder)
    lines += ["Solve times: `OMP_NUM_THREADS=1 python benchmarks/optimal_control.py` (docs/performance.md).", ""]
    path = folder / "summary.md"
    path.write_text("\n".join(lines))
    return path
