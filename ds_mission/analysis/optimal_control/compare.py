"""The planner (``cycle-tracker``) against one or more RL policies on the same missions, suite by
suite.

    python -m ds_mission.optimal_control compare --out docs/results/optimal_control --workers 2 \
        [--policy default --policy paper ...] [--reuse-stale]

Cells (seeds ``seed ..``, the same for every controller: common random numbers), built by the
evaluation suites' own cell builders (``ds_mission.analysis.generalization``) on a reduced grid
(the tracker solves NLPs in flight, ~5-10 s of CPU per mission): the test distribution; the
spatially varying wind for w_ref and psi_w at full intensity M = 1 over l from l_c to 256 m;
moving targets; observation noise. Every controller flies through
``ds_mission.analysis.parallel`` (``run_cells``: chunks of ``batch_size``), success rates with
Wilson 95 % intervals. A cell where two intervals do not overlap is a win for the higher one.

Each policy is named by its file (``fast.pt (default)``). The planner's rows depend on a policy
only through the cell definitions (the noise cells draw in the policy's observation scaling), so
they are cached per cell (:mod:`planner_cache`): the planner flies only the cells whose
definition is not in ``planner_cache.json`` (each written there as soon as it is flown), and
each of its rows says where it was flown.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from dataclasses import dataclass, field
from typing import Any, Callable

from tqdm import tqdm

from ds_mission.analysis.config import GeneralizationSettings
from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_mission.analysis.generalization import task_cells, wind_cells
from ds_mission.analysis.optimal_control.planner_cache import (
    PlannerCache, definition, key_of, planner_cell, provenance, source_digest)
from ds_mission.analysis.parallel import Cell, CellResult, run_cells
from ds_mission.analysis.statistics import rate_summary
from ds_policy.policy_file import POLICY_DIR, default_policy_path, resolve_policy_path

Progress = Callable[[str], None]
PLANNER = "cycle-tracker"


def default_policies() -> tuple[str, ...]:
    """The shipped default and, where ``ds_policy/policies/paper.pt`` exists, ``paper``."""
    return ("default",) + (("paper",) if (POLICY_DIR / "paper.pt").exists() else ())


def policy_label(name: str) -> str:
    """A policy's column name: its file name, with ``(default)`` for the shipped default."""
    path = resolve_policy_path(name)
    return path.name + (" (default)" if path.resolve() == default_policy_path().resolve() else "")


def reduced_grid(per_cell: int = 10, per_line: int = 20) -> GeneralizationSettings:
    """The generalization grid of the comparison, ``per_cell`` missions per wind or moving-target
    cell and ``per_line`` per noise level."""
    return GeneralizationSettings(episodes_per_cell=per_cell, episodes_per_line=per_line,
                                  modulated_parameters=("w_ref", "psi_w"), lengths=(21.35, 87.0, 256.0),
                                  intensities=(1.0,), moving_speeds=(8.0, 16.0), moving_headings_deg=(-90.0, 90.0),
                                  noise_levels=(0.05, 0.1))


@dataclass(frozen=True)
class ComparisonSettings:
    """Policies, episode counts and grids of the comparison (module docstring)."""

    policies: tuple[str, ...] = field(default_factory=default_policies)
    test_episodes: int = 40
    grid: GeneralizationSettings = field(default_factory=reduced_grid)
    seed: int = 0
    batch_size: int = 10


def cells(policy: str, settings: ComparisonSettings) -> dict[str, list[Cell]]:
    """The comparison's cells by suite in ``policy``'s evaluation config (its observation set
    and scaling)."""
    base = evaluation_config(resolve_policy(policy))
    tasks = task_cells(base, settings.grid, settings.seed)
    return {"test": [Cell("test distribution", base, settings.test_episodes, settings.seed, key=())],
            **wind_cells(base, settings.grid, settings.seed),
            "moving_target": tasks["moving_target"], "noise": tasks["noise"]}


def _row(result: CellResult) -> dict[str, Any]:
    ep = result.episodes
    success = ep.is_("success")
    return {"label": result.cell.label, "key": list(result.cell.key), "success": rate_summary(success),
            "crash_rate": float(ep.is_("crash").mean()), "timeout_rate": float(ep.is_("timeout").mean()),
            "mean_success_time_s": float(ep.duration[success].mean()) if success.any() else None,
            "wall_time_s": result.wall_time}


def verdict(planner: dict[str, Any], policy: dict[str, Any]) -> str:
    """"planning" or "feedback" where the Wilson intervals do not overlap, else "tie"."""
    a, b = planner["success"], policy["success"]
    if a["ci_low"] > b["ci_high"]:
        return "planning"
    if b["ci_low"] > a["ci_high"]:
        return "feedback"
    return "tie"


def _fly_one(task: tuple[int, Cell, int]) -> tuple[int, CellResult]:
    """The planner's flights of one cell (index, cell, batch size) in this process, with its index."""
    index, cell, batch_size = task
    return index, run_cells(PLANNER, [cell], 1, batch_size)[0]


def _planner_worker() -> None:
    """A planner worker ignores SIGINT (a terminal's Ctrl-C reaches the whole process group; only
    the command answers it) and gives tqdm a thread lock: its default one is a named semaphore,
    which a terminated worker leaves to the resource tracker ("leaked semaphore objects")."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    tqdm.set_lock(threading.RLock())


def fly_planner(todo: list[Cell], workers: int, batch_size: int, done: Callable[[int, CellResult], None]) -> None:
    """Fly the planner on every cell of ``todo`` in that order (``workers`` processes, each cell
    in one), calling ``done(index, result)`` as each cell finishes. However this ends (an error,
    Ctrl-C, SIGTERM made a ``KeyboardInterrupt``), the worker processes are terminated: a cell
    left flying would go on for minutes of IPOPT solves (:func:`_planner_worker`)."""
    tasks = [(i, cell, batch_size) for i, cell in enumerate(todo)]
    if workers <= 1:
        for task in tasks:
            done(*_fly_one(task))
        return
    pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_planner_worker)
    try:
        for index, result in pool.imap_unordered(_fly_one, tasks):
            done(index, result)
    finally:
        pool.terminate()
        pool.join()  # its queues' semaphores are released here, not left to the resource tracker


def planner_rows(flat: list[Cell], settings: ComparisonSettings, cache: PlannerCache, workers: int,
                 progress: Progress, command: str, digest: str, reuse_stale: bool = False,
                 fly: bool = True) -> dict[str, dict[str, Any]]:
    """The planner's row of every distinct planner cell of ``flat``, by definition key: from
    ``cache`` where it holds the definition (with ``reuse_stale`` also a stale entry), else
    flown and stored there (without ``fly``: left out). Each row adds ``flown`` (commit, date,
    command), ``reused`` and ``stale``; ``digest`` is :func:`planner_cache.source_digest`'s."""
    wanted: dict[str, tuple[Cell, dict[str, Any]]] = {}
    for c in flat:
        pc = planner_cell(c)
        defn = definition(pc, settings.batch_size, digest)
        wanted.setdefault(key_of(defn), (pc, defn))
    rows: dict[str, dict[str, Any]] = {}
    todo: list[str] = []
    for k, (pc, defn) in wanted.items():
        hit = cache.find(defn, reuse_stale)
        if hit is None:
            todo.append(k)
        else:
            rows[k] = {**hit.row, "flown": hit.flown, "reused": True, "stale": hit.stale}
    # cells that no stale entry could stand in for go first, then the stale ones by their last cost
    def order(k: str) -> tuple[bool, float]:
        stale = cache.find(wanted[k][1], True)
        return stale is not None, stale.row["wall_time_s"] if stale is not None else 0.0

    todo.sort(key=order)
    progress(f"[planner] {len(rows)} of {len(wanted)} cells from {cache.path.name}, "
             f"{len(todo)} {'to fly' if fly else 'not flown (no planner flights asked for)'}")
    if not fly:
        return rows

    def done(i: int, result: CellResult) -> None:
        k = todo[i]
        row, flown = _row(result), provenance(command)
        cache.put(wanted[k][1], row, flown)
        rows[k] = {**row, "flown": flown, "reused": False, "stale": False}
        progress(f"[planner] {result.cell.label}: success {row['success']['count']}/{row['success']['trials']} "
                 f"({result.wall_time:.0f} s), stored in {cache.path.name}")

    fly_planner([wanted[k][0] for k in todo], workers, settings.batch_size, done)
    return rows


def compare(settings: ComparisonSettings, workers: int, progress: Progress, cache: PlannerCache, command: str,
            reuse_stale: bool = False, fly_planner_cells: bool = True) -> dict[str, Any]:
    """Fly every cell with every policy and (where not cached, and ``fly_planner_cells``) the
    planner; :func:`table` of the rows."""
    by_policy = {p: cells(p, settings) for p in settings.policies}
    flat = {p: [c for group in suites.values() for c in group] for p, suites in by_policy.items()}
    digest = source_digest()
    planner = planner_rows([c for group in flat.values() for c in group], settings, cache, workers, progress, command,
                           digest, reuse_stale, fly_planner_cells)
    rl = {p: [_row(r) for r in run_cells(p, flat[p], workers, settings.batch_size, progress=progress,
                                         name=policy_label(p))]
          for p in settings.policies}
    return {**table(settings, by_policy, rl, planner, digest), "planner_cache": cache.path.name}


def table(settings: ComparisonSettings, by_policy: dict[str, dict[str, list[Cell]]],
          rl: dict[str, list[dict[str, Any]]], planner: dict[str, dict[str, Any]], digest: str) -> dict[str, Any]:
    """The comparison's JSON: the policies (name, file label, observation scaling), the planner's
    rows by definition key, and by suite each cell's row per policy with the planner row it is
    compared with (``planner_key``), the difference and the verdict (None and ``"not flown"``
    where ``planner`` lacks the row). ``rl[p]`` are policy ``p``'s rows in the order of its
    cells."""
    flat = {p: [c for group in suites.values() for c in group] for p, suites in by_policy.items()}
    labels = {p: policy_label(p) for p in settings.policies}
    out: dict[str, Any] = {
        "policies": [{"name": p, "label": labels[p], "file": resolve_policy_path(p).name,
                      "obs_scaling": flat[p][0].config.obs_scaling} for p in settings.policies],
        "planner": PLANNER, "seed": settings.seed, "batch_size": settings.batch_size, "planner_source": digest,
        "planner_rows": planner, "suites": {}}
    first = settings.policies[0]
    i = 0
    for suite, group in by_policy[first].items():
        rows = []
        for cell in group:
            entry: dict[str, Any] = {"label": cell.label, "key": list(cell.key), "policies": {}}
            for p in settings.policies:
                k = key_of(definition(planner_cell(flat[p][i]), settings.batch_size, digest))
                plan, row = planner.get(k), rl[p][i]
                entry["policies"][labels[p]] = {
                    "policy": row, "planner_key": k,
                    "difference": None if plan is None else plan["success"]["rate"] - row["success"]["rate"],
                    "verdict": "not flown" if plan is None else verdict(plan, row)}
            rows.append(entry)
            i += 1
        out["suites"][suite] = rows
    out["episodes_per_controller"] = sum(c.episodes for c in flat[first])
    return out


def display_rows(comparison: dict[str, Any]) -> list[dict[str, Any]]:
    """One line per (cell, planner row): a cell whose planner row differs between policies (the
    noise cells, for policies of different observation scalings) gives one line per planner
    row, labelled with the scaling, holding the policies compared with it; ``planner`` is None
    where that row was not flown."""
    scaling = {p["label"]: p["obs_scaling"] for p in comparison["policies"]}
    out = []
    for suite, rows in comparison["suites"].items():
        for r in rows:
            groups: dict[str, list[str]] = {}
            for label, entry in r["policies"].items():
                groups.setdefault(entry["planner_key"], []).append(label)
            for k, members in groups.items():
                name = r["label"] if len(groups) == 1 else f"{r['label']} ({scaling[members[0]]} scaling)"
                out.append({"suite": suite, "label": name, "planner": comparison["planner_rows"].get(k), "planner_key": k,
                            "policies": {m: r["policies"][m] for m in members}})
    return out
