"""Run many evaluation cells (one config each), in this process or on a local Ray cluster.

A :class:`Cell` is one Monte Carlo evaluation: a config, an episode count, a seed and what to
keep. Every cell is cut into chunks of ``batch_size`` episodes (chunk j flies the seeds
``seed + j * batch_size ..``) so results depend on the seed and the batch size, never on the
number of workers. A cell's ``reducer`` turns each chunk's evaluation (with trajectories) into
a dict of per-flight or per-sample arrays where the chunk runs, so trajectories never travel;
chunk results are concatenated (an ``"episode"`` array is shifted to the cell's numbering).

``workers > 1`` starts Ray locally: ``ray.init(include_dashboard=False, num_cpus=workers)``
on the loopback address, one CPU and one torch thread per task. :func:`ray_session` holds Ray
for one command (the sweep): a local instance in a temporary folder of its own, shut down and
removed when the command ends, however it ends.

Progress: a line per finished cell through ``progress``; when stderr is a terminal, also a tqdm
bar over the chunks there (the lines print above it).
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np
from tqdm import tqdm

from ds_mission.analysis.evaluation import CONTROLLERS, Controller, PolicySpec, resolve_policy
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
            ray = _start_ray(workers)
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


# Ray waits a fixed 30 s for a new local node's raylet to register; on a machine whose cores are
# all busy (training beside a test run) that can pass: the start is tried again, this often.
LOCAL_START_ATTEMPTS = 3


def _start_ray(workers: int, address: str | None = None, temp_dir: str | None = None) -> Any:
    """Ray, reused if running: with ``address``, the existing cluster there (joined as it is);
    without, a local instance of ``workers`` CPUs on the loopback address, no dashboard, its
    session files in ``temp_dir`` (default Ray's /tmp/ray), started again (up to
    :data:`LOCAL_START_ATTEMPTS` times) where its node timed out during startup. Tasks run with
    one OpenMP/MKL thread."""
    if address is None:
        # Ray resolves 127.0.0.1 to the host's outward address unless it runs as a single-machine
        # instance (its Windows/macOS default): keep every Ray socket on loopback. Read when
        # ray is imported, hence before the import.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    if not ray.is_initialized():
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        runtime_env = {"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}}
        if address is not None:
            ray.init(address=address, runtime_env=runtime_env, logging_level="ERROR")
        else:
            for attempt in range(1, LOCAL_START_ATTEMPTS + 1):
                try:
                    # address="local": a new instance of this process's own, never another sweep's
                    # cluster found through /tmp/ray (it would die with that sweep)
                    ray.init(address="local", include_dashboard=False, num_cpus=workers,
                             _node_ip_address="127.0.0.1", _temp_dir=temp_dir, runtime_env=runtime_env,
                             logging_level="ERROR")
                    break
                except Exception as exc:  # Ray raises a bare Exception for this one
                    if "timed out during startup" not in str(exc) or attempt == LOCAL_START_ATTEMPTS:
                        raise
                    ray.shutdown()  # what the failed start left running
    return ray


def _interrupted(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[Any]:
    """Ray for the ``with`` block. Already running in this process: reused and left running.
    Otherwise started by :func:`_start_ray` (locally in a fresh ``/tmp/ds_ray_*`` folder: a short
    path, as Ray's Unix sockets need) and, when the block ends by any exception, Ctrl-C or
    SIGTERM (made a ``KeyboardInterrupt`` here), shut down: that ends every process of a local
    instance, and its folder is removed; a cluster joined with ``address`` is only left. A
    SIGKILL of this process ends a local instance's processes too (Ray ties them to their
    parent) and leaves only the folder."""
    running = sys.modules.get("ray")
    if running is not None and running.is_initialized():
        yield running
        return
    temp_dir = tempfile.mkdtemp(prefix="ds_ray_") if address is None else None
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM)
    try:
        try:
            ray = _start_ray(workers, address, temp_dir)
        except Exception as exc:  # no cluster there, or it refused us (the token): one line for the command
            if address is None:
                raise
            raise ConnectionError(f"cannot join the Ray cluster at {address}: {type(exc).__name__}: {exc}") from exc
        if main_thread:  # after ray.init, which sets a SIGTERM handler of its own
            signal.signal(signal.SIGTERM, _interrupted)
        yield ray
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        if "ray" in sys.modules:  # imported by _start_ray; shutdown is a no-op where ray.init failed early
            sys.modules["ray"].shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)
