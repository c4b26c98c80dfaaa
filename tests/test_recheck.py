"""``python -m ds_mission.recheck``: the cited files of a published ablation folder flown on
missions its tables never used, beside the Test SR the tables report for them."""

from __future__ import annotations

import json
from pathlib import Path

from cited_table import CITED, write_cited_table
from ds_mission.analysis import recheck
from ds_mission.analysis.trial_analysis import snapshot_success_rates
from ds_policy.policy_file import POLICY_DIR

OWN_MISSIONS = 20  # the tables' own test missions in these folders: seeds 0 .. 19


def published_folder(root: Path, reported: float) -> Path:
    """A published folder whose table cites the shipped ``fast.pt`` as obs E1 seed 1, with ``reported``
    as that file's Test SR on the tables' own missions."""
    return write_cited_table(root / "published", POLICY_DIR / "fast.pt", reported, OWN_MISSIONS)


def test_each_cited_file_is_flown_on_missions_beyond_the_tables_own_and_set_beside_its_report(tmp_path):
    episodes, seed = 40, 5000
    folder = published_folder(tmp_path, reported=0.5)
    assert recheck.main(["--published", str(folder), "--out", str(tmp_path / "out"), "--episodes", str(episodes),
                         "--seed", str(seed), "--tolerance", "60"]) == 0
    result = json.loads((tmp_path / "out" / "recheck.json").read_text())
    (row,) = result["files"]
    expected = snapshot_success_rates([str(folder / CITED)], episodes, seed=seed)[0]
    assert row["rechecked"] == expected  # the same missions as the evaluator's seeds seed .. seed + episodes - 1
    assert (row["study"], row["configuration"], row["seed"]) == ("obs", "E1", 1)
    assert abs(row["difference_points"] - 100 * (expected - 0.5)) < 1e-9
    text = (tmp_path / "out" / "recheck.md").read_text()
    assert f"`{CITED}`" in text and f"seeds {seed} .. {seed + episodes - 1}" in text


def test_a_file_beyond_the_tolerance_is_marked_and_exits_1(tmp_path):
    folder = published_folder(tmp_path, reported=0.0)  # fast.pt flies far more than 0 % of the missions
    assert recheck.main(["--published", str(folder), "--out", str(tmp_path / "out"), "--episodes", "20",
                         "--seed", "100"]) == 1
    assert "**no**" in (tmp_path / "out" / "recheck.md").read_text()


def test_force_writes_over_a_finished_recheck(tmp_path):
    folder = published_folder(tmp_path, reported=0.9)
    argv = ["--published", str(folder), "--out", str(tmp_path / "out"), "--episodes", "10", "--seed", "100",
            "--tolerance", "100"]
    assert recheck.main(argv) == 0
    assert recheck.main([*argv, "--force"]) == 0


def test_update_flies_only_the_files_its_recheck_has_not_flown_at_their_reported_value(tmp_path):
    folder = published_folder(tmp_path, reported=0.9)
    out = tmp_path / "out"
    argv = ["--published", str(folder), "--out", str(out), "--episodes", "10", "--seed", "100", "--tolerance", "100"]
    assert recheck.main(argv) == 0
    flown = json.loads((out / "recheck.json").read_text())["files"][0]["rechecked"]
    earlier = json.loads((out / "recheck.json").read_text())
    earlier["files"][0]["rechecked"] = 0.123  # a rate no flight of these 10 missions gives: kept, not flown again
    (out / "recheck.json").write_text(json.dumps(earlier))
    assert recheck.main([*argv, "--update"]) == 0
    (row,) = json.loads((out / "recheck.json").read_text())["files"]
    assert row["rechecked"] == 0.123 and abs(row["difference_points"] - 100 * (0.123 - 0.9)) < 1e-9
    assert "--update" in json.loads((out / "recheck.json").read_text())["command"]
    write_cited_table(folder, None, 0.8, OWN_MISSIONS)  # the trial run again: another reported value
    assert recheck.main([*argv, "--update"]) == 0
    assert json.loads((out / "recheck.json").read_text())["files"][0]["rechecked"] == flown  # flown again
