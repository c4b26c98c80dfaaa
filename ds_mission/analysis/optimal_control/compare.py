"""The planner (``cycle-tracker``) against the RL policy on the same missions, suite by suite.

    python -m ds_mission.optimal_control compare --out docs/results/optimal_control --workers 2

Cells (seeds ``seed ..``, the same for both controllers: common random numbers), built by the
evaluation suites' own cell builders (``ds_mission.analysis.generalization``) on a reduced grid
(the tracker solves NLPs in flight, ~5-10 s of CPU per mission): the test distribution; the
spatially varying wind for w_ref and psi_w at full intensity M = 1 over l from l_c to 256 m;
moving targets; observation noise. Both controllers fly through ``ds_mission.analysis.parallel``
(``run_cells``: chunks of ``batch_size``, Ray workers), success rates with Wilson 95 %
intervals. A cell where the two intervals do not overlap is a win for the higher one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from ds_mission.analysis.config import GeneralizationSettings
from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_mission.analysis.generalization import task_cells, wind_cells
from ds_mission.analysis.parallel import Cell, CellResult, run_cells
from ds_mission.analysis.statistics import rate_summary

Progress = Callable[[str], None]
PLANNER = "cycle-tracker"


def reduced_grid(per_cell: int = 10, per_line: int = 20) -> GeneralizationSettings:
    """The generalization grid of the comparison, ``per_cell`` missions per wind or moving-target
    cell and ``per_line`` per noise level."""
    return GeneralizationSettings(episodes_per_cell=per_cell, episodes_per_line=per_line,
                                  modulated_parameters=("w_ref", "psi_w"), lengths=(21.35, 87.0, 256.0),
                                  intensities=(1.0,), moving_speeds=(8.0, 16.0), moving_headings_deg=(-90.0, 90.0),
                                  noise_levels=(0.05, 0.1))


@dataclass(frozen=True)
class ComparisonSettings:
    """Episode counts and grids of the comparison (module docstring)."""

    policy: str = "default"
    test_episodes: int = 40
    grid: GeneralizationSettings = field(default_factory=reduced_grid)
    seed: int = 0
    batch_size: int = 10


def cells(settings: ComparisonSettings) -> dict[str, list[Cell]]:
    """The comparison's cells by suite (the RL policy's observation set; the planner flies E1)."""
    base = evaluation_config(resolve_policy(settings.policy))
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


def compare(settings: ComparisonSettings, workers: int, progress: Progress) -> dict[str, Any]:
    """Fly every cell with both controllers; rows by suite with the difference and verdict."""
    suites = cells(settings)
    flat = [c for group in suites.values() for c in group]
    results = {}
    for name in (settings.policy, PLANNER):
        results[name] = run_cells(name, flat, workers, settings.batch_size, progress=progress, name=name)
    out: dict[str, Any] = {"policy": settings.policy, "planner": PLANNER, "seed": settings.seed,
                           "batch_size": settings.batch_size, "suites": {}}
    i = 0
    for suite, group in suites.items():
        rows = []
        for _ in group:
            rl, plan = _row(results[settings.policy][i]), _row(results[PLANNER][i])
            rows.append({"label": rl["label"], "key": rl["key"], "policy": rl, "planner": plan,
                         "difference": plan["success"]["rate"] - rl["success"]["rate"], "verdict": verdict(plan, rl)})
            i += 1
        out["suites"][suite] = rows
    out["episodes_per_controller"] = sum(c.episodes for c in flat)
    return out
