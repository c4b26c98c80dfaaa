"""The ablation tables: ``ablations.json``, ``report.md`` (the paper's Tables 1, 2 and S1 with our
mean +- std beside them, and which of the paper's orderings hold), each table as a picture
(``test_sr_<study>.png``) and training-curve figures (mean and std band of the training success
rate over the seeds of each configuration, as in Fig. 1 G-H). Every study a sweep writes is
merged into the same ``ablations.json``.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ds_mission.analysis import wind_direction_ablation  # noqa: E402
from ds_mission.analysis.emergence import FIGURE, emergence_figure, emergence_lines, same_budget  # noqa: E402
from ds_mission.analysis.statistics import mean_std, separated, unresolved_reason  # noqa: E402
from ds_mission.analysis.success_rate_figure import FIGURE as TEST_SR_FIGURE  # noqa: E402
from ds_mission.analysis.success_rate_figure import success_rate_figure  # noqa: E402
from ds_mission.analysis.trial_analysis import trial_extras  # noqa: E402
from ds_policy.config import TrainConfig  # noqa: E402

# The paper's (Training SR, Test SR) in %, mean and std over five seeds; None where it gives none.
PAPER: dict[str, dict[str, tuple[str, str]]] = {
    "obs": {"E1": ("95.5 +- 0.7", "97.3 +- 0.8"), "E2": ("93.8 +- 1.1", "92.3 +- 1.8"),
            "E3": ("93.1 +- 2.4", "97.9 +- 0.7"), "E4": ("53.7 +- 4.3", "62.4 +- 4.9"),
            "G1": ("74.8 +- 8.0", "88.0 +- 4.4"), "E0": ("30.8 +- 5.6", "23.0 +- 9.0"), "E0'": ("0.0", "-")},
    "reward": {"rwd1": ("95.5 +- 0.7", "97.3 +- 0.8"), "rwd2": ("92.6 +- 1.1", "94.5 +- 1.3"),
               "rwd3": ("58.0 +- 3.3", "62.4 +- 4.9"), "rwd4": ("93.4 +- 0.3", "91.8 +- 1.9")},
    "gamma": {"0.995 constant": ("95.5 +- 0.7", "97.3 +- 0.8")},
    "algorithm": {"sac": ("95.5 +- 0.7", "97.3 +- 0.8")},
    "arch": {"512x512x512": ("95.5 +- 0.7", "97.3 +- 0.8"), "512x512": ("82.6 +- 6.4", "82.6 +- 2.5"),
             "256x256x256": ("68.2 +- 10.4", "62.4 +- 4.9"), "512x512x512/1024x1024x1024": ("91.8 +- 3.3", "95.8 +- 2.7")},
}
# The paper's orderings: (study, statement, kind, names): "best" (names[0] has the highest mean
# Test SR of the paper's configurations), "worse" (names[0] below names[1]) or "below" (names[0]
# under the threshold names[1]).
ORDERINGS: list[tuple[str, str, str, tuple[Any, ...]]] = [
    ("obs", "E1 is the best observation set", "best", ("E1",)),
    ("obs", "E0' (no airspeed) fails (Test SR < 10 %)", "below", ("E0'", 0.10)),
    ("obs", "polar E4 is worse than E1", "worse", ("E4", "E1")),
    ("obs", "geocentric G1 is worse than E1", "worse", ("G1", "E1")),
    ("obs", "not the paper's: E4's wind angle hurts as one wrapped angle, not as its sine and cosine "
            "(E4 worse than E4_sincos)", "worse", ("E4", "E4_sincos")),
    ("reward", "Rwd.3 (energy only) fails (Test SR well below Rwd.1: < 70 %)", "below", ("rwd3", 0.70)),
    ("reward", "Rwd.1 is the best reward", "best", ("rwd1",)),
    ("arch", "512x512x512 is the best network", "best", ("512x512x512",)),
]
# The paper's two-phase figures (Fig. 2, Methods): SiR > 96 %; Delta e_k ~ +O(10^3) J in DS, spent
# in TG; v_net lower in DS than in TG; z(t*) above z0 for downwind targets, below it otherwise.
PAPER_TWO_PHASE = ("> 96 %", "> 96 %", "DS < TG", "> 0", "< 0", "DS > 0 (~10^3 J)", "TG < 0")


# What a reader of each table must know beside the budget.
NOTES = {
    "obs": "Every configuration is the profile with `env.observation_set` set; the reward is Rwd.1 at the "
           "project's weights (xi_edot = 0.02, xi_v = 0.05), the network 128x128. E4 is the paper's polar wind "
           "(w, psi_w_e): the wind's direction from the heading as one angle, wrapped to [-180, 180) deg and "
           "divided by 180 deg. E4_sincos (not the paper's, so no paper column) gives that angle as its sine "
           "and cosine: the same information without the jump where the angle wraps.",
    "reward": "Every configuration sets `env.reward` and `env.xi_edot=5`: at the project's xi_edot = 0.02 the "
              "harvest term of Rwd.1 is ~1/270 of the progress term on real flights (`python scripts/reward_terms.py`, "
              "docs/training.md), so Rwd.1 would be nearly Rwd.2; at 5 both matter about equally. Rwd.1 at "
              "xi_edot = 0.02 is the observation study's E1 row (the same configuration).",
    "gamma": "The paper track's PPO with the discount held at the paper's 0.995 for the whole run, against the "
             "profile's switch to gamma 0.999 and GAE lambda 0.98 from 20 % of the run on: that row is the "
             "observation study's E1 (the same configuration; shown here when both studies ran at the same budget).",
    "algorithm": "SAC, the paper's algorithm, on the paper track (`paper_track_sac`: 64 envs, 2x256 Leaky ReLU, "
                 "batch 256, gamma 0.995 then 0.998 from 40 % of the run) at the budget below; the paper "
                 "column is the paper's E1 (SAC, 2e8 steps, 512x512x512).",
    "arch": "Actor and critic both get the hidden sizes named (the paper's 512x512x512/1024x1024x1024 has a "
            "wider critic: not run here, where a fixed CPU budget would give it a fraction of the updates). "
            "128x128 is the profile's own size, as in the observation study's E1.",
}
# the lists of a configuration row in ablations.json, one entry per seed
ROW_LISTS = ("seeds", "training_sr", "test_sr", "snapshot_test_sr", "status", "policy_files", "policy_file_test_sr",
             "errors", "t_star_share", "sir", "two_phase", "curriculum_range_deg", "test_sr_paper_range", "steps",
             "cpu_minutes")
PUBLISHED_POLICY_BYTES = 1_000_000  # policy files larger than this are not copied into the docs
PUBLISHED_FILES = {"policies": ".pt", "logs": ".csv"}  # what publish copies of each trial: folder -> suffix
PUBLISHED_LOG_ROWS = 300  # a published log keeps about this many of its rows, and every row with an evaluation
LONGER_BUDGET_FOLDER = "paper_steps"  # under a published folder: the observation study again at the paper's steps
E1_BAR = 0.93  # the Test SR that E1's mean over seeds has to reach (issue 20)
E1_BAR_SEEDS = 5  # over this many seeds


def _best(means: dict[str, float]) -> str | None:
    return max(means, key=means.get) if means else None


def percent_mean_std(values: list[float | None]) -> str:
    """Mean +- std over seeds of fractions, in percent (:func:`_fmt`)."""
    return _fmt(values, 100.0)


def merge(path: Path, study: str, results: list[dict[str, Any]], budget: dict[str, Any],
          extras: list[dict[str, Any] | None] | None = None, replaced: set[str] | None = None) -> dict[str, Any]:
    """``ablations.json`` with this study's results replacing its earlier table: all of it, or with
    ``replaced`` (the configurations a sweep's ``--only`` names) only those rows, where the earlier
    table has the same budget (:func:`~ds_mission.analysis.emergence.same_budget`). ``extras`` (one
    :func:`~ds_mission.analysis.trial_analysis.trial_extras` per result, None for a failed trial)
    add the two-phase figures, the curriculum's range and the paper-range Test SR."""
    data = json.loads(path.read_text()) if path.exists() else {"budget": {}, "studies": {}}
    earlier = data["studies"].get(study, {})
    if replaced is None or not same_budget(data["budget"].get(study, {}), budget):
        earlier = {}
    kept = [name for name in earlier if name not in (replaced or ())]
    table: dict[str, dict[str, list[Any]]] = {name: earlier[name] for name in kept}
    for r, extra in zip(results, extras or [None] * len(results)):
        row = table.setdefault(r["config"], {key: [] for key in ROW_LISTS})
        two_phase = (extra or {}).get("two_phase") or {}
        row["seeds"].append(r["seed"])
        row["training_sr"].append(r["training_sr"])
        row["test_sr"].append(r["test_sr"])
        row["snapshot_test_sr"].append(r.get("snapshot_test_sr", []))
        row["status"].append(r["status"])
        row["policy_files"].append(r["policy_files"])
        # the cited file (the final snapshot, published as policies/<study>/<config>/seed<k>.pt): its own Test SR
        row["policy_file_test_sr"].append(final_snapshot_sr(r.get("snapshot_test_sr")))
        row["errors"].append(r["error"])
        row["t_star_share"].append(two_phase.get("t_star_share"))
        row["sir"].append(two_phase.get("sir"))
        row["two_phase"].append(two_phase or None)
        row["curriculum_range_deg"].append((extra or {}).get("curriculum_range_deg"))
        row["test_sr_paper_range"].append((extra or {}).get("test_sr_paper_range"))
        row["steps"].append(r.get("steps"))
        row["cpu_minutes"].append(r.get("cpu_minutes"))
    for name, row in table.items():
        if name not in kept and all(v is None for v in row["test_sr_paper_range"]):
            del row["test_sr_paper_range"]  # only where the paper trained on another range
    order = [*earlier, *(name for name in table if name not in earlier)]  # a replaced row keeps its place
    data["studies"][study] = {name: table[name] for name in order if name in table}
    data["budget"][study] = budget
    return data


def write_ablations(out: Path, study: str, results: list[dict[str, Any]], budget: dict[str, Any],
                    replaced: set[str] | None = None) -> Path:
    """Merge ``results`` into ``out/ablations.json`` (:func:`merge`, ``replaced`` the rows they
    replace; None: the study's table), redraw the study's curves (with its
    reference rows' trials, :func:`reference_rows`) and the two-phase emergence figure, rewrite
    ``out/report.md``; the report's path."""
    out.mkdir(parents=True, exist_ok=True)
    extras = [trial_extras(r) if r["status"] == "ok" else None for r in results]
    data = merge(out / "ablations.json", study, results, budget, extras, replaced)
    (out / "ablations.json").write_text(json.dumps(data, indent=1))
    # the reference rows' trials drawn beside the study's own (their run folders hold the snapshots)
    shown = [{"config": name, "run_dir": str(Path(files[-1]).parent)}
             for name, row in reference_rows(study, data).items() for files in row["policy_files"] if files]
    curves_figure(study, results + shown, out / f"curves_{study}.png")
    emergence_figure(data, out / FIGURE)
    success_rate_figures(data, out)
    report = out / "report.md"
    report.write_text(report_text(data))
    return report


def success_rate_figures(data: dict[str, Any], out: Path) -> list[Path]:
    """Each study's Test SR beside the paper's (:func:`~ds_mission.analysis.success_rate_figure.success_rate_figure`,
    with its reference rows) as ``out/test_sr_<study>.png``; the paths drawn."""
    drawn = []
    for study, table in data["studies"].items():
        title = (f"{study} study: Test SR at {budget_words(data['budget'].get(study, {}))} per trial,\n"
                 "beside the paper's (2e8 steps of SAC)")
        path = success_rate_figure({**table, **reference_rows(study, data)}, PAPER.get(study, {}), title,
                                     out / TEST_SR_FIGURE.format(study=study))
        drawn += [path] if path is not None else []
    return drawn


def _stats(values: list[float | None]) -> tuple[float, float | None] | None:
    """(mean, std with ddof 1, None for one value: no spread) of the present values, None without any."""
    present = [v for v in values if v is not None and not np.isnan(v)]
    if not present:
        return None
    found = mean_std(present)
    return found["mean"], found["std"]


def paper_protocol_test_sr(row: dict[str, Any]) -> str:
    """The paper's Test SR of a configuration: the 5-snapshot mean +- std of the seed whose
    Training SR is closest to the configuration's mean Training SR (the run closest to the
    ensemble mean), with that seed named."""
    runs = [(seed, train, snaps) for seed, train, snaps, status in
            zip(row["seeds"], row["training_sr"], row.get("snapshot_test_sr", []), row["status"])
            if status == "ok" and train is not None and snaps]
    if not runs:
        return "-"
    centre = np.mean([train for _, train, _ in runs])
    seed, _, snaps = min(runs, key=lambda run: abs(run[1] - centre))
    return f"{percent_mean_std(snaps)} (seed {seed})"


def ordering_verdict(kind: str, names: tuple[Any, ...], stats: dict[str, tuple[float, float | None]]) -> str:
    """'holds', 'does not hold' or 'not run' for an ordering of :data:`ORDERINGS`, with 'not
    resolved at this budget' where the means compared lie within their spreads (std over seeds)
    or one of them has one seed (no spread). "best" is judged against every rival: it does not
    hold, resolved, where any rival lies above it beyond both spreads (whatever the rival with
    the highest mean), and it holds, resolved, only where it lies above each of them so."""
    if kind == "below":
        name, threshold = names
        if name not in stats:
            return "not run"
        mean, std = stats[name]
        verdict = "holds" if mean < threshold else "does not hold"
        return verdict + ("" if separated(mean - threshold, std) else
                          f" (not resolved at this budget: {unresolved_reason(std)})")
    if kind == "best":
        name = names[0]
        others = {n: v for n, v in stats.items() if n != name}
        if name not in stats or not others:
            return "not run"
        mean, std = stats[name]
        unresolved = {n for n, (other, other_std) in others.items() if not separated(mean - other, std, other_std)}
        above = [n for n in others if others[n][0] > mean]
        if any(n not in unresolved for n in above):
            return "does not hold"  # a rival lies above it beyond both spreads
        if not unresolved:
            return "holds"
        rival = max(unresolved, key=lambda n: others[n][0])
        rival_mean, rival_std = others[rival]
    else:
        name, rival = names
        if name not in stats or rival not in stats:
            return "not run"
        (rival_mean, rival_std), (mean, std) = stats[name], stats[rival]  # "name worse than rival"
    verdict = "holds" if mean > rival_mean else "does not hold"
    resolved = separated(mean - rival_mean, std, rival_std)
    return verdict + ("" if resolved else
                      f" (not resolved at this budget: {unresolved_reason(std, rival_std)}, against {rival})")


def _fmt(values: list[Any], scale: float = 1.0, digits: int = 1) -> str:
    stats = _stats([None if v is None else scale * v for v in values])
    if stats is None:
        return "-"
    return f"{stats[0]:.{digits}f}" + (f" +- {stats[1]:.{digits}f}" if stats[1] is not None else "")


def two_phase_lines(table: dict[str, dict[str, Any]]) -> list[str]:
    """The two-phase table of a study: per configuration, mean +- std over seeds of each seed's
    final-snapshot figures (:func:`~ds_mission.analysis.trial_analysis.two_phase_figures`)."""
    lines = ["Two-phase strategy of each trial's final snapshot (1000 test missions; mean +- std over seeds; "
             "z(t*) - z0, v_net and Delta e_k over the successful flights that have a t*):", "",
             "| configuration | flights with a t* (%) | SiR, all successful flights (%) | v_net DS / TG (m/s) | "
             "z(t*) - z0, psi_t < 60 / >= 60 deg (m) | Delta e_k DS / TG (J) |",
             "|---|---|---|---|---|---|",
             f"| the paper | {PAPER_TWO_PHASE[0]} | {PAPER_TWO_PHASE[1]} | {PAPER_TWO_PHASE[2]} | "
             f"{PAPER_TWO_PHASE[3]} / {PAPER_TWO_PHASE[4]} | {PAPER_TWO_PHASE[5]}, {PAPER_TWO_PHASE[6]} |"]
    for name, row in table.items():
        figures = [f for f in row.get("two_phase", []) if f]
        if not figures:
            continue

        def col(key: str, scale: float = 1.0, digits: int = 1) -> str:
            return _fmt([f.get(key) for f in figures], scale, digits)

        lines.append(f"| {name} | {col('t_star_share', 100)} | {col('sir', 100)} | {col('vnet_ds')} / {col('vnet_tg')} | "
                     f"{col('z_star_rel_downwind_psi_t_below_60', digits=2)} / "
                     f"{col('z_star_rel_cross_upwind_psi_t_60_and_above', digits=2)} | "
                     f"{col('dek_ds', digits=0)} / {col('dek_tg', digits=0)} |")
    return lines + [""]


def final_snapshot_sr(snapshot_test_sr: list[float] | None) -> float | None:
    """The Test SR of a trial's final snapshot (its cited policy file): the last of its
    ``snapshot_test_sr``, None for a trial without snapshots."""
    return snapshot_test_sr[-1] if snapshot_test_sr else None


def cited_file_lines(table: dict[str, dict[str, Any]]) -> list[str]:
    """The policy file each (configuration, seed) cites, its final snapshot, with that file's own
    Test SR (the last of ``snapshot_test_sr``) beside its seed's 5-snapshot mean (``test_sr``)."""
    lines = ["The policy file of each trial (its final snapshot) and that file's own Test SR on the test missions "
             "above, beside its seed's 5-snapshot mean:", "",
             "| configuration | seed | policy file | the file's Test SR | the seed's 5-snapshot mean |", "|---|---|---|---|---|"]
    for name, row in table.items():
        for seed, files, snaps, mean in zip(row["seeds"], row["policy_files"], row.get("snapshot_test_sr", []),
                                            row["test_sr"]):
            cited = files[-1] if isinstance(files, list) and files else files  # published: one path (or a note)
            own = final_snapshot_sr(snaps)  # rows written before policy_file_test_sr existed have snapshots too
            lines.append(f"| {name} | {seed} | {f'`{cited}`' if cited else '-'} | "
                         f"{'-' if own is None else f'{100 * own:.1f}'} | "
                         f"{'-' if mean is None else f'{100 * mean:.1f}'} |")
    return lines + [""]


def snapshot_lines(table: dict[str, dict[str, Any]]) -> list[str]:
    """Each configuration's Test SR at each of its late snapshots, mean +- std over seeds, and
    the change from the first to the last: whether the runs were still improving where the
    budget ended (labelled by the trainer's default ``snapshot_fractions`` where a row has that
    many snapshots)."""
    counts = {len(snaps) for row in table.values() for snaps in row.get("snapshot_test_sr", []) if snaps}
    if len(counts) != 1 or (count := counts.pop()) < 2:
        return []
    fractions = TrainConfig().snapshot_fractions
    labels = [f"{100 * f:g} %" for f in fractions] if len(fractions) == count else [f"snapshot {k}" for k in
                                                                                     range(1, count + 1)]
    lines = ["Test SR of each late snapshot (1000 test missions each; mean +- std over seeds), by the share of the "
             "run at which it was taken, and the change from the first to the last (points, mean over seeds): "
             "whether the runs were still learning where the budget ended.", "",
             "| configuration | seeds | " + " | ".join(labels) + " | last - first |", "|---|---|" + "---|" * (count + 1)]
    for name, row in table.items():
        snaps = [s for s in row.get("snapshot_test_sr", []) if s and len(s) == count]
        if not snaps:
            continue
        change = 100 * float(np.mean([s[-1] - s[0] for s in snaps]))
        lines.append(f"| {name} | {len(snaps)} | " + " | ".join(percent_mean_std([s[k] for s in snaps]) for k in range(count))
                     + f" | {change:+.1f} |")
    return lines + [""]


def longer_budget_lines(data: dict[str, Any], longer: dict[str, Any], bar: float = E1_BAR) -> list[str]:
    """The observation study's configurations that ``longer`` (the tables of the same study at
    a larger step budget, in :data:`LONGER_BUDGET_FOLDER`) holds, seed by seed beside their runs
    in ``data``, and whether their mean over those seeds reaches ``bar``."""
    ours, theirs = data["studies"].get("obs", {}), longer["studies"].get("obs", {})
    steps = data["budget"].get("obs", {}).get("steps_per_trial"), longer["budget"].get("obs", {}).get("steps_per_trial")
    if not theirs or not all(steps):
        return []
    short, long = (f"{n / 1e6:g} M" for n in steps)
    rows, verdicts = [], []

    def share(table_row: dict[str, Any], index: int) -> float | None:
        shares = table_row.get("t_star_share") or []
        return shares[index] if index < len(shares) else None

    def percent(value: float | None) -> str:
        return "-" if value is None else f"{100 * value:.1f}"

    for name, row in theirs.items():
        pairs, shares = [], []
        for position, (seed, sr, snaps) in enumerate(zip(row["seeds"], row["test_sr"], row["snapshot_test_sr"])):
            index = ours[name]["seeds"].index(seed) if name in ours and seed in ours[name]["seeds"] else None
            if sr is None or index is None or ours[name]["test_sr"][index] is None:
                continue
            before, last = ours[name]["test_sr"][index], ours[name]["snapshot_test_sr"][index][-1]
            pairs.append((before, sr))
            shares.append((share(ours[name], index), share(row, position)))
            rows.append(f"| {name} | {seed} | {100 * before:.1f} ({100 * last:.1f}) | {100 * sr:.1f} "
                        f"({100 * snaps[-1]:.1f}) | {100 * (sr - before):+.1f} | {percent(shares[-1][0])} / "
                        f"{percent(shares[-1][1])} |")
        if pairs:
            before, after = (100 * float(np.mean(values)) for values in zip(*pairs))
            known = [pair for pair in shares if None not in pair]
            share_means = [float(np.mean(values)) for values in zip(*known)] if known else [None, None]
            rows.append(f"| {name}, mean | {len(pairs)} seed{'s' if len(pairs) > 1 else ''} | {before:.1f} | "
                        f"{after:.1f} | {after - before:+.1f} | {percent(share_means[0])} / {percent(share_means[1])} |")
            if name == "E1":
                more = "" if len(pairs) >= E1_BAR_SEEDS else f" (the bar is over {E1_BAR_SEEDS}; the others follow)"
                verdicts.append(f"- E1 at {long} steps over {len(pairs)} seed{'s' if len(pairs) > 1 else ''}{more}: "
                                f"{after:.1f} %, which {'reaches' if after >= 100 * bar else 'does not reach'} "
                                f"{100 * bar:g} % (the same seeds at {short}: {before:.1f} %).")
    if not rows:
        return []
    return [f"## The observation study at {long} steps", "",
            f"The same configurations and seeds at {long} environment steps (`{LONGER_BUDGET_FOLDER}/`: its own "
            f"tables and curves; the `*_paper_steps` steps of `python scripts/paper_track_studies.py`) beside their "
            f"{short}-step runs above: whether a larger budget lifts E1 to {100 * bar:g} % over {E1_BAR_SEEDS} seeds, "
            "and what it gives the other sets. Test SR: each seed's 5-snapshot mean, its last snapshot in "
            "brackets. The two-phase strategy: the share of the final snapshot's successful flights that have a t*.",
            "",
            f"| configuration | seed | Test SR at {short} | Test SR at {long} | change (points) | flights with a t* "
            f"at {short} / {long} (%) |", "|---|---|---|---|---|---|",
            *rows, "", *verdicts, ""]


def reference_rows(study: str, data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Rows another study holds that belong in this study's table: the gamma study's switch row
    is the observation study's E1 when both ran at the same budget and profile."""
    if study != "gamma" or "E1" not in data["studies"].get("obs", {}):
        return {}
    same = same_budget(data["budget"].get("obs", {}), data["budget"]["gamma"])
    return {"0.995 then 0.999 (obs E1)": data["studies"]["obs"]["E1"]} if same else {}


def budget_words(budget: dict[str, Any]) -> str:
    """A study's budget per trial in words: environment steps and/or CPU minutes."""
    steps = f"{budget['steps_per_trial'] / 1e6:g} M environment steps" if budget.get("steps_per_trial") else ""
    minutes = (f"{budget['minutes_per_trial']:g} CPU-minutes (the trial process's CPU time)"
               if budget.get("minutes_per_trial") else "")
    if steps and minutes:
        return f"{steps} (at most {minutes}, whichever comes first)"
    return steps or minutes or "-"


def budget_flags(budget: dict[str, Any]) -> str:
    """The sweep's budget flags that give ``budget``."""
    flags = [f"--budget-steps {budget['steps_per_trial']}"] if budget.get("steps_per_trial") else []
    if budget.get("minutes_per_trial"):
        flags.append(f"--budget-minutes {budget['minutes_per_trial']:g}")
    if budget.get("threads_per_trial", 1) != 1:  # part of a CPU-minute budget: what the minutes buy
        flags.append(f"--threads-per-trial {budget['threads_per_trial']}")
    return " ".join(flags)


def spent_words(table: dict[str, dict[str, Any]]) -> str:
    """The environment steps and CPU minutes the study's trials used (range over its trials)."""
    steps = [s for row in table.values() for s in row.get("steps", []) if s]
    minutes = [m for row in table.values() for m in row.get("cpu_minutes", []) if m]
    if not steps:
        return "not recorded"
    words = f"{min(steps) / 1e6:.1f}-{max(steps) / 1e6:.1f} M steps"
    return words + (f" in {min(minutes):.0f}-{max(minutes):.0f} CPU-minutes of training" if minutes else "")


def report_text(data: dict[str, Any]) -> str:
    """The Markdown report of every study in ``data``."""
    lines = ["# Ablation studies", "",
             "Made by `python -m ds_mission.sweep --study STUDY ...` (the command of each study is below). "
             "Test SR is given two ways: the paper's (the five fixed late snapshots, 80-100 % of the run, x 1000 "
             "missions of the paper's test distribution, of the seed whose Training SR is closest to the "
             "configuration's mean: mean +- std over the snapshots) and over seeds (each seed's 5-snapshot mean, "
             "then mean +- std, ddof 1, over seeds). Training SR: the episodes that end in the last quarter of "
             "each run (`docs/training.md`), mean +- std over seeds. The paper's numbers are after 2e8 steps of "
             "SAC on GPUs; ours are at the budget stated per study. An ordering between two configurations "
             "whose means lie within their spreads is marked not resolved at this budget.", ""]
    for study, table in data["studies"].items():
        budget = data["budget"].get(study, {})
        own = table  # the study's own rows: its command runs these
        table = {**table, **reference_rows(study, data)}
        seeds = Counter(len(r["seeds"]) for r in own.values()).most_common(1)[0][0]
        more = " ".join(f'--seeds-of "{name}={len(r["seeds"])}"' for name, r in own.items() if len(r["seeds"]) != seeds)
        count, threads = budget.get("test_episodes_per_snapshot", 1000), budget.get("threads_per_trial", 1)
        episodes = f" --episodes {count}" if count != 1000 else ""  # the sweep's default
        paper_range = any("test_sr_paper_range" in row for row in table.values())
        only = ("".join(f' --only "{name}"' for name in data["studies"][study])
                if any(name not in table for name in PAPER.get(study, {})) else "")  # part of the study run so far
        lines += [f"## {study}", "",
                  f"Budget: {budget_words(budget)} of `{budget.get('profile')}` "
                  f"({budget.get('algorithm', 'ppo').upper()}) training per trial, "
                  f"{threads} torch thread{'s' if threads != 1 else ''}, "
                  f"{budget.get('trials_at_a_time')} trial{'' if budget.get('trials_at_a_time') == 1 else 's'} at a time; "
                  f"{budget.get('test_episodes_per_snapshot')} test missions per snapshot. "
                  f"Measured per trial: {spent_words(table)}.", "",
                  *([NOTES[study], ""] if study in NOTES else []),
                  f"Command: `python -m ds_mission.sweep --study {study}{only} --seeds {seeds}{' ' + more if more else ''} "
                  f"{budget_flags(budget)} --profile {budget.get('profile')}{episodes} "
                  "--out DIR`", "",
                  "| configuration | seeds | Training SR (ours) | Training SR (paper) | Test SR, paper's protocol (ours) "
                  "| Test SR over seeds (ours) | Test SR (paper) | psi_t range reached (deg) |"
                  + (" Test SR over the paper's psi_t range |" if paper_range else "") + " failed |",
                  "|---|---|---|---|---|---|---|---|" + ("---|" if paper_range else "") + "---|"]
        stats: dict[str, tuple[float, float | None]] = {}
        for name, row in table.items():
            paper = PAPER.get(study, {}).get(name, ("-", "-"))
            failed = [f"seed {s}: {e}" for s, st, e in zip(row["seeds"], row["status"], row["errors"]) if st != "ok"]
            found = _stats(row["test_sr"])
            if found is not None:
                stats[name] = found
            reached = sorted({f"[{lo:.0f}, {hi:.0f}]" for lo, hi in filter(None, row.get("curriculum_range_deg", []))})
            extra = ""
            if paper_range:
                extra = f" {percent_mean_std(row['test_sr_paper_range']) if 'test_sr_paper_range' in row else '-'} |"
            lines.append(f"| {name} | {len(row['seeds'])} | {percent_mean_std(row['training_sr'])} | {paper[0]} | "
                         f"{paper_protocol_test_sr(row)} | {percent_mean_std(row['test_sr'])} | {paper[1]} | "
                         f"{', '.join(reached) or '-'} |{extra} {'; '.join(failed) or '-'} |")
        for name in (n for n in PAPER.get(study, {}) if n not in table):
            paper = PAPER[study][name]
            lines.append(f"| {name} | 0 (not run) | - | {paper[0]} | - | - | {paper[1]} | - |"
                         + (" - |" if paper_range else "") + " - |")
        paper_stats = {name: found for name, found in stats.items() if name in PAPER.get(study, {})}
        orderings = [f"- {statement}: {ordering_verdict(kind, names, paper_stats if kind == 'best' else stats)}"
                     for s, statement, kind, names in ORDERINGS if s == study]
        lines += ["", f"![Test SR beside the paper's]({TEST_SR_FIGURE.format(study=study)})"]
        lines += ["", "The paper's orderings at this budget:", "", *orderings] if orderings else []
        lines += ["", *two_phase_lines(table), *cited_file_lines(own), *snapshot_lines(own),
                  f"![training curves](curves_{study}.png)", ""]
    return "\n".join(lines + emergence_lines(data))


def publish(out: Path, dest: Path, wind_direction_episodes: int = 200) -> Path:
    """Copy the tables (``ablations.json``, ``report.md``, ``curves_*.png``; the emergence figure redrawn) from a sweep's ``out``
    to ``dest`` with each trial's final snapshot policy file (up to ``PUBLISHED_POLICY_BYTES``, replacing the study's earlier ones,
    as ``policies/<study>/<config>/seed<k>.pt``) and its training log (``log.csv``, :func:`thinned_log`, as ``logs/<study>/<config>/seed<k>.csv``:
    the curves, and what :mod:`ds_mission.analysis.restore` gives back to a lost ``out``); ``policy_files`` in the copied JSON
    then name the published file (or say it was left out for its size). With the observation study's E1
    and G1 policies there, also Fig. S1-2 B (:mod:`ds_mission.analysis.wind_direction_ablation`,
    ``wind_direction_episodes`` per direction; kept from an earlier publish of the same files).
    A ``dest`` named :data:`LONGER_BUDGET_FOLDER` inside a published folder also rewrites that
    folder's ``report.md`` (:func:`write_report`), whose last section compares the two budgets.
    Returns ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    data = json.loads((out / "ablations.json").read_text())
    for study, table in data["studies"].items():
        sources = {(name, seed): Path(files[-1]) for name, row in table.items()
                   for seed, files in zip(row["seeds"], row["policy_files"]) if files}
        kept = {key: (path.read_bytes(), thinned_log(_read_or_none(path.parent / "log.csv"))) for key, path in sources.items()
                if path.stat().st_size <= PUBLISHED_POLICY_BYTES}  # read before the earlier publish goes
        for folder in PUBLISHED_FILES:
            shutil.rmtree(dest / folder / study, ignore_errors=True)  # no file of an earlier publish stays
        for name, row in table.items():
            published = []
            for seed in row["seeds"]:
                if (name, seed) not in sources:
                    published.append(None)
                    continue
                if (name, seed) not in kept:
                    size = sources[name, seed].stat().st_size / 1e6
                    published.append(f"not published ({size:.1f} MB): {sources[name, seed].name} of the trial")
                    continue
                for folder, content in zip(PUBLISHED_FILES, kept[name, seed]):
                    if content is not None:
                        target = published_file(dest, folder, study, name, seed)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        target.write_bytes(content)
                published.append(str(published_file(dest, "policies", study, name, seed).relative_to(dest)))
            row["policy_files"] = published
    (dest / "ablations.json").write_text(json.dumps(data, indent=1))
    write_report(dest, data, wind_direction_episodes)
    parent = dest.parent / "ablations.json"
    if dest.name == LONGER_BUDGET_FOLDER and parent.exists():  # its section "at 200 M steps" reads this folder's table
        write_report(dest.parent, json.loads(parent.read_text()), wind_direction_episodes)
    emergence_figure(data, dest / FIGURE)
    for figure in out.glob("curves_*.png"):
        shutil.copyfile(figure, dest / figure.name)
    return dest


def write_report(dest: Path, data: dict[str, Any], wind_direction_episodes: int) -> Path:
    """``dest/report.md`` of the published table ``data``: the studies, Fig. S1-2 B of the published
    E1 and G1 policies (:func:`_wind_direction`) and, with a table in ``dest``'s
    :data:`LONGER_BUDGET_FOLDER`, the observation study beside its runs at that larger budget."""
    text = report_text(data)
    success_rate_figures(data, dest)
    obs = data["studies"].get("obs", {})
    policies = {name: [dest / f for f in obs[name]["policy_files"] if f and f.startswith("policies/")]
                for name in wind_direction_ablation.CONFIGS if name in obs}
    if policies and all(policies.values()):
        text += "\n" + "\n".join(_wind_direction(dest, policies, wind_direction_episodes))
    longer = dest / LONGER_BUDGET_FOLDER / "ablations.json"
    if longer.exists():
        text += "\n" + "\n".join(longer_budget_lines(data, json.loads(longer.read_text())))
    path = dest / "report.md"
    path.write_text(text)
    return path


def published_file(dest: Path, folder: str, study: str, config: str, seed: int) -> Path:
    """Where :func:`publish` puts a trial's final policy (``folder`` "policies") or its training
    log ("logs") under ``dest``."""
    return dest / folder / study / config.replace("/", "-") / f"seed{seed}{PUBLISHED_FILES[folder]}"


def _read_or_none(path: Path) -> bytes | None:
    return path.read_bytes() if path.exists() else None


def thinned_log(content: bytes | None, rows: int = PUBLISHED_LOG_ROWS) -> bytes | None:
    """A trial's ``log.csv`` as published: the header, the first row of each of ``rows`` equal
    spans of environment steps, every row with an evaluation (``eval_success``) and the last row
    (the curriculum's range), each line unchanged. Thinning a thinned log changes nothing."""
    if content is None:
        return None
    lines = content.decode().splitlines(keepends=True)
    header = next(csv.reader(lines[:1]), [])
    if len(lines) <= rows + 1 or "step" not in header:
        return content
    parsed = list(csv.DictReader(lines))
    span = max(float(parsed[-1]["step"]) / rows, 1.0)
    kept, spans = [lines[0]], set()
    for i, (line, row) in enumerate(zip(lines[1:], parsed)):
        which = int(float(row["step"]) // span)
        if which not in spans or row.get("eval_success", "nan") not in ("", "nan") or i == len(parsed) - 1:
            kept.append(line)
        spans.add(which)
    return "".join(kept).encode()


def _wind_direction(dest: Path, policies: dict[str, list[Path]], episodes: int) -> list[str]:
    """Fig. S1-2 B of the published policies (re-evaluated only when the files or counts changed)."""
    cache = dest / "wind_direction.json"
    files = {name: [str(f.relative_to(dest)) for f in fs] for name, fs in policies.items()}
    table = json.loads(cache.read_text()) if cache.exists() else None
    if table is None or {n: r["files"] for n, r in table.items()} != files or any(
            r["episodes_per_direction"] != episodes for r in table.values()):
        table = wind_direction_ablation.wind_direction_table(policies, episodes)
        for name, row in table.items():
            row["files"] = files[name]
        cache.write_text(json.dumps(table, indent=1))
    wind_direction_ablation.wind_direction_figure(table, dest / "wind_direction.png")
    return wind_direction_ablation.report_lines(table)


def _curve(log: list[dict[str, str]], column: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of ``column`` in the rows of a run's ``log.csv`` where it has a value."""
    rows = [r for r in log if r.get(column) not in (None, "", "nan")]
    return np.array([float(r["step"]) for r in rows]), np.array([float(r[column]) for r in rows])


CURVE_PANELS = (("train_success", "training success, last 2000 episodes (%)"),
                ("eval_success", "selection SR: 1000 missions of the test\ndistribution, selection seeds (%)"))


def curves_figure(study: str, results: list[dict[str, Any]], path: Path) -> Path:
    """Two panels against environment steps, mean and std band over the seeds of each
    configuration on the steps every seed reached: training success (last 2000 episodes) and the
    trainer's selection evaluation (``eval_success``: the paper's test distribution at the
    selection seeds, not the test seeds; a Test SR over training). Trials without a ``log.csv``
    (restored from tables published before logs were) are counted under the figure."""
    logs: dict[str, list[list[dict[str, str]]]] = {}  # configuration -> each seed's log.csv rows
    missing: Counter[str] = Counter()
    for r in results:
        if (Path(r["run_dir"]) / "log.csv").exists():
            with (Path(r["run_dir"]) / "log.csv").open() as f:
                logs.setdefault(r["config"], []).append(list(csv.DictReader(f)))
        elif r.get("status", "ok") == "ok":
            missing[r["config"]] += 1
    fig, axes = plt.subplots(1, len(CURVE_PANELS), figsize=(12, 4), layout="constrained")
    for ax, (column, label) in zip(axes, CURVE_PANELS):
        for name, seed_logs in logs.items():
            curves = [_curve(log, column) for log in seed_logs]
            if not all(c[0].size for c in curves):
                continue
            start, end = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
            if end <= start:
                continue
            grid = np.linspace(start, end, 100)
            values = np.stack([np.interp(grid, steps, value) for steps, value in curves])
            mean, std = values.mean(axis=0), values.std(axis=0)
            ax.plot(grid / 1e6, 100 * mean, label=f"{name} ({len(curves)} seeds)")
            ax.fill_between(grid / 1e6, 100 * (mean - std), 100 * (mean + std), alpha=0.2)
        ax.set_xlabel("environment steps (M)")
        ax.set_ylabel(label)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # a configuration drawn (its seeds share steps)
            ax.legend(fontsize=8)
    fig.suptitle(f"{study} study: mean and std over seeds")
    if missing:
        fig.supxlabel("not drawn, no training log kept: " + ", ".join(f"{n} ({k} seeds)" for n, k in missing.items()),
                      fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
