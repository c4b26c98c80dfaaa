"""Ablation studies on Ray: every (configuration, seed) of a study is one Ray task of
``--threads-per-trial`` CPUs (one unless told; and ``--gpus-per-trial`` GPUs).

    python -m ds_mission.sweep --study obs|reward|arch|FILE --seeds K [--seeds-of NAME=K ...] [--only NAME ...]
        (--budget-steps N | --budget-minutes M | both) --out DIR [--profile ppo] [--episodes 1000]
        [--workers 2] [--threads-per-trial 1] [--address ADDR] [--gpus-per-trial G]

A trial trains ``python -m ds_policy.train --config PROFILE`` with its configuration's
overrides, ``seed=k``, ``threads=T`` (``--threads-per-trial``, 1 unless told) and
``device=cpu`` (``device=cuda`` with ``--gpus-per-trial G``: Ray reserves G GPUs, fractions
allowed, for the task) into
``DIR/<study>/<config>/seed<k>``, for its budget: ``--budget-steps N`` environment steps
(``total_steps=N``: the paper's protocol, the same learning on any machine) and/or
``--budget-minutes M`` of CPU time (``budget_minutes=M budget_clock=cpu``: time a trial waits
for the CPU does not count, but the steps M minutes buy differ by machine and load,
docs/training.md). With both,
the run ends at whichever it reaches first. Then the trial evaluates itself by the paper's
protocol: the mean Test SR of its fixed late snapshots (``snapshot_*.pt``, 80-100 % of the
run), ``episodes`` missions each of the paper's test distribution (seeds 0 ..), and the run's
Training SR (last quarter, :mod:`ds_policy.run`). It writes ``result.json`` next to the run.

Storage, with or without a shared folder (docs/cluster.md): the driver writes a marker file with
a fresh token into ``DIR``. A node that sees it (the driver's own, or one mounting the same
shared folder) trains in place. Any other node trains in a node-local scratch folder and sends
the trial's files back through Ray (:data:`~ds_mission.analysis.trial_folder.RETURNED_FILES`
and the snapshots; not ``best.pt``, ``final.pt`` or ``tb/``); the driver writes them,
``result.json`` last. A cut-short trial
continued there gets the driver's copies of those files (``last.ckpt`` first of all) through Ray.

Resumable: a trial with a ``result.json`` of status ``ok`` is skipped; one with a ``last.ckpt``
but no result continues from it (``--resume``); a failed trial is tried again (a failed trial's
files come back too, its ``last.ckpt`` included). A trial that raises, or whose worker or node
dies, is reported as ``failed`` with its error, never dropped. Without ``--address`` Ray starts
locally with ``--workers`` CPUs on the loopback address, in a temporary folder that goes with it
when the sweep ends (Ctrl-C and SIGTERM too: exit 130); with one, the sweep joins that cluster
unchanged. Progress: a line per finished trial, and a tqdm bar over the trials when stderr is a
terminal. ``FILE`` is a JSON or YAML list of ``{"name": ..., "overrides": [...], "profile": ...}``
(profile optional), a user's own study with no code. ``ablation_report`` turns the results into
``ablations.json``, ``report.md`` and training-curve figures; ``--publish DIR`` copies those and
each trial's final snapshot policy (small files only) and training log to ``DIR`` (the
repository's ``docs/results/ablations``). Both are written again each time a trial ends, with
the trials finished so far: a sweep cut short keeps the tables of what it finished, and
``python -m ds_mission.restore`` gives a lost ``DIR`` back its published trials. With
``--publish``, the unfinished trials' checkpoints, logs and snapshots are also copied there
(``unfinished/``) every :data:`STASH_EVERY_S` seconds, after each trial that ends and when the
sweep is interrupted, so that restore can give a new machine a running trial to continue
(:mod:`ds_mission.analysis.unfinished`). ``--recheck`` (with ``--publish``) then brings
``DIR/recheck`` up to date after each publish: every newly cited file flown on missions the
tables never use (``python -m ds_mission.recheck --update``, :mod:`ds_mission.analysis.recheck`);
a file beyond its tolerance or a recheck refused is said in one line and the sweep goes on.

Refused before any trial starts (one line on stderr, exit 2): a count below 1, no budget, a
budget that is not a finite number > 0, an unknown study, profile, configuration or override, an ``--out`` that
cannot be written, ``--threads-per-trial`` above ``--workers`` on a local Ray,
``--gpus-per-trial`` where no node of the cluster has that many GPUs, and ``--recheck`` without
``--publish``.
"""

from __future__ import annotations

import argparse
import json
import math
import secrets
import sys
import tempfile
import time
import traceback
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import yaml
from tqdm import tqdm

from ds_mission.analysis.ray_runtime import ray_session
from ds_mission.analysis.recheck import follow
from ds_mission.analysis.trial_analysis import snapshot_success_rates
from ds_mission.analysis.trial_folder import CHECKPOINT, RESULT_FILE, trial_dir, trial_files, write_atomically
from ds_mission.analysis.unfinished import stash
from ds_policy.config import PROFILES, STUDIES, STUDY_PROFILES, apply_overrides
from ds_policy.train import main as train_main
from ds_sim.command_line import INTERRUPTED, ArgumentParser, check_output_dir, fail, one_line, positive_float, \
    positive_int

TOOL = "python -m ds_mission.sweep"
STASH_EVERY_S = 1200.0  # with --publish: unfinished trials copied there this often (ds_mission.analysis.unfinished)


@dataclass(frozen=True)
class Trial:
    """One (configuration, seed) of a study."""

    study: str
    config: str
    seed: int
    profile: str
    overrides: tuple[str, ...]
    budget_minutes: float  # CPU minutes; 0: no time budget
    episodes: int
    run_dir: str  # on the driver
    device: str = "cpu"  # the trainer's device: cpu, or cuda on the GPUs Ray reserved for the task
    budget_steps: int = 0  # environment steps (total_steps); 0: the profile's own
    threads: int = 1  # the trainer's torch threads, and the CPUs its Ray task holds

    def budget_settings(self) -> list[str]:
        """The trainer's settings of this trial's budget (after the configuration's overrides)."""
        steps = [f"total_steps={self.budget_steps}"] if self.budget_steps else []
        minutes = [f"budget_minutes={self.budget_minutes}", "budget_clock=cpu"] if self.budget_minutes else []
        return steps + minutes

    @property
    def result_path(self) -> Path:
        return Path(self.run_dir) / RESULT_FILE


@dataclass(frozen=True)
class DriverFolder:
    """The driver's ``--out`` as a worker node checks for it: the marker file the driver wrote,
    holding ``token``. A node that reads the token there sees the driver's files."""

    marker: str
    token: str

    def visible(self) -> bool:
        try:
            return Path(self.marker).read_text() == self.token
        except OSError:
            return False


@contextmanager
def driver_folder(out: Path) -> Iterator[DriverFolder]:
    """A fresh marker in ``out`` (created if needed) for the ``with`` block; removed after it."""
    out.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(8)
    marker = out / f".sweep_{token}"
    marker.write_text(token)
    try:
        yield DriverFolder(str(marker), token)
    finally:
        marker.unlink(missing_ok=True)


def load_study(spec: str) -> tuple[str, dict[str, tuple[str | None, list[str]]]]:
    """(study name, configuration -> (profile or None, overrides)) of a built-in study or a file."""
    if spec in STUDIES:
        profiles = STUDY_PROFILES.get(spec, {})
        return spec, {name: (profiles.get(name), list(over)) for name, over in STUDIES[spec].items()}
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"--study must be one of {sorted(STUDIES)} or a JSON/YAML file, got {spec!r}")
    try:
        entries = yaml.safe_load(path.read_text())  # YAML is a superset of JSON
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid JSON or YAML ({exc})") from None
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: a study file is a non-empty list of configurations")
    configs: dict[str, tuple[str | None, list[str]]] = {}
    for entry in entries:
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise ValueError(f"{path}: every configuration needs a 'name', got {entry!r}")
        overrides, profile = entry.get("overrides", []), entry.get("profile")
        if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
            raise ValueError(f"{path}: 'overrides' of {entry['name']!r} must be a list of name=value strings")
        if profile is not None and profile not in PROFILES:
            raise ValueError(f"{path}: unknown profile {profile!r} for {entry['name']!r}; known: {sorted(PROFILES)}")
        configs[entry["name"]] = (profile, overrides)
    return path.stem, configs


def plan(study: str, configs: dict[str, tuple[str | None, list[str]]], seeds: int, profile: str,
         budget_minutes: float, episodes: int, out: Path, seeds_of: dict[str, int] | None = None,
         device: str = "cpu", budget_steps: int = 0, threads: int = 1) -> list[Trial]:
    """Every (configuration, seed) as a :class:`Trial`: seeds 1 .. ``seeds`` (1 .. ``seeds_of[name]``
    for the configurations named there), seed-major (every configuration's seed 1 first), so that a
    sweep stopped early has seen every configuration."""
    counts = {name: (seeds_of or {}).get(name, seeds) for name in configs}
    return [Trial(study, name, seed, configs[name][0] or profile, tuple(configs[name][1]), budget_minutes, episodes,
                  str(trial_dir(out, study, name, seed)), device, budget_steps, threads)
            for seed in range(1, max(counts.values()) + 1) for name in configs if seed <= counts[name]]


def parse_seeds_of(items: list[str], configs: dict[str, Any]) -> dict[str, int]:
    """``NAME=K`` strings -> {NAME: K}; NAME must be a configuration of the study, K >= 1."""
    counts = {}
    for item in items:
        name, _, count = item.rpartition("=")
        if name not in configs or not count.isdigit() or int(count) < 1:
            raise ValueError(f"--seeds-of {item!r}: expected NAME=K with NAME one of {sorted(configs)} and K >= 1")
        counts[name] = int(count)
    return counts


def check_overrides(configs: dict[str, tuple[str | None, list[str]]], profile: str) -> None:
    """Raise ``ValueError`` naming the configuration whose overrides its profile does not have."""
    for name, (own, overrides) in configs.items():
        try:
            apply_overrides(PROFILES[own or profile], overrides)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"configuration {name!r}: {exc}") from None


def failed_result(trial: Trial, error: str) -> dict[str, Any]:
    """The result of ``trial`` as long as it has not succeeded."""
    return {**asdict(trial), "status": "failed", "error": error, "training_sr": None, "test_sr": None,
            "snapshot_test_sr": [], "policy_files": []}


def snapshot_files(summary: dict[str, Any]) -> list[str]:
    """The snapshot file names of a run's ``summary.json``, each once, in the order the run wrote
    them: the final snapshot last (by name, ``snapshot_10358720.pt`` would sort before
    ``snapshot_8310464.pt``)."""
    return list(dict.fromkeys(summary["snapshots"]))


def train_and_evaluate(trial: Trial, where: Path) -> dict[str, Any]:
    """Train (or continue from ``where/last.ckpt``) and evaluate one trial in the folder ``where``;
    its result (policy files named in the driver's ``run_dir``). Exceptions become a ``failed``
    result."""
    result = failed_result(trial, "")
    started = time.time()
    try:
        argv = ["--config", trial.profile, "--run-dir", str(where), *trial.overrides, f"seed={trial.seed}",
                *trial.budget_settings(), f"threads={trial.threads}", f"device={trial.device}"]
        # a trial folder without a checkpoint holds nothing to keep (a finished trial is skipped
        # before this, a failed one is tried again): start it over
        argv.append("--resume" if (where / CHECKPOINT).exists() else "--force")
        code = train_main(argv)
        if code != 0:
            raise RuntimeError(f"python -m ds_policy.train {' '.join(argv)} exited with {code}")
        summary = json.loads((where / "summary.json").read_text())
        files = snapshot_files(summary)
        rates = snapshot_success_rates([str(where / name) for name in files], trial.episodes)
        result.update(status="ok", training_sr=summary["training_sr"], test_sr=float(np.mean(rates)),
                      snapshot_test_sr=rates, policy_files=[str(Path(trial.run_dir) / f) for f in files],
                      steps=summary["steps"], minutes=summary["minutes"], cpu_minutes=summary.get("cpu_minutes"))
    except BaseException as exc:  # SystemExit of the trainer included: the trial fails, the sweep goes on
        result["error"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc(limit=5)
    result["wall_time_s"] = round(time.time() - started, 1)
    return result


def run_trial(trial: Trial, folder: DriverFolder | None = None, resume: list[Any] | tuple = ()) -> dict[str, Any]:
    """One trial where it runs (a Ray task, or anywhere). Where the driver's folder is visible
    (``folder`` None or :meth:`DriverFolder.visible`): trained in ``trial.run_dir``, ``result.json``
    written there. Elsewhere: trained in a scratch folder of this node, from the driver's files
    where ``resume`` holds them (a list with the Ray reference of their :func:`trial_files`,
    fetched only here), and the files come back in the result (``"files"``) for :func:`store`."""
    if folder is None or folder.visible():
        run_dir = Path(trial.run_dir)
        result = {**train_and_evaluate(trial, run_dir), "outputs": "written in place"}
        write_atomically(run_dir / RESULT_FILE, json.dumps(result, indent=1).encode())
        return result
    import ray

    with tempfile.TemporaryDirectory(prefix="ds_trial_") as scratch:
        where = Path(scratch)
        for name, data in (ray.get(resume[0]) if resume else {}).items():
            (where / name).write_bytes(data)
        result = {**train_and_evaluate(trial, where), "outputs": "sent to the driver"}
        result["files"] = trial_files(where)
    return result


def store(trial: Trial, result: dict[str, Any]) -> dict[str, Any]:
    """On the driver: the files a remote trial sent back written into its ``run_dir``,
    ``result.json`` last; the result without them."""
    files = result.pop("files", None)
    if files is not None:
        for name, data in files.items():
            write_atomically(Path(trial.run_dir) / name, data)
        write_atomically(trial.result_path, json.dumps(result, indent=1).encode())
    return result


def finished(trial: Trial) -> dict[str, Any] | None:
    """The stored result of a trial that completed (status ok), else None. ``ValueError`` where
    the stored trial had another profile, overrides, budget or thread count: its folder is not
    this trial's."""
    if not trial.result_path.exists():
        return None
    result = json.loads(trial.result_path.read_text())
    if result.get("status") != "ok":
        return None
    stored = (result.get("profile"), tuple(result.get("overrides", ())), result.get("budget_minutes"),
              result.get("budget_steps", 0), result.get("threads", 1))
    if stored != (trial.profile, trial.overrides, trial.budget_minutes, trial.budget_steps, trial.threads):
        raise ValueError(f"{trial.result_path} holds a finished trial of profile {stored[0]}, overrides "
                         f"{list(stored[1])}, {stored[2]} CPU-minutes, {stored[3]} steps and {stored[4]} threads, "
                         f"not this sweep's ({trial.profile}, {list(trial.overrides)}, {trial.budget_minutes}, "
                         f"{trial.budget_steps}, {trial.threads}); give another --out")
    return result


def check_gpus(ray: Any, gpus: float) -> None:
    """Raise ``ValueError`` unless some live node of the cluster has ``gpus`` GPUs (tasks asking
    for more than any node has would wait for ever)."""
    most = max((node["Resources"].get("GPU", 0.0) for node in ray.nodes() if node["Alive"]), default=0.0)
    if most < gpus:
        where = "no node of the Ray cluster has a GPU" if most == 0 else f"the most on one node is {most:g}"
        raise ValueError(f"--gpus-per-trial {gpus:g}: {where}")


def run_sweep(trials: list[Trial], out: Path, workers: int, address: str | None, progress: Any = print,
              gpus: float = 0.0, stored: list[dict[str, Any] | None] | None = None,
              on_result: Callable[[list[dict[str, Any]]], None] | None = None,
              on_wait: Callable[[], None] | None = None, wait_s: float = STASH_EVERY_S) -> list[dict[str, Any]]:
    """Results of every trial (in the order given): stored ones reused (``stored``, each trial's
    :func:`finished` result where the caller read them already), the rest run as Ray tasks of
    ``trial.threads`` CPUs and ``gpus`` GPUs each, their files in ``out`` (the driver's folder)
    wherever they ran.
    ``ValueError`` (before any trial starts) where no node has ``gpus`` GPUs, or where ``out``
    holds a finished trial of another budget or configuration. ``on_result`` gets the results so
    far (stored ones and those run, in the trials' order) each time a trial ends while others
    still run; ``on_wait`` is called each ``wait_s`` seconds in which none ends."""
    results: list[dict[str, Any] | None] = list(stored) if stored is not None else [finished(t) for t in trials]
    todo = [i for i, r in enumerate(results) if r is None]
    progress(f"{len(trials)} trials: {len(trials) - len(todo)} done before, {len(todo)} to run")
    if not todo:
        return results  # type: ignore[return-value]
    with ray_session(workers, address) as ray, driver_folder(out) as folder:
        if gpus > 0:
            check_gpus(ray, gpus)
        remote = ray.remote(run_trial)
        pending = {}
        for i in todo:  # a cut-short trial's files travel to whichever node continues it
            run_dir = Path(trials[i].run_dir)
            resume = [ray.put(trial_files(run_dir))] if (run_dir / CHECKPOINT).exists() else []
            task = remote.options(num_cpus=trials[i].threads, num_gpus=gpus)
            pending[task.remote(trials[i], folder, resume)] = i
        started = time.perf_counter()
        bar = tqdm(total=len(todo), desc="trials", unit="trial", file=sys.stderr, disable=not sys.stderr.isatty())
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=wait_s if on_wait is not None else None)
            if not ready:
                on_wait()  # type: ignore[misc]
                continue
            i = pending.pop(ready[0])
            try:
                results[i] = r = store(trials[i], ray.get(ready[0]))
            except ray.exceptions.RayError as exc:  # its worker or node died: the trial failed, the sweep goes on
                error = one_line(f"{type(exc).__name__}: {exc}")
                results[i] = r = {**failed_result(trials[i], error), "outputs": "lost"}
                write_atomically(trials[i].result_path, json.dumps(r, indent=1).encode())
            if on_result is not None and pending:
                on_result([result for result in results if result is not None])
            shown = f"test SR {r['test_sr']:.3f}" if r["status"] == "ok" else f"failed: {r['error']}"
            bar.update(1)
            with bar.external_write_mode():
                progress(f"[{len(trials) - len(pending)}/{len(trials)}] {r['study']} {r['config']} seed {r['seed']}: "
                         f"{shown} ({r['outputs']}) [{time.perf_counter() - started:.0f} s]")
        bar.close()
    return results  # type: ignore[return-value]


def gpu_count(text: str) -> float:
    """argparse type of ``--gpus-per-trial``: 0, a fraction of one GPU, or a whole number."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value >= 0 and (value <= 1 or value.is_integer())):
        raise argparse.ArgumentTypeError(f"expected 0, a fraction up to 1 or a whole number of GPUs, got {text!r}")
    return value


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = ArgumentParser(prog=TOOL, description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", required=True, help=f"{', '.join(STUDIES)} or a JSON/YAML file")
    parser.add_argument("--seeds", type=positive_int, default=2, help="seeds 1 .. K per configuration")
    parser.add_argument("--seeds-of", action="append", default=[], metavar="NAME=K",
                        help="another seed count for one configuration (repeatable), e.g. --seeds-of E1=3")
    parser.add_argument("--only", action="append", default=[], metavar="NAME",
                        help="run only these configurations of the study (repeatable); the others keep their results")
    parser.add_argument("--budget-steps", type=positive_int, default=0, metavar="N",
                        help="environment steps per trial (total_steps=N; the schedule and snapshots span them)")
    parser.add_argument("--budget-minutes", type=positive_float, default=0.0, metavar="M",
                        help="training CPU minutes per trial (budget_clock=cpu); with --budget-steps, a cap")
    parser.add_argument("--profile", default="ppo", choices=sorted(PROFILES), help="training profile")
    parser.add_argument("--episodes", type=positive_int, default=1000, help="test missions per snapshot")
    parser.add_argument("--workers", type=positive_int, default=2, help="local Ray CPUs (trials at a time)")
    parser.add_argument("--threads-per-trial", type=positive_int, default=1, metavar="T",
                        help="torch threads of each trial, and the CPUs it holds (trials at a time: workers / T)")
    parser.add_argument("--address", default=None, help="an existing Ray cluster to join (docs/cluster.md)")
    parser.add_argument("--gpus-per-trial", type=gpu_count, default=0.0, metavar="G",
                        help="GPUs Ray reserves for each trial (fractions allowed), which then trains with "
                             "device=cuda (default 0: CPU only, device=cpu)")
    parser.add_argument("--out", type=Path, required=True, help="trial run directories and the tables")
    parser.add_argument("--publish", type=Path, default=None,
                        help="also copy the tables and each trial's final policy file here (e.g. docs/results/ablations)")
    parser.add_argument("--recheck", action="store_true",
                        help="after each publish, fly the newly cited files on unseen missions into PUBLISH/recheck")
    return parser.parse_args(argv)


def selected_study(args: argparse.Namespace) -> tuple[str, dict[str, tuple[str | None, list[str]]], dict[str, int]]:
    """(study name, the configurations ``--only`` keeps, ``--seeds-of`` counts), every override
    checked against its profile; ``ValueError`` for anything refused."""
    study, configs = load_study(args.study)
    seeds_of = parse_seeds_of(args.seeds_of, configs)
    unknown = sorted(set(args.only) - set(configs))
    if unknown:
        raise ValueError(f"--only {unknown}: not configurations of {study} ({sorted(configs)})")
    if args.only:
        configs = {name: value for name, value in configs.items() if name in args.only}
    check_overrides(configs, args.profile)
    return study, configs, seeds_of


def trials_at_a_time(out: Path, study: str, stored: list[dict[str, Any] | None], running: int) -> int:
    """The trials at a time that the study's table states: ``running`` (this call's) when it runs
    a trial (one of ``stored``, each trial's :func:`finished` result, is None), else what
    ``out/ablations.json`` recorded when they ran (a call that only rebuilds or publishes the
    tables does not restate how they were trained)."""
    table = out / "ablations.json"
    if any(r is None for r in stored) or not table.exists():
        return running
    return json.loads(table.read_text()).get("budget", {}).get(study, {}).get("trials_at_a_time", running)


def main(argv: list[str] | None = None) -> int:
    from ds_mission.analysis.ablation_report import publish, write_ablations

    args = parse_args(argv)
    try:
        if not (args.budget_steps or args.budget_minutes):
            raise ValueError("give a budget per trial: --budget-steps N and/or --budget-minutes M")
        if args.address is None and args.threads_per_trial > args.workers:
            raise ValueError(f"--threads-per-trial {args.threads_per_trial} is more than the {args.workers} CPUs "
                             "of --workers: no trial could start")
        study, configs, seeds_of = selected_study(args)
        check_output_dir(args.out)
        if args.publish is not None:
            check_output_dir(args.publish, "--publish")
        elif args.recheck:
            raise ValueError("--recheck flies the files a --publish folder cites: give --publish DIR")
    except ValueError as exc:
        return fail(TOOL, exc)
    device = "cuda" if args.gpus_per_trial > 0 else "cpu"
    # absolute: a Ray worker's current folder is not the driver's (another node, or a shared folder
    # mounted there)
    trials = plan(study, configs, args.seeds, args.profile, args.budget_minutes, args.episodes, args.out.absolute(),
                  seeds_of, device, args.budget_steps, args.threads_per_trial)

    def stash_unfinished() -> None:
        """The running trials' checkpoints copied to ``--publish`` (:mod:`ds_mission.analysis.unfinished`)."""
        if args.publish is not None:
            for name in stash(args.out, args.publish):
                print(f"{name}: its checkpoint stashed in {args.publish}", flush=True)

    try:
        stored = [finished(t) for t in trials]
        budget = {"minutes_per_trial": args.budget_minutes or None, "steps_per_trial": args.budget_steps or None,
                  "clock": "steps" if args.budget_steps else "cpu", "profile": args.profile,
                  # the trials' own (a configuration may train with another profile: STUDY_PROFILES)
                  "algorithm": "/".join(sorted({PROFILES[t.profile].algorithm for t in trials})),
                  "trials_at_a_time": trials_at_a_time(args.out, study, stored, args.workers // args.threads_per_trial),
                  "threads_per_trial": args.threads_per_trial, "test_episodes_per_snapshot": args.episodes,
                  "address": args.address, "gpus_per_trial": args.gpus_per_trial}

        def tables(results: list[dict[str, Any]]) -> Path:
            """The study's tables of ``results`` written (and published): after every trial that
            ends and at the end, so that a sweep cut short has them of every trial it finished."""
            path = write_ablations(args.out, study, results, budget, set(args.only) or None)
            if args.publish is not None:
                publish(args.out, args.publish)
                stash_unfinished()
                if args.recheck and follow(args.publish) != 0:
                    print(f"{TOOL}: the recheck of {args.publish} (above) needs a look; the sweep goes on",
                          file=sys.stderr, flush=True)
            print(f"tables of {len(results)} of {len(trials)} trials written to {path.parent}"
                  + (f" and {args.publish}" if args.publish is not None else ""), flush=True)
            return path

        results = run_sweep(trials, args.out.absolute(), args.workers, args.address, gpus=args.gpus_per_trial,
                            stored=stored, on_result=tables,
                            on_wait=stash_unfinished if args.publish is not None else None)
    except (ValueError, ConnectionError) as exc:
        return fail(TOOL, exc)
    except KeyboardInterrupt:
        stash_unfinished()
        print(f"{TOOL}: interrupted; finished trials are kept in {args.out} (and their tables), the same command "
              "continues", file=sys.stderr, flush=True)
        return INTERRUPTED
    path = tables(results)
    failed = sum(r["status"] != "ok" for r in results)
    print(f"{len(results)} trials, {failed} failed; table in {path}", flush=True)
    return 0 if failed == 0 else 1
