"""Command line: evaluate a policy file and write figures, ``report.json`` and ``report.md``.

    python -m ds_mission.evaluate --policy PATH|default [PATH ...] --suite test|maps|phases|control|generalization|all
        --out DIR [--episodes N --seed S --workers W]

Several ``--policy`` files (e.g. checkpoints of one run) give the Test SR as mean +- std; the
other suites analyse the first. ``--episodes`` sets every suite's episode count (generalization
cells get a tenth, psi_t-binned ones half; see ``EvaluationSettings.with_episodes``); without
it the paper-sized defaults of :mod:`ds_mission.analysis.config` apply. ``--workers`` > 1 runs the
cells on a local Ray instance (loopback, no dashboard) held for the command. Ctrl-C or SIGTERM:
one line, exit 130, no report (figures of finished suites stay), no Ray process or folder left.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

from ds_mission.analysis.config import SUITES, EvaluationSettings
from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_mission.analysis.ray_runtime import command_workers
from ds_mission.analysis.report import write_report
from ds_mission.analysis.suites import SUITE_FUNCTIONS, SuiteRun
from ds_policy.policy_file import PolicyFileError
from ds_sim.command_line import INTERRUPTED, ArgumentParser, check_output_dir, fail, non_negative_int, positive_int

PROG = "python -m ds_mission.evaluate"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", nargs="+", required=True,
                        help="policy file(s), shipped name ('default') or training run directories (their snapshots)")
    parser.add_argument("--suite", choices=(*SUITES, "all"), default="all")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--episodes", type=positive_int, default=None, help="episodes per suite (quick runs)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--workers", type=positive_int, default=1, help="Ray workers (1: in this process)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="episodes simulated together")
    return parser.parse_args(argv)


def policy_files(specs: list[str]) -> list[str]:
    """Policy files, shipped names and run directories (each stands for its ``snapshot_*.pt``
    files, the paper's fixed late checkpoints) as a list of files and names."""
    out: list[str] = []
    for spec in specs:
        path = Path(spec)
        if path.is_dir():
            snapshots = sorted(path.glob("snapshot_*.pt"), key=lambda p: int(p.stem.removeprefix("snapshot_")))
            if not snapshots:
                raise ValueError(f"{path} holds no snapshot_*.pt policy files (a training run directory has them)")
            out += [str(p) for p in snapshots]
        else:
            out.append(spec)
    return out


def settings_from(args: argparse.Namespace) -> EvaluationSettings:
    settings = EvaluationSettings(seed=args.seed)
    if args.episodes is not None:
        settings = settings.with_episodes(args.episodes)
    if args.batch_size is not None:
        settings = replace(settings, batch_size=args.batch_size)
    return settings


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    settings = settings_from(args)
    progress = _printer()
    try:
        check_output_dir(args.out)
        policies = [resolve_policy(p, settings.torch_threads) for p in policy_files(args.policy)]
        for policy in policies:
            evaluation_config(policy)  # each fits the environment it is evaluated in, before any work
    except (PolicyFileError, ValueError) as exc:
        return fail(PROG, exc)
    suites = list(SUITES) if args.suite == "all" else [args.suite]
    run = SuiteRun(policies, settings, args.out, args.workers, progress)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    results = {}
    try:
        with command_workers(args.workers):
            for name in suites:
                progress(f"== suite {name} ==")
                t0 = time.perf_counter()
                results[name] = SUITE_FUNCTIONS[name](run)
                results[name]["wall_time_s"] = time.perf_counter() - t0
                progress(f"== suite {name} done in {results[name]['wall_time_s']:.0f} s ==")
    except KeyboardInterrupt:
        done = f"suites {', '.join(results)} were done (their figures are in {args.out}), " if results else ""
        print(f"{PROG}: interrupted; {done}no report was written", file=sys.stderr, flush=True)
        return INTERRUPTED
    meta = policies[0].metadata or {}
    header = {
        "policy": " ".join(args.policy),
        "policy_note": f"{meta.get('algorithm', '?')}, observations {policies[0].observation_set}, "
                       f"reward {meta.get('reward', '?')}, {meta.get('training', {}).get('steps', '?')} training steps",
        "policy_metadata": {k: meta.get(k) for k in ("algorithm", "observation_set", "reward", "training",
                                                     "git_commit")},
        "command": "python -m ds_mission.evaluate " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:])),
        "seed": settings.seed,
        "settings": settings.to_dict(),
        "git_commit": _git_commit(),
        "wall_time_s": time.perf_counter() - started,
    }
    json_path, md_path = write_report(args.out, results, header)
    progress(f"wrote {md_path} and {json_path}")
    return 0


def _printer():
    started = time.perf_counter()

    def progress(message: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {message}", flush=True)

    return progress


def _git_commit() -> str:
    from ds_policy.policy_file import git_commit

    return git_commit()


if __name__ == "__main__":
    sys.exit(main())
