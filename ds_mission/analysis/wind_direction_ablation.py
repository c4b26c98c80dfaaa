"""Fig. S1-2 B from the observation study: success rate against the wind direction psi_w for the
egocentric E1 and geocentric G1 policies the study trained (the paper: egocentric > 99 % for
every psi_w, geocentric falling to 0 % away from the psi_w = 90 deg it was trained at).

Each policy flies the generalization suite's wind-direction cells (``GeneralizationSettings``:
psi_w in -90 .. 180 deg, the paper's test distribution otherwise) with ``episodes`` missions per
direction; the curve per configuration is the mean and std over its seeds.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ds_mission.analysis.config import GeneralizationSettings  # noqa: E402
from ds_mission.analysis.evaluation import evaluation_config, resolve_policy  # noqa: E402
from ds_mission.analysis.generalization import rate_curve, task_cells  # noqa: E402
from ds_mission.analysis.parallel import run_cells  # noqa: E402

CONFIGS = ("E1", "G1")  # the egocentric and geocentric halves of Fig. S1-2


def direction_curve(policy_file: Path, episodes: int, seed: int = 0) -> dict[str, Any]:
    """Success (and crash, timeout) rate against psi_w (deg) of one policy file."""
    handle = resolve_policy(str(policy_file))
    settings = replace(GeneralizationSettings(), episodes_per_line=episodes)
    cells = task_cells(evaluation_config(handle), settings, seed)["wind_direction"]
    return rate_curve(run_cells(handle.spec, cells), "psi_w_deg")


def wind_direction_table(policies: dict[str, list[Path]], episodes: int) -> dict[str, Any]:
    """{config: {"psi_w_deg": [...], "success_rate": [[per seed] per direction], "files": [...]}}"""
    table: dict[str, Any] = {}
    for name, files in policies.items():
        curves = [direction_curve(f, episodes) for f in files]
        table[name] = {"psi_w_deg": curves[0]["x_values"], "episodes_per_direction": episodes,
                       "success_rate": [c["success_rate"] for c in curves],
                       "crash_rate": [c["crash_rate"] for c in curves], "files": [str(f) for f in files]}
    return table


def wind_direction_figure(table: dict[str, Any], path: Path) -> Path:
    """Success rate against psi_w: mean and std band over seeds per configuration."""
    fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
    for name, row in table.items():
        rates = 100 * np.array(row["success_rate"])
        mean, std = rates.mean(axis=0), rates.std(axis=0)
        ax.plot(row["psi_w_deg"], mean, marker="o", label=f"{name} ({len(rates)} seeds)")
        ax.fill_between(row["psi_w_deg"], mean - std, mean + std, alpha=0.2)
    ax.axvline(90.0, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("wind direction psi_w (deg); trained at 90")
    ax.set_ylabel("success rate (%)")
    ax.set_title("Fig. S1-2 B at the observation study's budget")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report_lines(table: dict[str, Any]) -> list[str]:
    """The Markdown section of the ablation report."""
    directions = next(iter(table.values()))["psi_w_deg"]
    lines = ["## Wind direction (Fig. S1-2 B)", "",
             "The observation study's E1 and G1 policies (each trial's final snapshot) on the generalization "
             f"suite's wind-direction cells, {next(iter(table.values()))['episodes_per_direction']} missions per "
             "direction; success rate in %, mean +- std over seeds. The paper: egocentric > 99 % for every psi_w, "
             "geocentric falling to 0 % away from 90 deg.", "",
             "| configuration | " + " | ".join(f"{d:g} deg" for d in directions) + " |",
             "|---|" + "---|" * len(directions)]
    for name, row in table.items():
        rates = 100 * np.array(row["success_rate"])
        cells = [f"{m:.1f} +- {s:.1f}" if len(rates) > 1 else f"{m:.1f}"
                 for m, s in zip(rates.mean(axis=0), rates.std(axis=0, ddof=1) if len(rates) > 1 else rates[0])]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return [*lines, "", "![wind direction](wind_direction.png)", ""]
