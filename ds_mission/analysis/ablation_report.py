"""The ablation tables: ``ablations.json``, ``report.md`` (the paper's Tables 1, 2 and S1 with our
mean +- std beside them, and which of the paper's orderings hold) and training-curve figures
(mean and std band of the training success rate over the seeds of each configuration, as in
Fig. 1 G-H). Every study a sweep writes is merged into the same ``ablations.json``.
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

# The paper's (Training SR, Test SR) in %, mean and std over five seeds; None where it gives none.
PAPER: dict[str, dict[str, tuple[str, str]]] = {
    "obs": {"E1": ("95.5 +- 0.7", "97.3 +- 0.8"), "E2": ("93.8 +- 1.1", "92.3 +- 1.8"),
            "E3": ("93.1 +- 2.4", "97.9 +- 0.7"), "E4": ("53.7 +- 4.3", "62.4 +- 4.9"),
            "G1": ("74.8 +- 8.0", "88.0 +- 4.4"), "E0": ("30.8 +- 5.6", "23.0 +- 9.0"), "E0'": ("0.0", "-")},
    "reward": {"rwd1": ("95.5 +- 0.7", "97.3 +- 0.8"), "rwd2": ("92.6 +- 1.1", "94.5 +- 1.3"),
               "rwd3": ("58.0 +- 3.3", "62.4 +- 4.9"), "rwd4": ("93.4 +- 0.3", "91.8 +- 1.9")},
    "arch": {"512x512x512": ("95.5 +- 0.7", "97.3 +- 0.8"), "512x512": ("82.6 +- 6.4", "82.6 +- 2.5"),
             "256x256x256": ("68.2 +- 10.4", "62.4 +- 4.9"), "512x512x512/1024x1024x1024": ("91.8 +- 3.3", "95.8 +- 2.7")},
}
# The paper's orderings, as (study, statement, test on the means of Test SR by configuration).
ORDERINGS = [
    ("obs", "E1 is the best observation set", lambda m: _best(m) == "E1"),
    ("obs", "E0' (no airspeed) fails (Test SR < 10 %)", lambda m: m.get("E0'", 1.0) < 0.10),
    ("obs", "polar E4 is worse than E1", lambda m: m.get("E4", 0.0) < m.get("E1", 0.0)),
    ("obs", "geocentric G1 is worse than E1", lambda m: m.get("G1", 0.0) < m.get("E1", 0.0)),
    ("reward", "Rwd.3 (energy only) fails (Test SR well below Rwd.1: < 70 %)", lambda m: m.get("rwd3", 1.0) < 0.70),
    ("reward", "Rwd.1 is the best reward", lambda m: _best(m) == "rwd1"),
    ("arch", "512x512x512 is the best network", lambda m: _best(m) == "512x512x512"),
]


# What a reader of each table must know beside the budget.
NOTES = {
    "obs": "Every configuration is the profile with `env.observation_set` set; the reward is Rwd.1 at the "
           "project's weights (xi_edot = 0.02, xi_v = 0.05), the network 128x128.",
    "reward": "Every configuration sets `env.reward` and `env.xi_edot=5`: at the project's xi_edot = 0.02 the "
              "harvest term of Rwd.1 is ~1/270 of the progress term on real flights (`python scripts/reward_terms.py`, "
              "docs/training.md), so Rwd.1 would be nearly Rwd.2; at 5 both matter about equally. Rwd.1 at "
              "xi_edot = 0.02 is the observation study's E1 row (the same configuration).",
    "arch": "Actor and critic both get the hidden sizes named (the paper's 512x512x512/1024x1024x1024 has a "
            "wider critic: not run here, where a fixed CPU budget would give it a fraction of the updates). "
            "128x128 is the profile's own size, as in the observation study's E1.",
}
PUBLISHED_POLICY_BYTES = 1_000_000  # policy files larger than this are not copied into the docs


def _best(means: dict[str, float]) -> str | None:
    return max(means, key=means.get) if means else None


def _mean_std(values: list[float | None]) -> str:
    present = [100 * v for v in values if v is not None and not np.isnan(v)]
    if not present:
        return "-"
    if len(present) == 1:
        return f"{present[0]:.1f}"
    return f"{np.mean(present):.1f} +- {np.std(present, ddof=1):.1f}"


def merge(path: Path, study: str, results: list[dict[str, Any]], budget: dict[str, Any]) -> dict[str, Any]:
    """``ablations.json`` with this study's results replacing any earlier ones of the same name."""
    data = json.loads(path.read_text()) if path.exists() else {"budget": {}, "studies": {}}
    table: dict[str, dict[str, list[Any]]] = {}
    for r in results:
        row = table.setdefault(r["config"], {"seeds": [], "training_sr": [], "test_sr": [], "status": [],
                                             "policy_files": [], "errors": []})
        row["seeds"].append(r["seed"])
        row["training_sr"].append(r["training_sr"])
        row["test_sr"].append(r["test_sr"])
        row["status"].append(r["status"])
        row["policy_files"].append(r["policy_files"])
        row["errors"].append(r["error"])
    data["studies"][study] = table
    data["budget"][study] = budget
    return data


def write_ablations(out: Path, study: str, results: list[dict[str, Any]], budget: dict[str, Any]) -> Path:
    """Merge ``results`` into ``out/ablations.json``, redraw the study's curves, rewrite
    ``out/report.md``; the report's path."""
    out.mkdir(parents=True, exist_ok=True)
    data = merge(out / "ablations.json", study, results, budget)
    (out / "ablations.json").write_text(json.dumps(data, indent=1))
    curves_figure(study, results, out / f"curves_{study}.png")
    report = out / "report.md"
    report.write_text(report_text(data))
    return report


def report_text(data: dict[str, Any]) -> str:
    """The Markdown report of every study in ``data``."""
    lines = ["# Ablation studies", "",
             "Made by `python -m ds_mission.sweep --study STUDY ...` (the command of each study is below); "
             "Test SR: the mean over each trial's fixed late snapshots of 1000 (or the stated number of) "
             "missions of the paper's test distribution, then mean +- std (ddof 1) over seeds; Training SR as "
             "`docs/training.md` defines it. The paper's numbers are after 2e8 steps of SAC on GPUs; ours "
             "are at the budget stated per study: minutes of CPU, far from converged, where the spread from seed to "
             "seed is large. An ordering between two configurations whose means lie within their spreads is not "
             "resolved at this budget, whichever way the line below reads.", ""]
    for study, table in data["studies"].items():
        budget = data["budget"].get(study, {})
        seeds = Counter(len(r["seeds"]) for r in table.values()).most_common(1)[0][0]
        more = " ".join(f'--seeds-of "{name}={len(r["seeds"])}"' for name, r in table.items() if len(r["seeds"]) != seeds)
        clock = "CPU-minutes (the trial process's CPU time)" if budget.get("clock") == "cpu" else "minutes"
        count = budget.get("test_episodes_per_snapshot", 1000)
        episodes = f" --episodes {count}" if count != 1000 else ""  # the sweep's default
        lines += [f"## {study}", "",
                  f"Budget: {budget.get('minutes_per_trial')} {clock} of `{budget.get('profile')}` "
                  f"({budget.get('algorithm', 'ppo').upper()}) training per trial, one torch thread, "
                  f"{budget.get('trials_at_a_time')} trials at a time; "
                  f"{budget.get('test_episodes_per_snapshot')} test missions per snapshot.", "",
                  *([NOTES[study], ""] if study in NOTES else []),
                  f"Command: `python -m ds_mission.sweep --study {study} --seeds {seeds}{' ' + more if more else ''} "
                  f"--budget-minutes {budget.get('minutes_per_trial')} --profile {budget.get('profile')}{episodes} "
                  "--out DIR`", "",
                  "| configuration | seeds | Training SR (ours) | Training SR (paper) | Test SR (ours) | Test SR (paper) | failed |",
                  "|---|---|---|---|---|---|---|"]
        means: dict[str, float] = {}
        for name, row in table.items():
            paper = PAPER.get(study, {}).get(name, ("-", "-"))
            failed = [f"seed {s}: {e}" for s, st, e in zip(row["seeds"], row["status"], row["errors"]) if st != "ok"]
            ok = [v for v in row["test_sr"] if v is not None]
            if ok:
                means[name] = float(np.mean(ok))
            lines.append(f"| {name} | {len(row['seeds'])} | {_mean_std(row['training_sr'])} | {paper[0]} | "
                         f"{_mean_std(row['test_sr'])} | {paper[1]} | {'; '.join(failed) or '-'} |")
        not_run = [name for name in PAPER.get(study, {}) if name not in table]
        for name in not_run:
            paper = PAPER[study][name]
            lines.append(f"| {name} | 0 (not run) | - | {paper[0]} | - | {paper[1]} | - |")
        lines += ["", "The paper's orderings at this budget:", ""]
        for s, statement, holds in ORDERINGS:
            if s == study:
                lines.append(f"- {statement}: {'holds' if holds(means) else 'does not hold'}")
        lines += ["", f"![training curves](curves_{study}.png)", ""]
    return "\n".join(lines)


def publish(out: Path, dest: Path, wind_direction_episodes: int = 200) -> Path:
    """Copy the tables (``ablations.json``, ``report.md``, ``curves_*.png``) from a sweep's ``out``
    to ``dest`` with each trial's final snapshot policy file (up to ``PUBLISHED_POLICY_BYTES``, replacing the study's earlier ones,
    as ``policies/<study>/<config>/seed<k>.pt``); ``policy_files`` in the copied JSON then name
    the published file (or say it was left out for its size). With the observation study's E1
    and G1 policies there, also Fig. S1-2 B (:mod:`ds_mission.analysis.wind_direction_ablation`,
    ``wind_direction_episodes`` per direction; kept from an earlier publish of the same files).
    Returns ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    data = json.loads((out / "ablations.json").read_text())
    for study, table in data["studies"].items():
        shutil.rmtree(dest / "policies" / study, ignore_errors=True)  # no file of an earlier publish stays
        for name, row in table.items():
            published = []
            for seed, files in zip(row["seeds"], row["policy_files"]):
                if not files:
                    published.append(None)
                    continue
                source = Path(files[-1])
                if source.stat().st_size > PUBLISHED_POLICY_BYTES:
                    published.append(f"not published ({source.stat().st_size / 1e6:.1f} MB): {source.name} of the trial")
                    continue
                target = dest / "policies" / study / name.replace("/", "-") / f"seed{seed}.pt"
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, target)
                published.append(str(target.relative_to(dest)))
            row["policy_files"] = published
    (dest / "ablations.json").write_text(json.dumps(data, indent=1))
    text = report_text(data)
    obs = data["studies"].get("obs", {})
    policies = {name: [dest / f for f in obs[name]["policy_files"] if f and f.startswith("policies/")]
                for name in wind_direction_ablation.CONFIGS if name in obs}
    if policies and all(policies.values()):
        text += "\n" + "\n".join(_wind_direction(dest, policies, wind_direction_episodes))
    (dest / "report.md").write_text(text)
    for figure in out.glob("curves_*.png"):
        shutil.copyfile(figure, dest / figure.name)
    return dest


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


def _curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    with (run_dir / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    return np.array([float(r["step"]) for r in rows]), np.array([float(r["train_success"]) for r in rows])


def curves_figure(study: str, results: list[dict[str, Any]], path: Path) -> Path:
    """Training success (last 2000 episodes) against steps: mean and std band over the seeds of
    each configuration, on the steps every seed reached."""
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    by_config: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for r in results:
        log = Path(r["run_dir"]) / "log.csv"
        if log.exists():
            by_config.setdefault(r["config"], []).append(_curve(Path(r["run_dir"])))
    for name, curves in by_config.items():
        end = min(c[0][-1] for c in curves if c[0].size) if all(c[0].size for c in curves) else 0.0
        if end <= 0:
            continue
        grid = np.linspace(0.0, end, 100)
        values = np.stack([np.interp(grid, steps, success) for steps, success in curves])
        mean, std = values.mean(axis=0), values.std(axis=0)
        ax.plot(grid / 1e6, 100 * mean, label=name)
        ax.fill_between(grid / 1e6, 100 * (mean - std), 100 * (mean + std), alpha=0.2)
    ax.set_xlabel("environment steps (M)")
    ax.set_ylabel("training success, last 2000 episodes (%)")
    ax.set_title(f"{study} study")
    ax.set_ylim(0, 100)
    if by_config:
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
