"""scripts/paper_track_studies.py: the paper track's studies in order, each step a sweep command
the sweep accepts."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import paper_track_studies  # noqa: E402
from ds_mission.analysis import sweep  # noqa: E402


def test_every_step_is_a_sweep_command_the_sweep_accepts(tmp_path):
    for step, argv in paper_track_studies.PLAN.items():
        args = sweep.parse_args([*argv, "--out", str(tmp_path)])
        study, configs, _ = sweep.selected_study(args)  # overrides checked against the profile
        assert configs, step
        if step in paper_track_studies.SUBFOLDER:  # another budget, in a folder of its own
            assert args.budget_steps == paper_track_studies.PAPER_STEPS
        elif args.profile == "paper_track" and study != "algorithm":
            assert args.budget_steps == paper_track_studies.STEPS and not args.budget_minutes
    assert list(paper_track_studies.PLAN)[0] == "E1"  # its Test SR decides whether the budget stands
    assert list(paper_track_studies.PLAN)[1:3] == ["gamma", "algorithm"]  # the two-phase question, before the tables


def test_dry_run_prints_the_steps_from_the_one_asked_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "paper"
    assert paper_track_studies.main(["--out", str(out), "--from", "obs", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["[1/3] obs", "[2/3] reward", "[3/3] E1_paper_steps"]
    assert [line.split("--out ")[1] for line in lines] == [str(out), str(out), str(out / "paper_steps")]
    assert not out.exists()
