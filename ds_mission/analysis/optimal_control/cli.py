"""Command line of the optimal-control side (``python -m ds_mission.optimal_control``).

    cycle    --w-ref W --delta D --z0 Z --psi-t DEG [--psi-w DEG] --json OUT.json
    min-wind --delta D --z0 Z --json OUT.json
    envelope --w-ref W [W ...] [--delta D --z0 Z --step DEG --workers N --policy-report report.json] --out DIR
    results  --out DIR [--workers N --policy P --policy-report report.json --reuse-solves]
    compare  --out DIR [--workers N --policy P [--policy P ...] --reuse-stale --no-planner-flights
             --test-episodes N --per-cell N --per-line N]
    min-wind-range --out DIR

``cycle`` and ``min-wind`` write the JSON of :meth:`Cycle.to_json` / :meth:`MinWind.to_json`
(SI units, radians, ``ds_sim``'s frames) whatever the solver status (the status is in the file
and on stdout) and exit 0 when the solve succeeded, 1 when it failed. Bad input (a number that
must be finite and > 0, fewer than 4 ``--intervals``, an output that cannot be written) exits 2
with a one-line message before any solve (ds_mission/exit_codes.py's table). ``envelope`` writes
``envelope.json`` and ``envelope.png`` (with the policy's envelope overlaid when
``--policy-report`` names an evaluation report). ``results --reuse-solves`` keeps the solves of
``DIR/results.json`` (refused where they are missing or were made with other solver settings) and
redoes the policy's side only: the boundary map flown, the report's envelope and eta-epsilon, the
figures and ``summary.md``. ``compare`` reads and extends
``DIR/planner_cache.json`` (``planner_cache.py``) and writes ``comparison.json``,
``comparison.png`` and ``summary.md``; ``min-wind-range`` draws ``min_wind_range.png`` from
``DIR/results.json`` and rewrites ``summary.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from ds_mission.analysis.optimal_control.config import SolverSettings, SweepSettings
from ds_mission.analysis.optimal_control.cycles import WindCase, check_psi_t, solve_min_wind, solve_request
from ds_mission.analysis.optimal_control.summary import write_summary
from ds_mission.analysis.ray_runtime import command_workers
from ds_sim.command_line import (FLIGHT_FAILED, INTERRUPTED, SUCCESS, ArgumentParser, check_output_dir,
                                 check_output_file, fail, int_at_least, positive_float, positive_int)

PROG = "python -m ds_mission.optimal_control"


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cycle = sub.add_parser("cycle", help="the fastest periodic cycle along psi_t")
    cycle.add_argument("--w-ref", type=float, required=True, help="wind above the layer, m/s")
    cycle.add_argument("--psi-t", type=float, required=True, help="travel direction relative to the wind, deg")
    minimum = sub.add_parser("min-wind", help="the smallest w_ref with a periodic cycle")
    for p in (cycle, minimum):
        p.add_argument("--delta", type=float, required=True, help="layer thickness, m")
        p.add_argument("--z0", type=float, required=True, help="layer centre height, m")
        p.add_argument("--psi-w", type=float, default=90.0, help="wind direction, deg (default 90)")
        p.add_argument("--json", type=Path, required=True, help="output file")
        p.add_argument("--intervals", type=int_at_least(4), default=SolverSettings.intervals,
                       help="collocation intervals (>= 4)")
    env = sub.add_parser("envelope", help="optimal envelopes over psi_t = 0 .. 180 deg")
    env.add_argument("--w-ref", type=float, nargs="+", required=True)
    env.add_argument("--delta", type=float, default=SweepSettings.delta)
    env.add_argument("--z0", type=float, default=SweepSettings.z0)
    env.add_argument("--step", type=positive_float, default=SweepSettings.psi_t_step_deg, help="psi_t step, deg")
    env.add_argument("--workers", type=positive_int, default=1, help="Ray workers (1: in this process)")
    env.add_argument("--policy-report", type=Path, default=None, help="an evaluation report.json to overlay")
    env.add_argument("--out", type=Path, required=True)
    res = sub.add_parser("results", help="every committed result: envelopes, minimum wind, eta-epsilon, summary")
    res.add_argument("--out", type=Path, required=True)
    res.add_argument("--workers", type=positive_int, default=1, help="Ray workers (1: in this process)")
    res.add_argument("--policy", default="default", help="the RL policy flown for the boundary map")
    res.add_argument("--policy-report", type=Path, default=Path("docs/results/report.json"),
                     help="the policy's evaluation report (envelope, eta-epsilon)")
    res.add_argument("--reuse-solves", action="store_true",
                     help="keep the solves of OUT/results.json and redo the policy's side only (minutes, not hours)")
    rng = sub.add_parser("min-wind-range", help="Fig. 1E: the minimum wind over delta beside the study's range, "
                                                "from OUT/results.json (no solve)")
    rng.add_argument("--out", type=Path, required=True, help="the folder of results.json")
    cmp = sub.add_parser("compare", help="the planner (cycle-tracker) against the RL policy, suite by suite")
    cmp.add_argument("--out", type=Path, required=True)
    cmp.add_argument("--workers", type=positive_int, default=1, help="Ray workers (1: in this process)")
    cmp.add_argument("--policy", action="append", default=None,
                     help="an RL policy, one column each (repeat it; default: default, and paper where "
                          "ds_policy/policies/paper.pt exists)")
    cmp.add_argument("--reuse-stale", action="store_true",
                     help="take a cached planner row flown with other planner sources (marked stale)")
    cmp.add_argument("--no-planner-flights", action="store_true",
                     help="fly no planner cell: a cell without a cached planner row shows 'not flown'")
    cmp.add_argument("--test-episodes", type=positive_int, default=None, help="missions of the test distribution")
    cmp.add_argument("--per-cell", type=positive_int, default=None, help="missions per wind / moving-target cell")
    cmp.add_argument("--per-line", type=positive_int, default=None, help="missions per noise level")
    return parser


def _validate(args: argparse.Namespace) -> None:
    """Every input and the output path, before any solve; raises ``ValueError``."""
    if args.command in ("cycle", "min-wind"):
        check_output_file(args.json, "--json")
    else:
        check_output_dir(args.out)
    if args.command == "compare":
        _validate_compare(args)
    if args.command == "min-wind-range" and not (args.out / "results.json").is_file():
        raise ValueError(f"no {args.out / 'results.json'}: run `results --out {args.out}` first")
    if args.command == "results":
        _validate_results(args)
    if args.command in ("results", "compare", "min-wind-range"):
        return
    winds = getattr(args, "w_ref", 0.0)
    for w in winds if isinstance(winds, list) else [winds]:
        WindCase(w, args.delta, args.z0, getattr(args, "psi_w", 90.0)).validate()
    if args.command == "cycle":
        check_psi_t(args.psi_t)


def _validate_results(args: argparse.Namespace) -> None:
    """``--policy`` names a policy file; ``--policy-report``, when it exists, is a JSON object
    (read into ``args.report``); with ``--reuse-solves``, ``OUT/results.json`` holds today's
    solves (read into ``args.previous``)."""
    from ds_mission.analysis.optimal_control.results import reused_solves
    from ds_policy.policy_file import resolve_policy_path

    if not resolve_policy_path(args.policy).is_file():
        raise ValueError(f"--policy {args.policy}: no policy file {resolve_policy_path(args.policy)}")
    args.report = _read_json(args.policy_report, "--policy-report") if args.policy_report.exists() else None
    if args.reuse_solves:
        previous = args.out / "results.json"
        if not previous.is_file():
            raise ValueError(f"--reuse-solves: no {previous}: run `results --out {args.out}` first")
        args.previous = reused_solves(_read_json(previous, "--reuse-solves"))


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{what}: {path} is not readable JSON ({error})") from error
    if not isinstance(data, dict):
        raise ValueError(f"{what}: {path} is not a JSON object")
    return data


def _validate_compare(args: argparse.Namespace) -> None:
    """Every ``--policy`` names a policy file; the planner cache, if there is one, is readable."""
    from ds_mission.analysis.optimal_control.planner_cache import CACHE_FILE, PlannerCache
    from ds_policy.policy_file import resolve_policy_path

    for name in args.policy or ():
        if not resolve_policy_path(name).is_file():
            raise ValueError(f"--policy {name}: no policy file {resolve_policy_path(name)}")
    try:
        PlannerCache.load(args.out / CACHE_FILE)
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as error:
        raise ValueError(f"{args.out / CACHE_FILE}: not a planner cache ({error})") from error


def main(argv: list[str] | None = None) -> None:
    """Run the command line and exit with its status (0 done, 1 a failed solve, 2 bad input, 130
    interrupted)."""
    sys.exit(run(argv))


def run(argv: list[str] | None = None) -> int:
    """The command line's work; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        _validate(args)
    except ValueError as error:
        return fail(PROG, error)
    try:
        with command_workers(getattr(args, "workers", 1)):
            return _work(args)
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted; what it had written is kept (the planner cache keeps every "
              f"cell flown)", file=sys.stderr, flush=True)
        return INTERRUPTED


def _work(args: argparse.Namespace) -> int:
    """The checked command's work; returns the exit status."""
    started = time.perf_counter()
    if args.command == "envelope":
        return _envelope(args, started)
    if args.command == "results":
        return _results(args, started)
    if args.command == "compare":
        return _compare(args, started)
    if args.command == "min-wind-range":
        return _min_wind_range(args)
    settings = SolverSettings(intervals=args.intervals)
    if args.command == "cycle":
        result = solve_request(WindCase(args.w_ref, args.delta, args.z0, args.psi_w), args.psi_t, settings)
        data = result.to_json()
        line = f"cycle: {result.status} ({result.solver_status}), travel speed {data['travel_speed']} m/s"
    else:
        result = solve_min_wind(args.delta, args.z0, settings, psi_w_deg=args.psi_w)
        data = result.to_json()
        line = f"min-wind: {result.status}, w_ref_min {data['w_ref_min']} m/s"
    write_json(args.json, data)
    print(f"{line} [{time.perf_counter() - started:.2f} s] -> {args.json}")
    return SUCCESS if result.status == "optimal" else FLIGHT_FAILED


def _envelope(args: argparse.Namespace, started: float) -> int:
    from ds_mission.analysis.optimal_control.figures import envelope_polar
    from ds_mission.analysis.optimal_control.sweeps import envelopes

    sweep = replace(SweepSettings(), w_refs=tuple(args.w_ref), delta=args.delta, z0=args.z0,
                    psi_t_step_deg=args.step, workers=args.workers)
    results = [e.to_json() for e in envelopes(sweep, progress=_printer(started))]
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "envelope.json", {"envelopes": results, "command": _command()})
    policy = None
    if args.policy_report is not None:
        policy = json.loads(args.policy_report.read_text())["suites"]["generalization"]["envelope"]
    envelope_polar(results, policy, args.out / "envelope.png")
    for e in results:
        print(f"w_ref {e['w_ref']:g} m/s: {len(e['points']) - len(e['failed_psi_t_deg'])}/{len(e['points'])} "
              f"points optimal; failed at psi_t = {e['failed_psi_t_deg']}")
    print(f"wrote {args.out / 'envelope.json'} and {args.out / 'envelope.png'} [{time.perf_counter() - started:.0f} s]")
    return 0


def _results(args: argparse.Namespace, started: float) -> int:
    from ds_mission.analysis.optimal_control.results import add_policy_side, solve_all

    args.out.mkdir(parents=True, exist_ok=True)
    if args.reuse_solves:
        data = add_policy_side(args.previous, args.out, _printer(started), args.policy, args.report)
    else:
        data = solve_all(args.out, args.workers, _printer(started), args.policy, args.report)
    data["command"] = _command()
    data["policy_report"] = str(args.policy_report)
    write_json(args.out / "results.json", data)
    summary = write_summary(args.out)
    print(f"wrote {args.out / 'results.json'} and {summary} [{time.perf_counter() - started:.0f} s]")
    return 0


def _min_wind_range(args: argparse.Namespace) -> int:
    from ds_mission.analysis.optimal_control.results import min_wind_range_figure

    figure = min_wind_range_figure(json.loads((args.out / "results.json").read_text())["min_wind"], args.out)
    summary = write_summary(args.out)
    print(f"wrote {figure} and {summary}")
    return 0


def _compare(args: argparse.Namespace, started: float) -> int:
    from ds_mission.analysis.optimal_control.compare import ComparisonSettings, compare, reduced_grid
    from ds_mission.analysis.optimal_control.figures import comparison_chart
    from ds_mission.analysis.optimal_control.planner_cache import CACHE_FILE, PlannerCache

    sizes = {k: v for k, v in (("per_cell", args.per_cell), ("per_line", args.per_line)) if v is not None}
    settings = ComparisonSettings(grid=reduced_grid(**sizes))
    if args.policy:
        settings = replace(settings, policies=tuple(dict.fromkeys(args.policy)))
    if args.test_episodes is not None:
        settings = replace(settings, test_episodes=args.test_episodes)
    cache = PlannerCache.load(args.out / CACHE_FILE)
    data = compare(settings, args.workers, _printer(started), cache, _command(), args.reuse_stale,
                   not args.no_planner_flights)
    data["command"] = _command()
    data["wall_time_s"] = time.perf_counter() - started
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "comparison.json", data)
    comparison_chart(data, args.out / "comparison.png")
    summary = write_summary(args.out)
    print(f"wrote {args.out / 'comparison.json'}, comparison.png and {summary} [{data['wall_time_s']:.0f} s]")
    return 0


def _printer(started: float):
    def progress(message: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {message}", flush=True)

    return progress


def _command() -> str:
    return "python -m ds_mission.optimal_control " + " ".join(sys.argv[1:])


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
