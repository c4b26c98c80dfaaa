"""The paper track's studies, in order, as one command that resumes (docs/training.md, "The paper track").

    python scripts/paper_track_studies.py --out runs/paper [--publish docs/results/ablations] [--workers 2]
        [--from STEP] [--dry-run]

Each step is one ``python -m ds_mission.sweep`` into the same ``--out`` (run in this process,
with its own local Ray session). The PPO trials train the ``paper_track`` profile at one of two
budgets, :data:`STEPS` (80 M) environment steps or the paper's :data:`PAPER_STEPS` (2e8, in
``OUT/paper_steps``: a sweep's ``--out`` holds one budget). At 80 M steps E1 stays below the
issue's 93 % (90.6 % over six seeds), so the studies run again at 2e8 steps, where E1's first
seed scores 97.5 %:

1. ``E1``: the observation study's reference set at 80 M steps, 6 seeds (the issue asks for 5;
   the sixth fills the second core that an odd count leaves idle). Its Test SR says whether the
   budget stands.
2. ``gamma``: the paper's constant 0.995 (its other row, the switch to 0.999, is E1).
3. ``algorithm``: SAC (``paper_track_sac``), one seed at 180 CPU-minutes on both cores
   (``--threads-per-trial 2``): ~1.5 h of wall time, so that it ends within one working session
   (a SAC checkpoint holds its replay buffer, too large to keep anywhere but the run folder).
   With ``gamma`` it says whether the discount or the algorithm makes the two-phase strategy
   emerge, so it runs before the longer tables.
4. ``E1_paper_steps``: E1 seeds 1-5 at 2e8 steps: whether E1 reaches 93 % over five seeds at
   the paper's budget.
5. ``obs_paper_steps``: the other seven observation sets at 2e8 steps, 2 seeds each (E1's five
   reused).
6. ``reward_paper_steps`` (Rwd.1-Rwd.4 at xi_edot = 5) and ``gamma_paper_steps``, 2 seeds each
   at 2e8 steps: studies with no row yet at this budget come before third seeds.
   ``obs_paper_steps_third_seeds`` then gives a third seed to each observation set whose mean
   Test SR over seeds lies within the spread of another set's (three seeds where two means do
   not resolve), read from that folder's ``ablations.json``; with none, it runs nothing.
7. ``obs``, ``obs_third_seeds`` and ``reward``: the same studies at 80 M steps, where the 80 M
   tables are not complete yet; they come last because at that budget E1 stays below 93 %.

Every 2e8-step trial takes ~2.2-2.6 h of one core here, longer than most of a working session:
such trials cross machines as stashed checkpoints (below). ``--workers 1`` in two processes
runs two steps side by side, one trial each.

A finished trial is never run again, so after any stop the same command continues where it
stopped. With ``--publish DIR`` every step publishes its tables as its trials end (its
``--publish``, in ``DIR`` or the step's subfolder of it), and a step first gives ``--out`` back
the trials published there that it lacks (:mod:`ds_mission.analysis.restore`), and the
unfinished trials its sweeps stashed there (:mod:`ds_mission.analysis.unfinished`, every 20 min):
on a new machine, where ``--out`` was lost, the same command goes on from the published tables
and from the stashed checkpoints. Each publish also flies the newly cited files on missions the
tables never use into the published folder's ``recheck/`` (the sweep's ``--recheck``).
``--from STEP`` starts at a later step. The run stops at the first step whose sweep
fails (a failed trial, or input it refuses) with that sweep's exit code. ``--dry-run`` prints
the commands and runs nothing. The architecture study is not a step: at equal steps its larger
networks cost 3-9x a 2x128 trial here, ~3.6-11 h each (docs/performance.md; docs/cluster.md gives
the GPU command).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ds_mission.analysis.ablation_report import LONGER_BUDGET_FOLDER
from ds_mission.analysis.restore import restore
from ds_mission.analysis.statistics import mean_std, separated
from ds_mission.analysis.sweep import main as sweep_main
from ds_mission.analysis.trial_folder import RESULT_FILE, trial_dir
from ds_mission.analysis.unfinished import FOLDER as UNFINISHED
from ds_mission.exit_codes import CANNOT_RUN, INTERRUPTED, ArgumentParser, fail
from ds_sim.command_line import check_output_dir, positive_int

TOOL = "python scripts/paper_track_studies.py"
STEPS = 80_000_000  # environment steps per PPO trial (docs/training.md: why steps, why 80 M)
PAPER_STEPS = 200_000_000  # the paper's training steps
E1_SEEDS = 6
E1_SEEDS_AT_PAPER_STEPS = 5
PPO_BUDGET = ["--profile", "paper_track", "--budget-steps", str(STEPS)]
PAPER_BUDGET = ["--profile", "paper_track", "--budget-steps", str(PAPER_STEPS)]
OBS = ["--study", "obs", "--seeds", "2", "--seeds-of", f"E1={E1_SEEDS}", *PPO_BUDGET]  # every set; E1's seeds reused
OBS_AT_PAPER_STEPS = ["--study", "obs", "--seeds", "2", "--seeds-of", f"E1={E1_SEEDS_AT_PAPER_STEPS}", *PAPER_BUDGET]
PLAN: dict[str, list[str]] = {
    "E1": ["--study", "obs", "--only", "E1", "--seeds", str(E1_SEEDS), *PPO_BUDGET],
    "gamma": ["--study", "gamma", "--seeds", "2", *PPO_BUDGET],
    "algorithm": ["--study", "algorithm", "--seeds", "1", "--threads-per-trial", "2", "--profile", "paper_track",
                  "--budget-minutes", "180"],
    "E1_paper_steps": ["--study", "obs", "--only", "E1", "--seeds", str(E1_SEEDS_AT_PAPER_STEPS), *PAPER_BUDGET],
    "obs_paper_steps": OBS_AT_PAPER_STEPS,
    "reward_paper_steps": ["--study", "reward", "--seeds", "2", *PAPER_BUDGET],
    "gamma_paper_steps": ["--study", "gamma", "--seeds", "2", *PAPER_BUDGET],
    "obs_paper_steps_third_seeds": OBS_AT_PAPER_STEPS,  # with --seeds-of NAME=3 from the table (third_seed_flags)
    "obs": OBS,
    "obs_third_seeds": OBS,
    "reward": ["--study", "reward", "--seeds", "2", *PPO_BUDGET],
}
# a sweep's --out holds one budget: the steps at the paper's steps get their own --out (and --publish) subfolder
SUBFOLDER = {step: LONGER_BUDGET_FOLDER for step, argv in PLAN.items() if str(PAPER_STEPS) in argv}
# step -> the study whose unresolved configurations get a third seed
THIRD_SEED = {"obs_third_seeds": "obs", "obs_paper_steps_third_seeds": "obs"}


def unresolved(table: dict[str, dict], seeds: int = 3) -> list[str]:
    """The configurations of a study's ``ablations.json`` table with fewer than ``seeds`` seeds
    whose mean Test SR over seeds lies within the spread (the larger std over seeds, ddof 1) of
    another configuration's, or that has a single measured seed (no spread): the report's "not
    resolved at this budget"."""
    stats = {}
    for name, row in table.items():
        present = [v for v in row["test_sr"] if v is not None]
        if present:
            found = mean_std(present)
            stats[name] = (found["mean"], found["std"], len(row["seeds"]))
    return [name for name, (mean, std, count) in stats.items() if count < seeds and any(
        not separated(mean - other, std, other_std) for rival, (other, other_std, _) in stats.items() if rival != name)]


def third_seed_flags(out: Path, study: str) -> list[str] | None:
    """``--seeds-of NAME=3`` for each :func:`unresolved` configuration of ``study`` in
    ``out/ablations.json``, and for each with fewer seeds in the table whose third seed has
    finished already (the study's own step rewrites its table with 2 seeds when it runs again:
    a third seed given in an earlier pass stays in); None while that table does not hold it."""
    table = out / "ablations.json"
    studies = json.loads(table.read_text())["studies"] if table.exists() else {}
    if study not in studies:
        return None
    ran = [name for name, row in studies[study].items() if len(row["seeds"]) < 3
           and (trial_dir(out, study, name, 3) / RESULT_FILE).exists()]
    names = unresolved(studies[study])
    return [flag for name in studies[study] if name in names or name in ran for flag in ("--seeds-of", f"{name}=3")]


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog=TOOL, description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="the sweeps' folder (trials and tables)")
    parser.add_argument("--workers", type=positive_int, default=2, help="trials at a time")
    parser.add_argument("--from", dest="start", choices=list(PLAN), default="E1", help="the first step to run")
    parser.add_argument("--publish", type=Path, default=None,
                        help="each step's tables, policies and logs also here as its trials end (docs/results/ablations); "
                             "trials published here that --out lacks are restored into it first")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = parser.parse_args(argv)
    try:
        check_output_dir(args.out)
        if args.publish is not None:
            check_output_dir(args.publish, "--publish")
    except ValueError as exc:
        return fail(TOOL, exc)
    steps = list(PLAN)[list(PLAN).index(args.start):]
    for number, step in enumerate(steps, 1):
        out = args.out / SUBFOLDER.get(step, "")
        published = args.publish / SUBFOLDER.get(step, "") if args.publish is not None else None
        if published is not None and not args.dry_run and any(
                (published / name).exists() for name in ("ablations.json", UNFINISHED)):
            count = restore(published, out.absolute(), progress=lambda line: None)
            if count:
                print(f"[{number}/{len(steps)}] {step}: {count} trials given back from {published} into {out} "
                      "(finished, or stashed unfinished)", flush=True)
        extra: list[str] | None = []
        if step in THIRD_SEED:
            extra = third_seed_flags(out, THIRD_SEED[step])
            if not extra:
                print(f"[{number}/{len(steps)}] {step}: " + ("decided from the table once its study has run"
                      if extra is None else "every mean resolves against the others; nothing to run"), flush=True)
                if extra is None and not args.dry_run:
                    return fail(TOOL, ValueError(f"{out / 'ablations.json'} holds no {THIRD_SEED[step]} study"))
                continue
        sweep_argv = [*PLAN[step], *extra, "--workers", str(args.workers), "--out", str(out),
                      *(["--publish", str(published), "--recheck"] if published is not None else [])]
        print(f"[{number}/{len(steps)}] {step}: python -m ds_mission.sweep {' '.join(sweep_argv)}", flush=True)
        if args.dry_run:
            continue
        code = sweep_main(sweep_argv)
        if code == CANNOT_RUN:  # refused before any trial: the sweep's own line says why
            return code
        if code != 0:
            why = "interrupted" if code == INTERRUPTED else "a failed trial"
            print(f"{TOOL}: step {step} ended with exit code {code} ({why}); the same command continues it",
                  file=sys.stderr, flush=True)
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
