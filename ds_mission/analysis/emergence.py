"""What makes the two-phase strategy emerge (docs/training.md, "The paper track"): for each
studied setting, the share of successful flights that have a t* (the soaring-to-gliding switch,
Methods) beside the share of the configuration that setting changes, with the verdict the seed
spreads allow.

The share is a fraction per seed, read from ``ablations.json`` (``two_phase[k]["t_star_share"]``
of each trial's final snapshot on 1000 test missions). A difference is *resolved* where it is
larger than both configurations' standard deviations over seeds (ddof 1; never with one seed on
a side), the rule the report's orderings use; otherwise the data do not say the setting moves the
share. Beside it, the exact two-sided Mann-Whitney p of the two sets of seeds says how much a few
seeds can tell (two seeds against six, every one below: p = 0.071).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import mannwhitneyu  # noqa: E402

from ds_mission.analysis.statistics import mean_std, separated, unresolved_reason  # noqa: E402

# study -> (the factor it varies, in words; (study, configuration) of the reference it is compared with)
FACTORS: dict[str, tuple[str, tuple[str, str]]] = {
    "gamma": ("discount", ("obs", "E1")),
    "algorithm": ("algorithm", ("obs", "E1")),
    "reward": ("reward", ("reward", "rwd1")),
    "obs": ("observation set", ("obs", "E1")),
}
FIGURE = "two_phase_emergence.png"  # beside report.md
PAPER_SHARE = "> 96 %"  # the paper's share of trajectories with the two phases (SiR, Methods)


# what two studies' ``budget`` entries must share for their trials to have had the same budget:
# key -> its value where a table predates the key
SAME_BUDGET = {"minutes_per_trial": None, "steps_per_trial": None, "profile": None, "threads_per_trial": 1,
               "test_episodes_per_snapshot": 1000}


def same_budget(first: dict[str, Any], second: dict[str, Any]) -> bool:
    """Whether two ``budget`` entries of ``ablations.json`` gave their trials the same budget:
    minutes, steps, profile, threads and test missions (:data:`SAME_BUDGET`)."""
    return all(first.get(key, default) == second.get(key, default) for key, default in SAME_BUDGET.items())


def t_star_shares(row: dict[str, Any]) -> list[float]:
    """The t* share (fraction) of each seed of a configuration row that has its two-phase figures."""
    return [f["t_star_share"] for f in row.get("two_phase", []) if f and f.get("t_star_share") is not None]


def compare(shares: list[float], reference: list[float]) -> tuple[float, str, bool]:
    """(difference of the means in percentage points, verdict, resolved) of a setting's t* shares
    against its reference's: 'higher' or 'lower', with 'not resolved' where the difference lies
    within the larger of the two standard deviations or one side has one seed; 'the same' where the
    means agree to the 0.1 point the table shows."""
    setting, ref = mean_std(shares), mean_std(reference)
    difference = setting["mean"] - ref["mean"]
    if round(100 * difference, 1) == 0:
        return 0.0, "the same (to 0.1 points)", False
    direction = "higher" if difference > 0 else "lower"
    resolved = separated(difference, setting["std"], ref["std"])
    reason = unresolved_reason(setting["std"], ref["std"])
    return 100 * difference, direction if resolved else f"{direction}, not resolved ({reason})", resolved


def rank_p(shares: list[float], reference: list[float]) -> float:
    """The exact two-sided Mann-Whitney p of a setting's seeds against its reference's."""
    return float(mannwhitneyu(shares, reference, alternative="two-sided", method="exact").pvalue)


def _percent(fractions: list[float]) -> str:
    stats = mean_std(fractions)
    return f"{100 * stats['mean']:.1f}" + ("" if stats["std"] is None else f" +- {100 * stats['std']:.1f}")


def comparisons(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Each studied setting that has two-phase figures beside a reference that has them too:
    factor, setting, its shares, the reference's name and shares, and whether both studies ran
    at the same budget."""
    studies, budgets = data["studies"], data["budget"]
    found = []
    for study, (factor, (ref_study, ref_name)) in FACTORS.items():
        reference = t_star_shares(studies.get(ref_study, {}).get(ref_name, {}))
        for name, row in studies.get(study, {}).items():
            shares = t_star_shares(row)
            if (study, name) == (ref_study, ref_name) or not shares or not reference:
                continue
            found.append({"factor": factor, "setting": name, "shares": shares, "reference": ref_name,
                          "reference_shares": reference, "narrow_range": narrow_range(row),
                          "same_budget": same_budget(budgets.get(study, {}), budgets.get(ref_study, {}))})
    return found


def narrow_range(row: dict[str, Any]) -> str | None:
    """The psi_t ranges (deg) a configuration's curricula reached where one of them falls short of
    the test missions' 0-180 deg, as the report writes them; None where each covers them."""
    ranges = [r for r in row.get("curriculum_range_deg", []) if r]
    if all(lo <= 0.0 and hi >= 180.0 for lo, hi in ranges):
        return None
    return ", ".join(sorted({f"[{lo:.0f}, {hi:.0f}]" for lo, hi in ranges}))


def emergence_lines(data: dict[str, Any]) -> list[str]:
    """The report's section on what makes the two-phase strategy emerge: one table row per
    :func:`comparisons` entry, the settings whose difference is resolved and the figure
    (:data:`FIGURE`, drawn by :func:`emergence_figure`). Empty while there is no comparison. A
    setting whose curriculum fell short of 0-180 deg (:func:`narrow_range`) is never counted as
    resolved: its successful flights are another mix of missions."""
    rows, resolved = [], []
    for c in comparisons(data):
        difference, verdict, is_resolved = compare(c["shares"], c["reference_shares"])
        if c["narrow_range"]:  # its successful flights are the missions inside its range: another mix
            verdict += (f" (its curriculum reached {c['narrow_range']} deg only: a share over other missions, "
                        "not comparable one to one)")
            is_resolved = False
        rows.append(f"| {c['factor']} | {c['setting']} | {', '.join(f'{100 * s:.1f}' for s in c['shares'])} | "
                    f"{_percent(c['shares'])} | {c['reference']} | {_percent(c['reference_shares'])} | "
                    f"{difference:+.1f} | {rank_p(c['shares'], c['reference_shares']):.3f} | "
                    f"{verdict}{'' if c['same_budget'] else ' (the two studies have different budgets)'} |")
        if is_resolved:
            resolved.append(f"{c['factor']} ({c['setting']}: {verdict} than {c['reference']} by {abs(difference):.1f} points)")
    if not rows:
        return []
    spread = t_star_shares(data["studies"].get("obs", {}).get("E1", {}))
    span = f" E1's own seeds span {100 * min(spread):.1f}-{100 * max(spread):.1f} %." if spread else ""
    conclusion = ("Resolved at this budget: " + "; ".join(resolved) + "." if resolved else
                  "No setting studied so far moves the share beyond the seed spread of the configuration it changes." + span)
    return ["## What makes the two-phase strategy emerge", "",
            "The share of successful flights that have a t* (each trial's final snapshot, 1000 test missions), per "
            "seed, for each setting studied beside the configuration it changes (the discount, algorithm and "
            "observation set against E1; the rewards against Rwd.1 at the same weights). A difference is resolved "
            "where it is larger than both standard deviations over seeds (never with one seed on a side); the "
            "exact two-sided Mann-Whitney p of "
            f"the two sets of seeds says how much so few seeds can tell. The paper: {PAPER_SHARE}.", "",
            "| factor | setting | t* share per seed (%) | mean +- std (%) | against | its mean +- std (%) | "
            "difference (points) | Mann-Whitney p | verdict |", "|---|---|---|---|---|---|---|---|---|",
            *rows, "", conclusion, "", f"![two-phase emergence]({FIGURE})", ""]


def emergence_figure(data: dict[str, Any], path: Path) -> Path | None:
    """Each :func:`comparisons` entry as a pair of columns (the reference, the setting): one dot
    per seed, the mean as a bar with the std over seeds, the paper's 96 % as a line. None (and
    nothing written) without a comparison."""
    found = comparisons(data)
    if not found:
        return None
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(found) + 2), 4.5), layout="constrained")
    ticks, labels = [], []
    for i, c in enumerate(found):
        for offset, name, shares, colour in ((0.0, c["reference"], c["reference_shares"], "tab:gray"),
                                             (0.8, c["setting"], c["shares"], "tab:blue")):
            x = 2.2 * i + offset
            stats = mean_std(shares)
            ax.bar(x, 100 * stats["mean"], width=0.7, color=colour, alpha=0.35,
                   yerr=None if stats["std"] is None else 100 * stats["std"], capsize=4)
            ax.scatter(np.full(len(shares), x), 100 * np.asarray(shares), color=colour, s=18, zorder=3)
            ticks.append(x)
            labels.append(f"{name}\n({c['factor']})" if offset else name)
    ax.axhline(96, color="tab:red", linestyle="--", linewidth=1)
    ax.text(ticks[0] - 0.35, 97, "the paper: > 96 %", color="tab:red", fontsize=8, va="bottom")
    ax.set_xticks(ticks, labels, fontsize=8)
    ax.set_ylabel("successful flights with a t* (%)")
    ax.set_ylim(0, 102)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("What makes the two-phase strategy emerge:\neach setting (blue) beside the configuration it changes (grey)",
                 fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
