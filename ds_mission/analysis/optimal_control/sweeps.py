"""Sweeps of many solves, warm-started along a chain and run in parallel on the project's Ray path.

- Envelope: for each w_ref, the fastest sustained cycle at psi_t = 0, step, .., 180 deg. The
  point at ``start_psi_t_deg`` starts cold; two chains step from it to 180 and to 0 deg, each
  point warm-started from its neighbour (from the last converged one when the neighbour
  failed). Chains are the parallel tasks.
- Minimum wind: for each delta at a fixed z0, two chains from ``start_delta`` (cold) towards the
  thinnest and the thickest layer, each warm-started from its neighbour.

``workers > 1`` runs the chains on a local Ray instance started as the evaluation suites start
theirs (loopback, no dashboard, one CPU and one thread per task).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from ds_mission.analysis.optimal_control.config import SolverSettings, SweepSettings
from ds_mission.analysis.optimal_control.cycles import Cycle, MinWind, WindCase, solve_cycle, solve_min_wind
from ds_sim.config import EnvConfig

Progress = Callable[[str], None]


def _quiet(message: str) -> None:
    """A progress sink that drops the line."""


def _grid(low: float, high: float, step: float) -> list[float]:
    return [float(v) for v in np.round(np.arange(low, high + 1e-9, step), 9)]


def _chains(values: list[float], start: float) -> list[list[float]]:
    """Two chains from ``start``: up through the larger values, down through the smaller."""
    up = [v for v in values if v > start]
    down = sorted((v for v in values if v < start), reverse=True)
    return [c for c in ([start, *up], [start, *down]) if c]


def envelope_chain(wind: WindCase, psi_ts: list[float], settings: SolverSettings, config: EnvConfig) -> list[Cycle]:
    """Solve ``psi_ts`` in order, each warm-started from the last converged cycle."""
    out: list[Cycle] = []
    warm: Cycle | None = None
    for psi in psi_ts:
        cycle = solve_cycle(wind, psi, settings, config, warm)
        if not cycle.ok and warm is not None:
            cycle = solve_cycle(wind, psi, settings, config)  # one cold retry
        warm = cycle if cycle.ok else warm
        out.append(cycle)
    return out


def min_wind_chain(deltas: list[float], z0: float, settings: SolverSettings, config: EnvConfig) -> list[MinWind]:
    """Solve the minimum wind of ``deltas`` in order, each warm-started from the last converged."""
    out: list[MinWind] = []
    warm: MinWind | None = None
    for delta in deltas:
        result = solve_min_wind(delta, z0, settings, config, warm=warm)
        warm = result if result.status == "optimal" else warm
        out.append(result)
    return out


def run_tasks(fn: Callable[..., Any], tasks: list[tuple], workers: int, progress: Progress, name: str) -> list[Any]:
    """``fn(*task)`` for every task, in this process or on ``workers`` Ray workers; results in
    task order; one progress line per finished task."""
    started = time.perf_counter()
    results: list[Any] = [None] * len(tasks)

    def done(i: int, result: Any) -> None:
        results[i] = result
        finished = sum(r is not None for r in results)
        progress(f"[{name}] {finished}/{len(tasks)} chains done [{time.perf_counter() - started:.0f} s]")

    if workers > 1:
        from ds_mission.analysis.ray_runtime import start_ray

        ray = start_ray(workers)
        remote = ray.remote(num_cpus=1)(fn)
        pending = {remote.remote(*task): i for i, task in enumerate(tasks)}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(ready[0])
            done(i, ray.get(ready[0]))
    else:
        for i, task in enumerate(tasks):
            done(i, fn(*task))
    return results


@dataclass
class Envelope:
    """The optimal envelope of one wind: cycles by psi_t (deg), failed points included."""

    wind: WindCase
    cycles: list[Cycle]

    @property
    def failed(self) -> list[Cycle]:
        return [c for c in self.cycles if not c.ok]

    def to_json(self) -> dict[str, Any]:
        return {"w_ref": self.wind.w_ref, "delta": self.wind.delta, "z0": self.wind.z0,
                "psi_w_deg": self.wind.psi_w_deg,
                "points": [{"psi_t_deg": c.psi_t_deg, "status": c.status,
                            "travel_speed": c.travel_speed if c.ok else None,
                            "period_s": c.period_s if c.ok else None, "solver": c.solver_status,
                            "iterations": c.iterations, "solve_time_s": c.solve_time_s} for c in self.cycles],
                "failed_psi_t_deg": [c.psi_t_deg for c in self.failed]}


def envelopes(sweep: SweepSettings, settings: SolverSettings = SolverSettings(), config: EnvConfig = EnvConfig(),
              progress: Progress = _quiet) -> list[Envelope]:
    """One :class:`Envelope` per ``sweep.w_refs`` (module docstring)."""
    psi_ts = _grid(0.0, 180.0, sweep.psi_t_step_deg)
    tasks, owners = [], []
    for w in sweep.w_refs:
        for chain in _chains(psi_ts, sweep.start_psi_t_deg):
            tasks.append((WindCase(w, sweep.delta, sweep.z0), chain, settings, config))
            owners.append(w)
    parts = run_tasks(envelope_chain, tasks, sweep.workers, progress, "envelope")
    out = []
    for w in sweep.w_refs:
        by_psi = {c.psi_t_deg: c for part, o in zip(parts, owners) if o == w for c in part}
        out.append(Envelope(WindCase(w, sweep.delta, sweep.z0), [by_psi[p] for p in sorted(by_psi)]))
    return out


def min_wind_curve(sweep: SweepSettings, settings: SolverSettings = SolverSettings(),
                   config: EnvConfig = EnvConfig(), progress: Progress = _quiet) -> list[MinWind]:
    """The minimum wind for every ``sweep.deltas`` at z0 = ``sweep.min_wind_z0`` on the mesh of
    ``sweep.min_wind_intervals`` intervals, by delta."""
    deltas = sorted({*sweep.deltas, sweep.start_delta})
    settings = replace(settings, intervals=sweep.min_wind_intervals)
    tasks = [(chain, sweep.min_wind_z0, settings, config) for chain in _chains(deltas, sweep.start_delta)]
    parts = run_tasks(min_wind_chain, tasks, sweep.workers, progress, "min-wind")
    by_delta = {m.delta: m for part in parts for m in part}
    return [by_delta[d] for d in deltas]
