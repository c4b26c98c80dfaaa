"""Score the policy files a published ablation folder cites on missions its tables never flew.

    python -m ds_mission.recheck --published docs/results/ablations/paper_steps --out DIR \\
        [--episodes 2000] [--seed 3000000] [--tolerance 4] [--force]

Every row of a published ``ablations.json`` cites, per seed, its trial's final snapshot
(``policy_files``) with that file's Test SR on the tables' own test missions (seeds ``0 ..
test_episodes_per_snapshot - 1`` of the paper's test distribution: ``policy_file_test_sr``). This
command flies each cited file on ``--episodes`` missions of the same distribution with the seeds
``--seed .. --seed + episodes - 1``, missions the tables never use, and writes ``recheck.json``
and ``recheck.md`` into ``--out``: per file its reported and its new success rate (%), their
difference (points) and the largest difference of all. Exit 0 when every file lies within
``--tolerance`` points of its report (issue 20's bar: 4), 1 when one does not (the table marks it).

A table that grew is followed in one of two ways. ``--update`` flies only the files that the
recheck in ``--out`` has not flown at their reported value (a new seed, a trial run again) and
keeps its other rows, on the same missions (``python -m ds_mission.sweep --recheck`` does this
after each publish); ``--force`` flies every file again.

Refused before any flight (exit 2, one line): a ``--published`` without ``ablations.json`` or
one that cites no file, a cited file that is missing or does not fit its environment, missions
that overlap the tables' own (a ``--seed`` below their count), an ``--out`` that cannot be
written or that holds a ``recheck.json`` (a finished recheck is overwritten only with ``--force``
or ``--update``), an ``--update`` whose recheck flew other missions (another ``--episodes`` or
``--seed``) or is not a recheck, ``--update`` with ``--force``. Ctrl-C: one line, exit 130,
nothing written.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_mission.analysis.trial_analysis import snapshot_success_rates
from ds_policy.policy_file import PolicyFileError
from ds_sim.command_line import (FLIGHT_FAILED, INTERRUPTED, SUCCESS, ArgumentParser, check_output_dir, fail,
                                 non_negative_int, positive_float, positive_int)

TOOL = "python -m ds_mission.recheck"
TABLE = "ablations.json"
RESULT = "recheck.json"
FOLDER = "recheck"  # a published folder's own recheck: PUBLISHED/recheck (what ds_mission.summary reads)
RowKey = tuple[str, str, int, float]  # (study, configuration, seed, reported Test SR): a cited file at its reported value


@dataclass(frozen=True)
class CitedFile:
    """One policy file a published table cites: its row (study, configuration, seed), its path
    and its Test SR there (fraction of the tables' own test missions)."""

    study: str
    configuration: str
    seed: int
    path: Path
    reported: float


def read_table(published: Path) -> Any:
    """``published/ablations.json`` as read; ValueError (the one-line refusal) where there is none
    or it is not JSON."""
    path = published / TABLE
    if not path.is_file():
        raise ValueError(f"--published {published}: no {TABLE} there (a folder that a sweep's --publish wrote)")
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        raise ValueError(f"--published {published}: {TABLE} is not an ablation table ({exc!r})") from None


def cited_files(published: Path) -> tuple[list[CitedFile], int]:
    """Every file ``published/ablations.json`` cites, in table order, and the number of the tables'
    own test missions (the largest ``test_episodes_per_snapshot`` of its studies)."""
    table = read_table(published)
    try:
        files = [CitedFile(study, name, int(seed), published / rel, float(reported))
                 for study, rows in table.get("studies", {}).items() for name, row in rows.items()
                 for seed, rel, reported in zip(row["seeds"], row.get("policy_files", []),
                                                row.get("policy_file_test_sr", []))
                 if rel is not None and reported is not None]
        budgets = [int(b.get("test_episodes_per_snapshot", 0)) for b in table.get("budget", {}).values()]
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"--published {published}: {TABLE} is not an ablation table ({exc!r})") from None
    if not files:
        raise ValueError(f"--published {published}: its {TABLE} cites no policy file")
    missing = [str(f.path) for f in files if not f.path.is_file()]
    if missing:
        raise ValueError(f"--published {published}: cited policy files missing: {', '.join(missing)}")
    for cited in files:  # each fits the environment it is flown in, before any flight
        evaluation_config(resolve_policy(str(cited.path)))
    return files, max(budgets, default=0)


def measured_rates(found: dict[str, Any]) -> dict[RowKey, float]:
    """A ``recheck.json``'s (as read) success rates on unseen missions, keyed by :data:`RowKey`;
    KeyError, TypeError or ValueError where it is not a recheck."""
    return {(r["study"], r["configuration"], int(r["seed"]), float(r["reported"])): float(r["rechecked"])
            for r in found["files"]}


def earlier_rates(out: Path, episodes: int, seed: int) -> dict[RowKey, float]:
    """The success rates the recheck in ``out`` measured (none where there is none), keyed by
    (study, configuration, seed, reported Test SR): a file flown again at another reported value
    is not in it. ValueError (the one-line refusal) where that recheck flew other missions than
    ``episodes`` from ``seed`` or is not a recheck."""
    path = out / RESULT
    if not path.exists():
        return {}
    try:
        earlier = json.loads(path.read_text())
        missions = (int(earlier["episodes"]), int(earlier["seed"]))
        rates = measured_rates(earlier)
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"--update: {path} is not a recheck ({exc!r}); give --force to fly every file again") from None
    if missions != (episodes, seed):
        raise ValueError(f"--update: the recheck in {out} flew {missions[0]} missions from seed {missions[1]}; "
                         f"give --episodes {missions[0]} --seed {missions[1]}, or --force to fly every file again")
    return rates


def recheck(files: list[CitedFile], episodes: int, seed: int, tolerance: float,
            progress: Callable[[str], None] = print,
            earlier: dict[RowKey, float] | None = None) -> list[dict[str, Any]]:
    """Each file's success rate on ``episodes`` test missions from seed ``seed`` on, beside its
    report, and whether the two lie within ``tolerance`` points; a file ``earlier`` holds (same
    row, same reported value: :func:`earlier_rates`) keeps that rate and is not flown again."""
    rows = []
    for i, cited in enumerate(files, 1):
        key = (cited.study, cited.configuration, cited.seed, cited.reported)
        kept = earlier is not None and key in earlier
        rate = earlier[key] if kept else snapshot_success_rates([str(cited.path)], episodes, seed=seed)[0]
        difference = 100.0 * (rate - cited.reported)
        rows.append({**asdict(cited), "path": str(cited.path), "rechecked": rate, "difference_points": difference,
                     "within_tolerance": abs(difference) <= tolerance})
        progress(f"[{i}/{len(files)}] {cited.study} {cited.configuration} seed {cited.seed}: "
                 f"reported {100 * cited.reported:.1f} %, {'as flown before' if kept else 'now'} {100 * rate:.1f} %")
    return rows


def markdown(rows: list[dict[str, Any]], published: Path, episodes: int, seed: int, tolerance: float,
             command: str) -> str:
    """The table of ``recheck.md``: one line per cited file, the largest difference last."""
    lines = [f"# The policy files `{published}` cites, on missions its tables never flew", "",
             f"Made by `{command}`. Each file flew {episodes} missions of the paper's test distribution, "
             f"seeds {seed} .. {seed + episodes - 1}; its reported Test SR is on the tables' own missions.", "",
             "| study | configuration | seed | policy file | reported (%) | here (%) | difference (points) | "
             f"within {tolerance:g} points |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        within = "yes" if r["within_tolerance"] else "**no**"
        file = Path(r["path"]).relative_to(published)
        lines.append(f"| {r['study']} | {r['configuration']} | {r['seed']} | `{file}` | {100 * r['reported']:.1f} | "
                     f"{100 * r['rechecked']:.1f} | {_points(r['difference_points'])} | {within} |")
    worst = max(rows, key=lambda r: abs(r["difference_points"]))
    lines += ["", f"Largest difference: {_points(worst['difference_points'])} points ({worst['study']} "
                  f"{worst['configuration']} seed {worst['seed']}).", ""]
    return "\n".join(lines)


def _points(value: float) -> str:
    """A signed difference in points to one decimal, never "-0.0"."""
    return f"{value:+.1f}" if round(value, 1) != 0 else "0.0"


def parse_args(argv: list[str] | None) -> Any:
    parser = ArgumentParser(prog=TOOL, description=__doc__.split("\n\n")[0])
    parser.add_argument("--published", type=Path, required=True, help="a published ablation folder")
    parser.add_argument("--out", type=Path, required=True, help="where recheck.json and recheck.md go")
    parser.add_argument("--episodes", type=positive_int, default=2000, help="missions per file")
    parser.add_argument("--seed", type=non_negative_int, default=3_000_000, help="the first mission's seed")
    parser.add_argument("--tolerance", type=positive_float, default=4.0, help="points a file may lie from its report")
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--force", action="store_true", help="write over a finished recheck in --out, every file flown")
    again.add_argument("--update", action="store_true",
                       help="fly only the files the recheck in --out has not flown at their reported value")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    command = " ".join([TOOL, *(argv if argv is not None else sys.argv[1:])])
    try:
        files, own_missions = cited_files(args.published)
        if args.seed < own_missions:
            raise ValueError(f"--seed {args.seed}: the tables' own test missions are seeds 0 .. {own_missions - 1}; "
                             f"give a seed of {own_missions} or more")
        check_output_dir(args.out)
        if (args.out / RESULT).exists() and not (args.force or args.update):
            raise ValueError(f"--out {args.out} holds a finished recheck ({RESULT}); choose another folder, "
                             "give --update to fly only the files it lacks or --force to fly every file again")
        earlier = earlier_rates(args.out, args.episodes, args.seed) if args.update else None
    except (PolicyFileError, ValueError) as exc:
        return fail(TOOL, exc)
    started = time.perf_counter()
    try:
        rows = recheck(files, args.episodes, args.seed, args.tolerance, earlier=earlier)
    except KeyboardInterrupt:
        print(f"{TOOL}: interrupted; nothing was written", file=sys.stderr, flush=True)
        return INTERRUPTED
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "recheck.md").write_text(markdown(rows, args.published, args.episodes, args.seed, args.tolerance,
                                                  command))
    (args.out / RESULT).write_text(json.dumps({"command": command, "episodes": args.episodes, "seed": args.seed,
                                               "tolerance_points": args.tolerance, "files": rows,
                                               "wall_time_s": time.perf_counter() - started}, indent=1))
    beyond = [r for r in rows if not r["within_tolerance"]]
    print(f"wrote {args.out / 'recheck.md'}: {len(rows)} files, {len(beyond)} beyond {args.tolerance:g} points",
          flush=True)
    return FLIGHT_FAILED if beyond else SUCCESS  # exit 1: a file beyond the tolerance


def follow(published: Path) -> int:
    """``published``'s own recheck (``published/recheck``) brought up to date with its table:
    ``python -m ds_mission.recheck --published PUBLISHED --out PUBLISHED/recheck --update``, its
    exit code (what ``python -m ds_mission.sweep --recheck`` runs after each publish)."""
    return main(["--published", str(published), "--out", str(published / FOLDER), "--update"])
