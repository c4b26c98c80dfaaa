"""python -m ds_mission.summary: a published study as the README's short table, each cited file
beside its recheck on unseen missions; the README's table is the one the published files give."""

from pathlib import Path

import pytest

from ds_mission.analysis.study_summary import main, summary_lines

ROOT = Path(__file__).resolve().parents[1]


def _row(test_sr, reported, flights):
    k = len(test_sr)
    return {"seeds": list(range(1, k + 1)), "test_sr": test_sr, "policy_file_test_sr": reported,
            "t_star_share": [0.5] * k, "curriculum_range_deg": [[-20.0, 200.0]] * k,
            "two_phase": [{"successful_flights": f} for f in flights]}


def test_each_cited_file_reads_its_recheck_or_says_it_has_none():
    data = {"studies": {"obs": {"E1": _row([0.9, 0.96], [0.91, 0.95], [900, 950]),
                                "E0'": {**_row([0.0], [0.001], [1]), "test_sr_paper_range": [0.0]}}}}
    rechecked = {("obs", "E1", 1, 0.91): 0.92, ("obs", "E1", 2, 0.94): 0.97}  # seed 2: a recheck of an older table
    lines = summary_lines(data, ["obs"], (rechecked, 2000))
    assert lines[0].endswith("| cited files, per seed: reported / 2000 unseen missions (%) |")
    assert lines[2] == "| E1 | 2 | 93.0 +- 4.2 | 97.3 +- 0.8 | 50.0 +- 0.0 | [-20, 200] | 91.0 / 92.0, 95.0 / not rechecked |"
    assert lines[3] == ("| E0' (no airspeed) | 1 | 0.0 (0.0 over the paper's 80-100 deg) | - (Training SR 0.0) | "
                        "50.0 (of 1 flight) | [-20, 200] | 0.1 / not rechecked |")


@pytest.mark.parametrize("argv", [
    ["--published", "docs/results/ablations/paper_steps"],
    ["--published", "docs/results/ablations/paper_steps", "--study", "reward"],
    ["--published", "docs/results/ablations/paper_steps", "--study", "gamma"],
    ["--published", "docs/results/ablations", "--study", "obs", "--study", "gamma", "--study", "algorithm"],
])
def test_the_readmes_tables_are_the_ones_the_published_files_give(argv, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(argv) == 0
    table = capsys.readouterr().out.strip()
    readme = (ROOT / "README.md").read_text()
    assert f"`python -m ds_mission.summary {' '.join(argv)}`" in readme  # the README names the command
    assert table in readme, f"README.md's table is stale: paste `python -m ds_mission.summary {' '.join(argv)}` into it"
