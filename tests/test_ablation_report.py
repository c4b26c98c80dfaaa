"""The ablation tables by the paper's protocol: two ways of Test SR, orderings that resolve or not,
the two-phase figures of a trial, the curriculum's range and the gamma study's reference row."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ds_mission.analysis.ablation_report import (longer_budget_lines, merge, ordering_verdict, paper_protocol_test_sr,
                                                 reference_rows, report_text, snapshot_lines, thinned_log)
from ds_mission.analysis.trial_analysis import curriculum_range, trial_extras, two_phase_figures

SHIPPED_SAC = Path(__file__).resolve().parents[1] / "ds_policy" / "policies" / "sac.pt"


def _result(config: str, seed: int, training_sr: float, snapshots: list[float], study: str = "obs") -> dict:
    return {"study": study, "config": config, "seed": seed, "status": "ok", "error": "", "training_sr": training_sr,
            "test_sr": float(np.mean(snapshots)), "snapshot_test_sr": snapshots, "policy_files": ["a.pt"],
            "run_dir": "unused", "episodes": 10}


def _finished_trial(root: Path, config: str, log_rows: str) -> dict:
    """A seed-1 trial of ``config`` under ``root`` whose snapshot is the shipped SAC file and whose
    log.csv has the curriculum ``log_rows`` (step,psi_t_low,psi_t_high lines), as a sweep result."""
    run = root / "obs" / config / "seed1"
    run.mkdir(parents=True)
    (run / "log.csv").write_text(f"step,psi_t_low,psi_t_high\n{log_rows}\n")
    shutil.copyfile(SHIPPED_SAC, run / "snapshot.pt")
    return {**_result(config, 1, 0.9, [0.9]), "run_dir": str(run), "policy_files": [str(run / "snapshot.pt")],
            "episodes": 6}


def test_the_papers_test_sr_is_the_run_closest_to_the_mean_training_sr():
    results = [_result("E1", 1, 0.90, [0.91, 0.93]), _result("E1", 2, 0.80, [0.70, 0.72]),
               _result("E1", 3, 0.86, [0.88, 0.90])]  # mean Training SR 0.853: seed 3 is closest
    data = merge(Path("/nonexistent/ablations.json"), "obs", results, {"minutes_per_trial": 30})
    row = data["studies"]["obs"]["E1"]
    assert paper_protocol_test_sr(row) == "89.0 +- 1.4 (seed 3)"
    assert row["snapshot_test_sr"][1] == [0.70, 0.72] and row["t_star_share"] == [None, None, None]
    assert row["policy_file_test_sr"] == [0.93, 0.72, 0.90]  # each cited file (the final snapshot) on its own
    assert "test_sr_paper_range" not in row  # only where the paper trained on another psi_t range


def test_an_only_call_replaces_its_rows_and_keeps_the_others_at_the_same_budget(tmp_path):
    path, budget = tmp_path / "ablations.json", {"steps_per_trial": 80_000_000, "profile": "paper_track"}
    first = [_result("E1", 1, 0.9, [0.9]), _result("E2", 1, 0.8, [0.8]), _result("E2", 2, 0.7, [0.7])]
    path.write_text(json.dumps(merge(path, "obs", first, budget)))
    rows = merge(path, "obs", [_result("E1", 2, 0.5, [0.5])], budget, replaced={"E1"})["studies"]["obs"]
    assert list(rows) == ["E1", "E2"] and rows["E1"]["seeds"] == [2] and rows["E2"]["seeds"] == [1, 2]
    other = {**budget, "steps_per_trial": 200_000_000}  # another budget: the earlier rows do not join it
    assert list(merge(path, "obs", [_result("E1", 2, 0.5, [0.5])], other, replaced={"E1"})["studies"]["obs"]) == ["E1"]
    assert list(merge(path, "obs", [_result("E1", 2, 0.5, [0.5])], budget)["studies"]["obs"]) == ["E1"]  # no --only


@pytest.mark.parametrize("kind, names, stats, verdict", [
    ("best", ("E1",), {"E1": (0.95, 0.01), "E2": (0.90, 0.02)}, "holds"),
    ("best", ("E1",), {"E1": (0.95, 0.05), "E2": (0.93, 0.02)}, "holds (not resolved at this budget: within the spreads, against E2)"),
    ("best", ("E1",), {"E1": (0.80, 0.01), "E4": (0.90, 0.01)}, "does not hold"),
    ("best", ("E1",), {"E1": (0.80, 0.01)}, "not run"),
    ("worse", ("E4", "E1"), {"E1": (0.95, 0.01), "E4": (0.60, 0.05)}, "holds"),
    ("worse", ("E4", "E1"), {"E1": (0.95, 0.01), "E4": (0.97, 0.05)}, "does not hold (not resolved at this budget: within the spreads, against E1)"),
    ("below", ("E0'", 0.10), {"E0'": (0.02, 0.01)}, "holds"),
    ("below", ("E0'", 0.10), {"E0'": (0.09, 0.05)}, "holds (not resolved at this budget: within the spreads)"),
    ("below", ("E0'", 0.10), {"E0'": (0.0, None)}, "holds (not resolved at this budget: one seed)"),
    ("best", ("E1",), {"E1": (0.95, 0.01), "E3": (0.99, None)}, "does not hold (not resolved at this budget: one seed, against E3)"),
    # every rival counts: one resolved above it decides, whatever the rival with the highest mean
    ("best", ("rwd1",), {"rwd1": (0.05, 0.0), "rwd2": (0.98, 0.001), "rwd4": (0.995, None)}, "does not hold"),
    ("best", ("E1",), {"E1": (0.95, 0.01), "E2": (0.90, 0.01), "E3": (0.89, 0.10)},
     "holds (not resolved at this budget: within the spreads, against E3)"),
    ("below", ("E0'", 0.10), {"E1": (0.9, 0.0)}, "not run"),
])
def test_orderings_hold_fail_or_do_not_resolve(kind, names, stats, verdict):
    assert ordering_verdict(kind, names, stats) == verdict


@pytest.mark.slow
def test_two_phase_figures_of_a_trained_policy_and_the_cached_extras(tmp_path):
    figures = two_phase_figures(SHIPPED_SAC, episodes=12)
    assert figures["successful_flights"] >= 8 and 0.0 < figures["t_star_share"] <= 1.0
    assert 0.0 <= figures["sir"] <= figures["t_star_share"]  # a flight without t* is not significant
    assert figures["dek_ds"] > 0 > figures["dek_tg"]  # kinetic energy stored in DS, spent in TG
    result = _finished_trial(tmp_path, "E0", "10,60.0,120.0\n20,40.0,140.0")
    extras = trial_extras(result)  # E0 trained on 40-140 deg in the paper: Test SR over that range too
    assert extras["key"]["paper_range_deg"] == [40.0, 140.0] and 0.5 <= extras["test_sr_paper_range"] <= 1.0
    assert extras["curriculum_range_deg"] == [40.0, 140.0] and curriculum_range(tmp_path) is None
    row = merge(tmp_path / "ablations.json", "obs", [result], {}, [extras])["studies"]["obs"]["E0"]
    assert row["test_sr_paper_range"] == [extras["test_sr_paper_range"]]


def test_extras_are_computed_once_and_fill_the_tables(tmp_path):
    result = _finished_trial(tmp_path, "E1", "20,-20.0,200.0")
    run = Path(result["run_dir"])
    extras = trial_extras(result)
    assert extras["curriculum_range_deg"] == [-20.0, 200.0] and extras["test_sr_paper_range"] is None
    stamp = (run / "extras.json").stat().st_mtime_ns
    assert trial_extras(result) == json.loads((run / "extras.json").read_text())
    assert (run / "extras.json").stat().st_mtime_ns == stamp  # read back, not evaluated again
    data = merge(tmp_path / "ablations.json", "obs", [result], {"minutes_per_trial": 30, "profile": "paper_track"},
                 [extras])
    row = data["studies"]["obs"]["E1"]
    assert row["t_star_share"] == [extras["two_phase"]["t_star_share"]] and row["curriculum_range_deg"] == [[-20.0, 200.0]]
    gamma = merge(tmp_path / "none.json", "gamma", [{**result, "study": "gamma", "config": "0.995 constant"}],
                  {"minutes_per_trial": 30, "profile": "paper_track"})
    data["studies"]["gamma"], data["budget"]["gamma"] = gamma["studies"]["gamma"], gamma["budget"]["gamma"]
    assert list(reference_rows("gamma", data)) == ["0.995 then 0.999 (obs E1)"]
    text = report_text(data)
    assert "| E1 | 1 | 90.0 |" in text and "[-20, 200]" in text and "| 0.995 then 0.999 (obs E1) | 1 |" in text
    assert '--study obs --only "E1" --seeds 1' in text  # the part of the study that ran
    # the gamma study's command runs its own row, not the reference it shows; it has no ordering of the paper
    assert "`python -m ds_mission.sweep --study gamma --seeds 1 --budget-minutes 30 --profile paper_track --out DIR`" in text
    assert text.count("The paper's orderings at this budget") == 1
    assert f"| E1 | {100 * extras['two_phase']['t_star_share']:.1f} |" in text
    assert f"| E1 | 1 | `{run / 'snapshot.pt'}` | 90.0 | 90.0 |" in text  # the cited file and its own Test SR
    data["budget"]["gamma"]["minutes_per_trial"] = 60  # another budget: not the same configuration
    assert reference_rows("gamma", data) == {}


def test_the_gamma_curves_draw_the_reference_rows_trials_too(tmp_path, monkeypatch):
    from ds_mission.analysis import ablation_report

    drawn = {}
    monkeypatch.setattr(ablation_report, "curves_figure",
                        lambda study, results, path: drawn.setdefault(study, [(r["config"], r["run_dir"]) for r in results]))
    e1 = _finished_trial(tmp_path, "E1", "20,-20.0,200.0")
    budget = {"steps_per_trial": 80_000_000, "minutes_per_trial": None, "profile": "paper_track"}
    ablation_report.write_ablations(tmp_path / "tables", "obs", [e1], budget)
    gamma = {**e1, "study": "gamma", "config": "0.995 constant"}
    ablation_report.write_ablations(tmp_path / "tables", "gamma", [gamma], budget)
    assert drawn["gamma"] == [("0.995 constant", e1["run_dir"]), ("0.995 then 0.999 (obs E1)", e1["run_dir"])]
    assert drawn["obs"] == [("E1", e1["run_dir"])]  # the observation study has no reference rows


PAPER_ENV = {"weak_wind_fraction": 0.4, "weak_wind_range": [6.0, 10.0], "psi_t_edge_fraction": 0.5,
             "far_target_fraction": 0.0, "moving_target_fraction": 0.0, "obs_noise": 0.0}


@pytest.mark.parametrize("env, command, card_starts, report_says", [
    (PAPER_ENV, "python -m ds_policy.train --config paper_track --run-dir R seed=1",
     "Paper track: trained on the paper's distribution only", "every test of this section is out of distribution"),
    (PAPER_ENV, "python -m ds_policy.train --config=paper_track_sac --run-dir R --resume",
     "Paper track: trained on the paper's distribution only", "every test of this section is out of distribution"),
    # the paper's distribution, but a product profile: not the paper track (ppo.pt's last stage)
    (PAPER_ENV, "python -m ds_policy.train --config ppo_finetune --run-dir R --init-from D/last.ckpt",
     "Trained (profile `ppo_finetune`, not the paper track's protocol) on the paper's distribution only",
     "every test of this section is out of distribution"),
    ({**PAPER_ENV, "far_target_fraction": 0.1, "far_target_range": [300.0, 900.0]}, "python -m ds_policy.train --config fast",
     "Training aids", "static targets at 300-900 m (10% of its static targets)"),
    ({**PAPER_ENV, "moving_target_fraction": 0.2, "moving_target_speed": [0.0, 16.0],
      "moving_target_heading_deg": [-180.0, 180.0]}, "python -m ds_policy.train --config paper_track",
     "Training aids", "moving targets at 0-16 m/s"),
    ({**PAPER_ENV, "obs_noise": 0.1}, "python -m ds_policy.train", "Training aids", "observation noise up to sigma = 0.1"),
    (None, "python -m ds_policy.train --config paper_track", "Training aids", "not recorded in the policy file"),
])
def test_a_policy_names_its_track_in_its_card_and_its_report(env, command, card_starts, report_says):
    from ds_mission.analysis.report import training_distribution_lines
    from ds_policy.policy_card import track_line, training_aids, training_profile

    assert track_line(env or {}, training_aids(env or {}), training_profile(command)).startswith(card_starts)
    assert report_says in training_distribution_lines(env)[0]


def test_the_shipped_paper_policy_is_the_median_e1_run(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("ship", Path(__file__).resolve().parents[1] / "scripts" / "ship_paper_policy.py")
    ship = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship)
    with pytest.raises(ValueError, match="no finished E1 trial"):
        ship.median_run(tmp_path)
    for seed, sr, status in ((1, 0.95, "ok"), (2, 0.91, "ok"), (3, 0.97, "ok"), (4, 0.93, "ok"), (5, None, "failed")):
        run = tmp_path / "obs" / "E1" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "final.pt").write_bytes(b"x")
        (run / "result.json").write_text(json.dumps({"seed": seed, "test_sr": sr, "status": status,
                                                     "policy_files": [str(run / "final.pt")]}))
    chosen = ship.median_run(tmp_path)  # 0.91, 0.93, 0.95, 0.97: the lower middle one
    assert chosen["seed"] == 4 and chosen["of_seeds"] == [2, 4, 1, 3]
    card = tmp_path / "paper"  # the card names every candidate, once even when made again
    card.with_suffix(".md").write_text("# Policy card: `paper.pt`\n")
    card.with_suffix(".json").write_text("{}")
    for _ in range(2):
        ship.add_selection(card, chosen)
    md = card.with_suffix(".md").read_text()
    assert md.count("## Selection") == 1 and "2: 91.0 %, 4: 93.0 %, 1: 95.0 %, 3: 97.0 %. Chosen: seed 4" in md
    assert json.loads(card.with_suffix(".json").read_text())["selection"]["of_seeds"] == [2, 4, 1, 3]
    (tmp_path / "obs" / "E1" / "seed4" / "final.pt").unlink()
    with pytest.raises(ValueError, match="seed 4's final snapshot is missing"):
        ship.median_run(tmp_path)


def test_a_published_log_keeps_its_evaluations_and_last_row_and_thins_the_rest():
    header = "step,psi_t_low,psi_t_high,eval_success\n"
    rows = [f"{65536 * (i + 1)},{-20.0 if i > 500 else 80.0},{200.0 if i > 500 else 100.0},"
            f"{0.9 if i % 150 == 149 else 'nan'}\n" for i in range(1000)]
    log = (header + "".join(rows)).encode()
    thinned = thinned_log(log, rows=100)
    lines = thinned.decode().splitlines(keepends=True)
    assert lines[0] == header and lines[-1] == rows[-1]  # the last row: the curriculum's range
    assert set(r for r in rows if ",0.9" in r) <= set(lines)  # every evaluation
    assert 100 <= len(lines) - 1 <= 110 and set(lines[1:]) <= set(rows)  # lines unchanged
    assert thinned_log(thinned, rows=100) == thinned  # a restored log is published again as it was
    assert thinned_log(log[:200], rows=100) == log[:200] and thinned_log(None) is None  # short logs stay whole


def test_the_best_of_the_papers_sets_is_judged_among_the_papers_sets_only():
    data = json.loads((Path(__file__).parents[1] / "docs/results/ablations/ablations.json").read_text())
    obs = data["studies"]["obs"]
    obs["E4_sincos"] = {**obs["E1"], "test_sr": [0.999] * len(obs["E1"]["seeds"])}  # ours, above every paper set
    obs["E4"] = {**obs["E1"], "test_sr": [0.5] * len(obs["E1"]["seeds"])}
    text = report_text(data)
    rival = max((name for name in obs if name not in ("E1", "E4_sincos")), key=lambda n: np.mean(obs[n]["test_sr"]))
    assert (("- E1 is the best observation set: holds" in text) is
            bool(np.mean(obs["E1"]["test_sr"]) > np.mean(obs[rival]["test_sr"])))
    assert "against E4_sincos" not in text.split("- E1 is the best observation set")[1].splitlines()[0]
    assert "(E4 worse than E4_sincos): holds" in text
    assert f"| E4_sincos | {len(obs['E1']['seeds'])} | " in text  # a row of its own, with no paper column


def test_the_late_snapshots_table_gives_each_snapshots_mean_and_the_change_over_them():
    table = {"A": {"snapshot_test_sr": [[0.80, 0.82, 0.84, 0.86, 0.90], [0.90, 0.90, 0.90, 0.90, 0.90]]},
             "B": {"snapshot_test_sr": [None]}}  # a failed trial: no snapshots, no row
    lines = snapshot_lines(table)
    assert "| configuration | seeds | 80 % | 85 % | 90 % | 95 % | 100 % | last - first |" in lines
    assert "| A | 2 | 85.0 +- 7.1 | 86.0 +- 5.7 | 87.0 +- 4.2 | 88.0 +- 2.8 | 90.0 +- 0.0 | +5.0 |" in lines
    assert not any(line.startswith("| B ") for line in lines)
    assert snapshot_lines({"A": {"snapshot_test_sr": [[0.9]]}}) == []  # one snapshot: no change to show


def test_the_longer_budget_section_pairs_each_seed_with_its_shorter_run():
    def tables(steps, test_sr, snapshots):
        row = {"seeds": [1, 2], "test_sr": test_sr, "snapshot_test_sr": snapshots}
        return {"budget": {"obs": {"steps_per_trial": steps}}, "studies": {"obs": {"E1": row}}}

    short = tables(80_000_000, [0.893, 0.960], [[0.89, 0.915], [0.95, 0.965]])
    longer = tables(200_000_000, [0.95, None], [[0.94, 0.955], None])  # seed 2 still running
    lines = longer_budget_lines(short, longer)
    assert lines[0] == "## The observation study at 200 M steps"
    assert "| E1 | 1 | 89.3 (91.5) | 95.0 (95.5) | +5.7 | - / - |" in lines and not any("| E1 | 2 |" in ln for ln in lines)
    assert ("- E1 at 200 M steps over 1 seed (the bar is over 5; the others follow): 95.0 %, which reaches 93 % "
            "(the same seeds at 80 M: 89.3 %).") in lines
    below = tables(200_000_000, [0.91, 0.92], [[0.9, 0.91], [0.9, 0.92]])
    assert any("91.5 %, which does not reach 93 %" in line for line in longer_budget_lines(short, below))
    assert longer_budget_lines(short, tables(200_000_000, [None, None], [None, None])) == []
    five = {"seeds": [1, 2, 3, 4, 5], "test_sr": [0.9] * 5, "snapshot_test_sr": [[0.9]] * 5, "t_star_share": [0.2] * 5}
    short["studies"]["obs"] |= {"E1": five, "E2": dict(five, test_sr=[0.8] * 5)}
    longer["studies"]["obs"] = {"E1": dict(five, test_sr=[0.95] * 5, t_star_share=[0.3, 0.4, 0.3, 0.4, 0.35]),
                                "E2": dict(five, test_sr=[0.85] * 5)}
    lines = longer_budget_lines(short, longer)
    assert "- E1 at 200 M steps over 5 seeds: 95.0 %, which reaches 93 % (the same seeds at 80 M: 90.0 %)." in lines
    assert "| E1 | 2 | 90.0 (90.0) | 95.0 (90.0) | +5.0 | 20.0 / 40.0 |" in lines
    assert "| E1, mean | 5 seeds | 90.0 | 95.0 | +5.0 | 20.0 / 35.0 |" in lines
    assert "| E2, mean | 5 seeds | 80.0 | 85.0 | +5.0 | 20.0 / 20.0 |" in lines  # the other sets: their change, no bar
    assert not any(line.startswith("- E2") for line in lines)
