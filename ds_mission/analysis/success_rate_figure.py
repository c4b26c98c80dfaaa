"""The paper's Tables 1, 2 and S1 as a picture: per configuration of a study, our Test SR over
seeds (each seed's 5-snapshot mean as a dot, their mean as a bar with the std over seeds) beside
the paper's mean +- std over its five seeds. Success rates in percent of test missions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ds_mission.analysis.statistics import mean_std  # noqa: E402

FIGURE = "test_sr_{study}.png"  # beside report.md, one per study


def paper_value(text: str) -> tuple[float, float | None] | None:
    """The paper's "mean +- std" (percent) as numbers; (0, None) for a failure the paper gives as
    "fails" or "0.0"; None where it gives no number ("-")."""
    if text == "fails":
        return 0.0, None
    if text == "-":
        return None
    mean, _, std = text.partition("+-")
    return float(mean), float(std) if std.strip() else None


def success_rate_figure(table: dict[str, dict[str, Any]], paper: dict[str, tuple[str, str]], title: str,
                        path: Path) -> Path | None:
    """Draw ``table`` (the study's rows of ``ablations.json``, fractions) beside ``paper`` (name ->
    (Training SR, Test SR) as the report prints them) into ``path``; the configurations the paper
    has but the study has not run get only the paper's mark. None (nothing written) when neither
    side has a number."""
    names = [*table, *(name for name in paper if name not in table)]
    ours = {name: [v for v in table[name]["test_sr"] if v is not None] if name in table else [] for name in names}
    theirs = {name: paper_value(paper[name][1]) if name in paper else None for name in names}
    if not any(ours.values()) and not any(theirs.values()):
        return None
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(names) + 2), 4.5), layout="constrained")
    labelled: set[str] = set()

    def once(label: str) -> str | None:
        """``label`` the first time (one legend entry per kind of mark), None after."""
        first = label not in labelled
        labelled.add(label)
        return label if first else None

    for x, name in enumerate(names):
        if ours[name]:
            stats = mean_std(ours[name])
            ax.bar(x - 0.18, 100 * stats["mean"], width=0.34, color="tab:blue", alpha=0.35,
                   yerr=None if stats["std"] is None else 100 * stats["std"], capsize=4,
                   label=once("ours: mean +- std over seeds"))
            ax.scatter(np.full(len(ours[name]), x - 0.18), 100 * np.asarray(ours[name]), color="tab:blue", s=16,
                       zorder=3, label=once("ours: one seed"))
        if theirs[name] is not None:
            mean, std = theirs[name]
            ax.errorbar(x + 0.18, mean, yerr=std, fmt="D", color="tab:red", capsize=4, markersize=6,
                        label=once("the paper: mean +- std over 5 seeds"))
    counts = {name: len(ours[name]) for name in names}
    ax.set_xticks(range(len(names)), [f"{name}\n({counts[name]} seed{'' if counts[name] == 1 else 's'})"
                                      for name in names], fontsize=8)
    ax.set_ylabel("Test SR (% of test missions)")
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.set_ylim(0, 102)
    ax.grid(axis="y", alpha=0.3)
    fig.legend(fontsize=7, loc="outside lower center", ncol=3)
    ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
