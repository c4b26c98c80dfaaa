"""Ablation sweeps on local Ray: a study file of two tiny trials and one that fails."""

import json

import pytest

from ds_mission.analysis.sweep import load_study, main
from interrupted_commands import assert_ray_gone, sigterm_when_working

pytestmark = pytest.mark.slow  # local Ray and training trials (the quick tier: -m "not slow")
TINY = ["total_steps=4096", "eval_every_steps=100000000", "snapshot_fractions=(0.5,1.0)", "env.max_decisions=40"]


def test_two_trial_sweep_writes_the_table_resumes_and_reports_a_failure(tmp_path, capsys):
    study = tmp_path / "mine.json"
    study.write_text(json.dumps([
        {"name": "E1", "overrides": TINY},
        {"name": "E2", "overrides": [*TINY, "env.observation_set=E2"]},
        {"name": "broken", "overrides": [*TINY, "env.observation_set=E9"]},
    ]))
    out = tmp_path / "sweep"
    argv = ["--study", str(study), "--seeds", "1", "--budget-minutes", "5", "--profile", "tiny", "--episodes", "8",
            "--workers", "2", "--out", str(out)]
    assert main(argv) == 1  # one trial failed
    said = capsys.readouterr().out  # the tables after each trial that ends while others run, and at the end
    assert "tables of 1 of 3 trials written" in said and "tables of 3 of 3 trials written" in said
    data = json.loads((out / "ablations.json").read_text())
    table = data["studies"]["mine"]
    assert table["E1"]["status"] == ["ok"] and table["E2"]["status"] == ["ok"]
    assert 0.0 <= table["E1"]["test_sr"][0] <= 1.0 and len(table["E1"]["policy_files"][0]) == 2
    assert table["broken"]["status"] == ["failed"] and "observation_set" in table["broken"]["errors"][0]
    assert data["budget"]["mine"]["minutes_per_trial"] == 5.0 and data["budget"]["mine"]["clock"] == "cpu"
    report = (out / "report.md").read_text()
    assert "| E1 | 1 |" in report and "broken" in report and (out / "curves_mine.png").stat().st_size > 0
    done = {name: (out / "mine" / name / "seed1" / "result.json").stat().st_mtime_ns for name in ("E1", "E2")}
    capsys.readouterr()
    published = tmp_path / "docs"
    assert main([*argv, "--publish", str(published), "--recheck"]) == 1
    said = capsys.readouterr().out
    assert "3 trials: 2 done before, 1 to run" in said and "tables of 3 of 3 trials written" in said
    # --recheck: the cited files flown on unseen missions (tests/test_recheck.py: --update keeps those flown before)
    rechecked = json.loads((published / "recheck" / "recheck.json").read_text())
    assert [(r["configuration"], r["seed"]) for r in rechecked["files"]] == [("E1", 1), ("E2", 1)]
    assert rechecked["command"].endswith("--update") and rechecked["episodes"] == 2000
    assert done == {name: (out / "mine" / name / "seed1" / "result.json").stat().st_mtime_ns for name in done}
    copied = json.loads((published / "ablations.json").read_text())["studies"]["mine"]
    assert copied["E1"]["policy_files"] == ["policies/mine/E1/seed1.pt"] and copied["broken"]["policy_files"] == [None]
    assert (published / "policies/mine/E1/seed1.pt").stat().st_size > 0 and (published / "curves_mine.png").exists()
    log = (published / "logs/mine/E1/seed1.csv").read_text()  # what a lost --out gets back (ds_mission.restore)
    assert log == (out / "mine" / "E1" / "seed1" / "log.csv").read_text() and log.startswith("step,")
    assert "| E1 | 1 |" in (published / "report.md").read_text()
    # rebuilding the tables of finished trials with another --workers keeps how they were trained
    assert main([*argv[:-4], "--workers", "1", "--out", str(out), "--only", "E1", "--only", "E2"]) == 0
    assert json.loads((out / "ablations.json").read_text())["budget"]["mine"]["trials_at_a_time"] == 2


def test_the_final_snapshot_is_the_last_file_whatever_its_digits():
    from ds_mission.analysis.sweep import snapshot_files

    names = ["snapshot_8310464.pt", "snapshot_9811584.pt", "snapshot_10358720.pt"]  # a SAC trial's 7 and 8 digits
    assert snapshot_files({"snapshots": [names[0], *names, names[-1]]}) == names


def test_seed_counts_per_configuration_and_seed_major_order(tmp_path):
    from ds_mission.analysis.sweep import parse_seeds_of, plan

    _, configs = load_study("obs")
    trials = plan("obs", configs, 2, "ppo", 5, 10, tmp_path, parse_seeds_of(["E1=3", "E0'=3"], configs))
    assert len(trials) == 8 * 2 + 2 and [t.seed for t in trials[:8]] == [1] * 8
    assert sorted((t.config, t.seed) for t in trials if t.seed == 3) == [("E0'", 3), ("E1", 3)]
    assert all(t.overrides == tuple(configs[t.config][1]) for t in trials)


def test_studies_and_bad_study_files(tmp_path, capsys):
    name, configs = load_study("obs")
    assert name == "obs" and set(configs) == {"E1", "E2", "E3", "E4", "G1", "E0", "E0'", "E4_sincos"}
    assert set(load_study("arch")[1]) >= {"512x512x512", "512x512", "256x256x256"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("- {overrides: [seed=1]}\n")
    assert main(["--study", str(bad), "--budget-minutes", "1", "--out", str(tmp_path)]) == 2
    assert "needs a 'name'" in capsys.readouterr().err
    assert main(["--study", "nope", "--budget-minutes", "1", "--out", str(tmp_path)]) == 2


def test_local_ray_stays_on_loopback():
    from ds_mission.analysis.ray_runtime import start_ray

    ray = start_ray(2)
    assert ray.get_runtime_context().gcs_address.startswith("127.0.0.1:")


def test_wind_direction_section_from_published_e1_and_g1_policies(tmp_path):
    from ds_mission.analysis import wind_direction_ablation as wd
    from ds_policy.stand_in import export_untrained
    from ds_sim.config import make_config

    policies = {name: [export_untrained(tmp_path / f"{name}.pt", config=make_config(observation_set=name))]
                for name in wd.CONFIGS}
    table = wd.wind_direction_table(policies, episodes=4)
    assert set(table) == {"E1", "G1"} and table["G1"]["psi_w_deg"][0] == -90.0
    assert len(table["E1"]["success_rate"]) == 1 and len(table["E1"]["success_rate"][0]) == 7
    assert wd.wind_direction_figure(table, tmp_path / "wd.png").stat().st_size > 0
    lines = wd.report_lines(table)
    assert lines[0] == "## Wind direction (Fig. S1-2 B)" and any(line.startswith("| G1 |") for line in lines)


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has a GPU")
def test_gpu_trials_where_the_cluster_has_no_gpu_are_refused_before_any_trial(tmp_path, capsys):
    path = tmp_path / "study.json"
    path.write_text(json.dumps([{"name": "E1", "overrides": TINY}]))
    code = main(["--study", str(path), "--profile", "tiny", "--budget-minutes", "1", "--gpus-per-trial", "0.5",
                 "--workers", "1", "--out", str(tmp_path / "sweep")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip() == "python -m ds_mission.sweep: --gpus-per-trial 0.5: no node of the Ray cluster has a GPU"
    assert not list((tmp_path / "sweep").rglob("*"))  # no trial folder, and the marker is gone


def test_sigterm_ends_the_sweep_and_its_local_ray(tmp_path):
    """SIGTERM while a trial trains: exit 130 with one line, and nothing of the sweep's Ray is
    left: no process, no session folder, no marker in --out."""
    import subprocess
    import sys
    import time

    study = tmp_path / "study.json"
    study.write_text(json.dumps([{"name": "E1", "overrides": ["env.max_decisions=40"]}]))
    out = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "ds_mission.sweep", "--study", str(study), "--seeds", "1",
                             "--profile", "tiny", "--budget-minutes", "5", "--workers", "1", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)

    def working() -> None:
        deadline = time.monotonic() + 300
        while not (out / "study" / "E1" / "seed1" / "log.csv").exists():  # the trial trains in a Ray worker
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.5)

    ray_dir = sigterm_when_working(proc, working)
    assert not list(out.glob(".sweep_*"))
    assert_ray_gone(ray_dir)


def test_budget_in_steps_minutes_or_both(tmp_path):
    """--budget-steps sets total_steps (the schedule spans it); --budget-minutes the CPU clock; both:
    whichever comes first; the report says which and gives the flags back."""
    from ds_mission.analysis.ablation_report import budget_flags, budget_words
    from ds_mission.analysis.sweep import plan

    _, configs = load_study("obs")
    steps, minutes, both = (plan("obs", configs, 1, "paper_track", m, 10, tmp_path, budget_steps=n)[0].budget_settings()
                            for m, n in ((0.0, 80_000_000), (30.0, 0), (90.0, 80_000_000)))
    assert steps == ["total_steps=80000000"]
    assert minutes == ["budget_minutes=30.0", "budget_clock=cpu"]
    assert both == ["total_steps=80000000", "budget_minutes=90.0", "budget_clock=cpu"]
    assert budget_words({"steps_per_trial": 80_000_000}) == "80 M environment steps"
    assert budget_words({"minutes_per_trial": 30.0}).startswith("30 CPU-minutes")
    assert budget_words({"steps_per_trial": 80_000_000, "minutes_per_trial": 90.0}) == \
        "80 M environment steps (at most 90 CPU-minutes (the trial process's CPU time), whichever comes first)"
    assert budget_flags({"steps_per_trial": 80_000_000, "minutes_per_trial": 90.0}) == \
        "--budget-steps 80000000 --budget-minutes 90"
