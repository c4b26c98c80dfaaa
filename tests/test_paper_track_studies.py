"""scripts/paper_track_studies.py: the paper track's studies in order, each step a sweep command
the sweep accepts."""

import json
import sys
from pathlib import Path

import pytest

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
    assert list(paper_track_studies.PLAN)[1:4] == ["gamma", "algorithm", "E1_paper_steps"]  # the two-phase question,
    # then whether E1 reaches 93 % at the paper's budget, before the tables at that budget
    assert set(paper_track_studies.SUBFOLDER) == {step for step in paper_track_studies.PLAN if "paper_steps" in step}


def test_dry_run_prints_the_steps_from_the_one_asked_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "paper"
    assert paper_track_studies.main(["--out", str(out), "--from", "reward_paper_steps", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "[1/6] reward_paper_steps", "[2/6] gamma_paper_steps", "[3/6] obs_paper_steps_third_seeds", "[4/6] obs",
        "[5/6] obs_third_seeds", "[6/6] reward"]  # the studies with no row at 2e8 steps before the third seeds
    assert lines[2].endswith("decided from the table once its study has run")  # obs_paper_steps has not run
    assert lines[4].endswith("decided from the table once its study has run")  # obs has not run
    assert [line.split("--out ")[1] for line in lines if "--out" in line] == [
        str(out / "paper_steps"), str(out / "paper_steps"), str(out), str(out)]
    assert paper_track_studies.main(["--out", str(out), "--from", "E1_paper_steps", "--dry-run"]) == 0
    assert capsys.readouterr().out.splitlines()[0].endswith(f"--out {out / 'paper_steps'}")  # its own budget, own folder
    docs = tmp_path / "docs"  # --publish: each step's sweep publishes there, the 2e8 probe in its subfolder
    assert paper_track_studies.main(["--out", str(out), "--publish", str(docs), "--from", "gamma_paper_steps",
                                     "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith(f"--out {out / 'paper_steps'} --publish {docs / 'paper_steps'} --recheck")
    assert lines[2].endswith(f"--out {out} --publish {docs} --recheck")  # each publish rechecked on unseen missions
    assert not out.exists() and not docs.exists()


def _row(test_sr: list[float]) -> dict:
    return {"seeds": list(range(1, len(test_sr) + 1)), "test_sr": test_sr}


@pytest.mark.parametrize("table, third", [
    ({"E1": _row([0.90, 0.92, 0.94]), "E2": _row([0.91, 0.95]), "E4": _row([0.60, 0.62])}, ["E2"]),  # E1 has 3 already
    ({"E1": _row([0.90, 0.92, 0.94]), "E2": _row([0.70, 0.72]), "E4": _row([0.60, 0.62])}, []),  # all resolve
    # a failed seed: E0's one measured seed resolves nothing (no spread), so it gets a third
    ({"E2": _row([0.80, 0.90]), "E3": _row([0.84, 0.86]), "E0": _row([0.2, None])}, ["E2", "E3", "E0"]),
])
def test_a_third_seed_goes_where_two_means_lie_within_their_spreads(table, third):
    assert paper_track_studies.unresolved(table) == third


def test_the_third_seed_step_reads_the_obs_table(tmp_path, capsys):
    out = tmp_path / "paper"
    out.mkdir()
    table = {"E1": _row([0.90, 0.92, 0.94, 0.9, 0.9, 0.9]), "E3": _row([0.91, 0.95]), "E0": _row([0.2, 0.25])}
    (out / "ablations.json").write_text(json.dumps({"budget": {}, "studies": {"obs": table}}))
    assert paper_track_studies.third_seed_flags(out, "obs") == ["--seeds-of", "E3=3"]
    assert paper_track_studies.third_seed_flags(out, "reward") is None
    (out / "obs" / "E0" / "seed3").mkdir(parents=True)
    (out / "obs" / "E0" / "seed3" / "result.json").write_text("{}")  # given in an earlier pass: it stays
    assert paper_track_studies.third_seed_flags(out, "obs") == ["--seeds-of", "E3=3", "--seeds-of", "E0=3"]
    (out / "obs" / "E0" / "seed3" / "result.json").unlink()
    assert paper_track_studies.main(["--out", str(out), "--from", "obs_third_seeds", "--dry-run"]) == 0
    assert "--budget-steps 80000000 --seeds-of E3=3 --workers 2" in capsys.readouterr().out.splitlines()[0]
    steps_folder = out / "paper_steps"  # the 2e8-step third seeds read their own folder's table
    steps_folder.mkdir()
    table["E0"] = _row([0.93, 0.97])
    (steps_folder / "ablations.json").write_text(json.dumps({"budget": {}, "studies": {"obs": table}}))
    assert paper_track_studies.main(["--out", str(out), "--from", "obs_paper_steps_third_seeds", "--dry-run"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "--budget-steps 200000000 --seeds-of E3=3 --seeds-of E0=3 --workers 2" in first
    assert first.endswith(f"--out {steps_folder}")
