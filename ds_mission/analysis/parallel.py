"""Run many evaluation cells (one config each), in this process or on a local Ray cluster.

A :class:`Cell` is one Monte Carlo evaluation: a config, an episode count, a seed and what to
keep. Every cell is cut into chunks of ``batch_size`` episodes (chunk j flies the seeds
``seed + j * batch_size ..``) so results depend on the seed and the batch size, never on the
number of workers. A cell's ``reducer`` turns each chunk's evaluation (with trajectories) into
a dict of per-flight or per-sample arrays where the chunk runs, so trajectories never travel;
chunk results are concatenated (an ``"episode"`` array is shifted to the cell's numbering).

``workers > 1`` starts Ray locally: ``ray.init(include_dashboard=False, num_cpus=workers)``
on the loopback address, one CPU and one torch thread per task (:mod:`ray_runtime`, which also
holds Ray for one command and removes it however the command ends).

Progress: a line per finished cell through ``progress``; when stderr is a terminal, also a tqdm
bar over the chunks there (the lines print above it).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from tqdm import tqdm

from ds_mission.analysis.evaluation import CONTROLLERS, Controller, PolicySpec, resolve_policy
from ds_mission.analysis.ray_runtime import start_ray
from ds_sim.rollout import Episodes, Evaluation, Progress, run_batch
from ds_sim.config import EnvConfig
from ds_sim.outcomes import OUTCOME_NAMES

Reducer = Callable[[Evaluation], dict[str, np.ndarray]]


@dataclass(frozen=True)
class Cell:
    """One evaluation: ``episodes`` episodes of ``config`` from ``seed``; ``reset_options`` go
    to every slot; ``reducer`` (run per chunk, needs trajectories) and ``keep`` (return the full
    evaluation with trajectories: small cells only) decide what comes back besides the episode
    summaries. ``key`` identifies the cell in its sweep (e.g. ``(l, M)``)."""

    label: str
    config: EnvConfig
    episodes: int
    seed: int = 0
    key: tuple = ()
    reset_options: dict[str, Any] | None = None
    reducer: Reducer | None = None
    keep: bool = False

    @property
    def record(self) -> bool:
        return self.keep or self.reducer is not None


@dataclass
class CellResult:
    cell: Cell
    episodes: Episodes
    reduced: dict[str, np.ndarray] = field(default_factory=dict)
    evaluation: Evaluation | None = None
    wall_time: float = 0.0


def run_chunk(policy: PolicySpec, cell: Cell, lo: int, hi: int, torch_threads: int = 1) -> CellResult:
    """Episodes lo .. hi - 1 of ``cell`` (seeds ``cell.seed + lo ..``)."""
    act = resolve_policy(policy, torch_threads).act
    evaluation = run_batch(act, cell.config, list(range(cell.seed + lo, cell.seed + hi)), cell.reset_options,
                           record=cell.record)
    reduced = cell.reducer(evaluation) if cell.reducer is not None else {}
    if "episode" in reduced:
        reduced["episode"] = np.asarray(reduced["episode"]) + lo
    return CellResult(cell, evaluation.episodes, reduced, evaluation if cell.keep else None, evaluation.wall_time)


def _merge(cell: Cell, parts: list[CellResult]) -> CellResult:
    reduced = {k: np.concatenate([p.reduced[k] for p in parts]) for k in (parts[0].reduced if parts else {})}
    evaluation = Evaluation.concat([p.evaluation for p in parts]) if cell.keep else None  # type: ignore[misc]
    return CellResult(cell, Episodes.concat([p.episodes for p in parts]), reduced, evaluation,
                      sum(p.wall_time for p in parts))


def _chunks(cells: list[Cell], batch_size: int) -> list[tuple[int, int, int]]:
    return [(c, lo, min(lo + batch_size, cell.episodes))
            for c, cell in enumerate(cells) for lo in range(0, cell.episodes, batch_size)]


def _describe(result: CellResult) -> str:
    ep = result.episodes
    rates = " ".join(f"{name} {100 * ep.is_(name).mean():.1f}%" for name in OUTCOME_NAMES)
    return f"{result.cell.label}: {rates} ({len(ep)} episodes, {result.wall_time:.1f} s)"


def run_cells(
    policy: PolicySpec,
    cells: list[Cell],
    workers: int = 1,
    batch_size: int = 1000,
    torch_threads: int = 1,
    progress: Progress | None = None,
    name: str = "cells",
    bar: bool | None = None,
) -> list[CellResult]:
    """Evaluate every cell; results in the order of ``cells``. A plain callable policy runs in
    this process whatever ``workers`` says (it cannot be shipped to Ray workers by path).
    With ``progress``, a tqdm bar over the chunks on stderr when ``bar`` (None: when stderr is a
    terminal)."""
    chunks = _chunks(cells, batch_size)
    per_cell: list[list[CellResult | None]] = [[None] * -(-cell.episodes // batch_size) for cell in cells]
    results: list[CellResult | None] = [None] * len(cells)
    started = time.perf_counter()
    show_bar = progress is not None and (sys.stderr.isatty() if bar is None else bar)
    chunk_bar = tqdm(total=len(chunks), desc=name, unit="chunk", file=sys.stderr, leave=False, disable=not show_bar)

    def finish(c: int, lo: int, part: CellResult) -> None:
        per_cell[c][lo // batch_size] = part
        chunk_bar.update(1)
        if all(p is not None for p in per_cell[c]):
            results[c] = _merge(cells[c], per_cell[c])  # type: ignore[arg-type]
            if progress is not None:
                done = sum(r is not None for r in results)
                with chunk_bar.external_write_mode():
                    progress(f"[{name}] {done}/{len(cells)} {_describe(results[c])} "  # type: ignore[arg-type]
                             f"[{time.perf_counter() - started:.0f} s]")

    with chunk_bar:
        if workers > 1 and isinstance(policy, (str, os.PathLike, Controller)):
            ray = start_ray(workers)
            remote = ray.remote(num_cpus=1)(run_chunk)
            shipped = policy if isinstance(policy, Controller) else CONTROLLERS.get(str(policy), str(policy))
            pending = {remote.remote(shipped, cells[c], lo, hi, 1): (c, lo) for c, lo, hi in chunks}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                c, lo = pending.pop(ready[0])
                finish(c, lo, ray.get(ready[0]))
        else:
            for c, lo, hi in chunks:
                finish(c, lo, run_chunk(policy, cells[c], lo, hi, torch_threads))
    return results  # type: ignore[return-value]
