"""A lost sweep folder restored from the published tables: the sweep then sees its trials as
finished, their two-phase figures are not computed again, and publishing them anew gives back
the same tables and files."""

import json
import shutil
from pathlib import Path

from ds_mission.analysis import trial_analysis
from ds_mission.analysis.ablation_report import publish
from ds_mission.analysis.restore import main, restore
from ds_mission.analysis.sweep import finished, load_study, plan
from ds_mission.analysis.trial_analysis import trial_extras

PUBLISHED = Path(__file__).resolve().parents[1] / "docs" / "results" / "ablations"


def test_restored_trials_are_finished_for_the_sweep_and_publish_the_same_tables(tmp_path, monkeypatch):
    source = tmp_path / "published"
    shutil.copytree(PUBLISHED, source)
    log = source / "logs" / "obs" / "E1" / "seed2.csv"  # a published training log comes back as log.csv
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text("step,psi_t_low,psi_t_high\n80019456,-20.0,200.0\n")
    out = tmp_path / "runs"
    assert main(["--published", str(source), "--out", str(out)]) == 0
    table = json.loads((source / "ablations.json").read_text())
    _, configs = load_study("obs")
    budget = table["budget"]["obs"]
    trials = plan("obs", {"E1": configs["E1"]}, 6, budget["profile"], 0.0, budget["test_episodes_per_snapshot"],
                  out, budget_steps=budget["steps_per_trial"])

    def no_evaluation(*args, **kwargs):
        raise AssertionError("a restored trial's two-phase figures were computed again")

    monkeypatch.setattr(trial_analysis, "two_phase_figures", no_evaluation)
    row = table["studies"]["obs"]["E1"]
    for index, trial in enumerate(trials):
        result = finished(trial)  # the sweep's own identity check: profile, overrides, budget, threads
        assert result is not None and result["test_sr"] == row["test_sr"][index]
        assert result["snapshot_test_sr"] == row["snapshot_test_sr"][index] and result["outputs"] == "restored"
        assert trial_extras(result)["two_phase"] == row["two_phase"][index]
    assert (out / "obs" / "E1" / "seed2" / "log.csv").read_text() == log.read_text()
    assert not (out / "obs" / "E1" / "seed1" / "log.csv").exists()  # published before logs were
    restored = json.loads((out / "ablations.json").read_text())["studies"]["obs"]["E1"]
    assert restored["policy_files"][0] == [str(out / "obs" / "E1" / "seed1" / "published.pt")]

    stamp = (out / "obs" / "E1" / "seed1" / "result.json").stat().st_mtime_ns
    assert restore(source, out) == 0  # a trial the folder holds is never touched
    assert (out / "obs" / "E1" / "seed1" / "result.json").stat().st_mtime_ns == stamp

    (tmp_path / "again").mkdir()  # Fig. S1-2 B of the same files: read from its cache, not flown again
    shutil.copyfile(source / "wind_direction.json", tmp_path / "again" / "wind_direction.json")
    again = publish(out, tmp_path / "again")
    assert json.loads((again / "ablations.json").read_text())["studies"] == table["studies"]
    for name in ("policies/obs/E1/seed3.pt", "policies/gamma/0.995 constant/seed1.pt"):
        assert (again / name).read_bytes() == (source / name).read_bytes()
    assert (again / "logs" / "obs" / "E1" / "seed2.csv").read_text() == log.read_text()


def test_publishing_the_longer_budget_rewrites_the_section_of_the_folder_above(tmp_path):
    published = tmp_path / "published"
    shutil.copytree(PUBLISHED, published)
    report = published / "report.md"
    section = "## The observation study at 200 M steps"
    report.write_text(report.read_text().split(section)[0])  # as an earlier publish of the 80 M tables left it
    out = tmp_path / "runs"
    assert restore(published / "paper_steps", out) > 0
    publish(out, published / "paper_steps")  # the sweep at 200 M steps publishes only its own subfolder
    text = report.read_text()
    assert section in text and text == (PUBLISHED / "report.md").read_text()
    assert json.loads((published / "ablations.json").read_text()) == json.loads((PUBLISHED / "ablations.json").read_text())
