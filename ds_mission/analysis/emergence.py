"""What makes the two-phase strategy emerge (issue 20, item 5): for each studied setting, the share
of successful flights that have a t* (the soaring-to-gliding switch, Methods) beside the share of
the configuration that setting changes, with the verdict the seed spreads allow.

The share is a fraction per seed, read from ``ablations.json`` (``two_phase[k]["t_star_share"]``
of each trial's final snapshot on 1000 test missions). A difference is *resolved* where it is
larger than both configurations' standard deviations over seeds (ddof 1), the rule the report's
orderings use; otherwise the data do not say the setting moves the share.
"""

from __future__ import annotations

from typing import Any

from ds_mission.analysis.statistics import mean_std

# study -> (the factor it varies, in words; (study, configuration) of the reference it is compared with)
FACTORS: dict[str, tuple[str, tuple[str, str]]] = {
    "gamma": ("discount", ("obs", "E1")),
    "algorithm": ("algorithm", ("obs", "E1")),
    "reward": ("reward", ("reward", "rwd1")),
    "obs": ("observation set", ("obs", "E1")),
}
BUDGET_KEYS = ("minutes_per_trial", "steps_per_trial", "profile")  # what makes two studies' budgets equal
PAPER_SHARE = "> 96 %"  # the paper's share of trajectories with the two phases (SiR, Methods)


def t_star_shares(row: dict[str, Any]) -> list[float]:
    """The t* share (fraction) of each seed of a configuration row that has its two-phase figures."""
    return [f["t_star_share"] for f in row.get("two_phase", []) if f and f.get("t_star_share") is not None]


def compare(shares: list[float], reference: list[float]) -> tuple[float, str]:
    """(difference of the means in percentage points, verdict) of a setting's t* shares against
    its reference's: 'higher' or 'lower', with 'not resolved' where the difference lies within
    the larger of the two standard deviations (0 for a single seed)."""
    setting, ref = mean_std(shares), mean_std(reference)
    difference = 100 * (setting["mean"] - ref["mean"])
    spread = 100 * max(setting["std"] or 0.0, ref["std"] or 0.0)
    direction = "higher" if difference > 0 else "lower"
    return difference, direction if abs(difference) > spread else f"{direction}, not resolved (within the spreads)"


def _percent(fractions: list[float]) -> str:
    stats = mean_std(fractions)
    return f"{100 * stats['mean']:.1f}" + ("" if stats["std"] is None else f" +- {100 * stats['std']:.1f}")


def emergence_lines(data: dict[str, Any]) -> list[str]:
    """The report's section on what makes the two-phase strategy emerge: one table row per studied
    setting that has a reference with two-phase figures, then the settings whose difference is
    resolved. Empty while no setting beside a reference has its figures."""
    studies, budgets = data["studies"], data["budget"]
    rows, resolved = [], []
    for study, (factor, (ref_study, ref_name)) in FACTORS.items():
        reference = t_star_shares(studies.get(ref_study, {}).get(ref_name, {}))
        for name, row in studies.get(study, {}).items():
            shares = t_star_shares(row)
            if (study, name) == (ref_study, ref_name) or not shares or not reference:
                continue
            difference, verdict = compare(shares, reference)
            same_budget = all(budgets.get(study, {}).get(k) == budgets.get(ref_study, {}).get(k) for k in BUDGET_KEYS)
            rows.append(f"| {factor} | {name} | {', '.join(f'{100 * s:.1f}' for s in shares)} | {_percent(shares)} | "
                        f"{ref_name} | {_percent(reference)} | {difference:+.1f} | {verdict}"
                        f"{'' if same_budget else ' (the two studies have different budgets)'} |")
            if "not resolved" not in verdict:
                resolved.append(f"{factor} ({name}: {verdict} than {ref_name} by {abs(difference):.1f} points)")
    if not rows:
        return []
    spread = t_star_shares(studies.get("obs", {}).get("E1", {}))
    span = f" E1's own seeds span {100 * min(spread):.1f}-{100 * max(spread):.1f} %." if spread else ""
    conclusion = ("Resolved at this budget: " + "; ".join(resolved) + "." if resolved else
                  "No setting studied so far moves the share beyond the seed spread of the configuration it changes." + span)
    return ["## What makes the two-phase strategy emerge", "",
            "The share of successful flights that have a t* (each trial's final snapshot, 1000 test missions), per "
            "seed, for each setting studied beside the configuration it changes (the discount, algorithm and "
            "observation set against E1; the rewards against Rwd.1 at the same weights). A difference is resolved "
            f"where it is larger than both standard deviations over seeds. The paper: {PAPER_SHARE}.", "",
            "| factor | setting | t* share per seed (%) | mean +- std (%) | against | its mean +- std (%) | "
            "difference (points) | verdict |", "|---|---|---|---|---|---|---|---|",
            *rows, "", conclusion, ""]
