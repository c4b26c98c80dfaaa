"""What the ablation tables need of one finished trial beyond its Test SR (paper, Table 1 and Fig. 2).

- :func:`two_phase_figures`: the two-phase strategy of a policy file on the paper's test
  missions (seeds ``0 .. episodes - 1``, the Test SR's own missions): the share of successful
  flights with a t*, SiR over all successful flights, mean v_net (m/s) in DS and TG, mean
  z(t*) - z0 (m) for psi_t < 60 deg and >= 60 deg, mean Delta e_k (J) in DS and TG
  (definitions: :mod:`ds_mission.analysis.phases`).
- :func:`curriculum_range`: the psi_t range (deg) the run's curriculum had reached at its end.
- :func:`paper_range_test_sr`: the Test SR of the snapshots over the psi_t range the paper
  trained a configuration on (E0: 40-140 deg, E0': 80-100 deg, E4: 10-170 deg), beside the
  full-range Test SR.

:func:`trial_extras` gathers them for one trial and caches them in ``<run_dir>/extras.json``
(keyed by the files and counts, so a changed trial is analysed again).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_mission.analysis.phases import by_target_side, phase_table
from ds_sim.rollout import evaluate

EXTRAS_FILE = "extras.json"
# The psi_t ranges (deg) the paper trained these observation sets on (Table 1's caveat).
PAPER_PSI_T_RANGES: dict[str, tuple[float, float]] = {"E0": (40.0, 140.0), "E0'": (80.0, 100.0),
                                                      "E4": (10.0, 170.0)}


def _mean(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else None


def two_phase_figures(policy_file: str | Path, episodes: int = 1000) -> dict[str, Any]:
    """The two-phase figures (module docstring) of ``policy_file`` over ``episodes`` test missions."""
    handle = resolve_policy(str(policy_file))
    flights = evaluate(handle.act, evaluation_config(handle), episodes, seed=0, record=True)
    table = phase_table(flights)
    has = np.isfinite(table["t_star"])
    out: dict[str, Any] = {"episodes": episodes, "successful_flights": int(has.size),
                           "t_star_share": float(has.mean()) if has.size else None,
                           "sir": float((table["significant"] > 0).mean()) if has.size else None}
    for name in ("vnet_ds", "vnet_tg", "dek_ds", "dek_tg"):
        out[name] = _mean(table[name][has])
    for label, side in by_target_side(table).items():
        out[f"z_star_rel_{label}"] = _mean(table["z_star_rel"][has & side])
    return out


def curriculum_range(run_dir: str | Path) -> list[float] | None:
    """[low, high] psi_t (deg) of the curriculum in the run's last log row (None without a log)."""
    log = Path(run_dir) / "log.csv"
    if not log.exists():
        return None
    with log.open() as f:
        rows = list(csv.DictReader(f))
    return [float(rows[-1]["psi_t_low"]), float(rows[-1]["psi_t_high"])] if rows else None


def snapshot_success_rates(policy_files: list[str], episodes: int, seed: int = 0, **overrides: Any) -> list[float]:
    """Success rate of each of ``policy_files`` over the test missions (seeds ``seed .. seed +
    episodes - 1``; the tables' own from 0) of the paper's test distribution with ``overrides``
    (:func:`evaluation_config`): a trial's Test SR is their mean."""
    rates = []
    for path in policy_files:
        handle = resolve_policy(str(path))
        flights = evaluate(handle.act, evaluation_config(handle, **overrides), episodes, seed=seed)
        rates.append(float(np.mean(flights.episodes.is_("success"))))
    return rates


def paper_range_test_sr(policy_files: list[str], psi_t_range_deg: tuple[float, float], episodes: int) -> float:
    """Mean success rate of ``policy_files`` over ``episodes`` test missions each with psi_t
    drawn from ``psi_t_range_deg`` (deg) instead of 0-180 deg."""
    return float(np.mean(snapshot_success_rates(policy_files, episodes, psi_t_range_deg=tuple(psi_t_range_deg))))


def paper_range(result: dict[str, Any]) -> tuple[float, float] | None:
    """The psi_t range (deg) the paper trained the configuration of a sweep result on, where it
    is not the full one (:data:`PAPER_PSI_T_RANGES`)."""
    return PAPER_PSI_T_RANGES.get(result["config"]) if result["study"] == "obs" else None


def extras_key(result: dict[str, Any]) -> dict[str, Any]:
    """What :func:`trial_extras` of a sweep result depends on: its files and mission counts."""
    trained_on = paper_range(result)
    return {"policy_files": list(result["policy_files"]), "phase_episodes": result["episodes"],
            "test_episodes": result["episodes"], "paper_range_deg": list(trained_on) if trained_on else None}


def trial_extras(result: dict[str, Any]) -> dict[str, Any]:
    """Two-phase figures of the final snapshot, the curriculum's range and, for the
    configurations of :data:`PAPER_PSI_T_RANGES`, the Test SR over the paper's range, of one
    ``ok`` sweep result, over as many test missions as its Test SR used per snapshot; read from
    ``extras.json`` beside it when it matches (:func:`extras_key`)."""
    run_dir = Path(result["run_dir"])
    key = extras_key(result)
    files, trained_on = key["policy_files"], paper_range(result)
    cache = run_dir / EXTRAS_FILE
    if cache.exists():
        stored = json.loads(cache.read_text())
        if stored.get("key") == key:
            return stored
    extras: dict[str, Any] = {"key": key, "two_phase": two_phase_figures(files[-1], key["phase_episodes"]),
                              "curriculum_range_deg": curriculum_range(run_dir),
                              "test_sr_paper_range": paper_range_test_sr(files, trained_on, result["episodes"])
                              if trained_on else None}
    cache.write_text(json.dumps(extras, indent=1))
    return extras
