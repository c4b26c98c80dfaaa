"""The ablation tables as a picture: our Test SR per seed beside the paper's mean +- std."""

import pytest

from ds_mission.analysis.ablation_report import PAPER, report_text, success_rate_figures
from ds_mission.analysis.success_rate_figure import paper_value, success_rate_figure


@pytest.mark.parametrize("text, value", [
    ("97.3 +- 0.8", (97.3, 0.8)),
    ("0.0", (0.0, None)),  # one number, no spread
    ("fails", (0.0, None)),
    ("-", None),  # the paper gives none
])
def test_the_papers_numbers_are_read_as_printed(text, value):
    assert paper_value(text) == value


def _row(test_sr):
    """A configuration row of ablations.json with these Test SRs (None: a failed trial)."""
    k = len(test_sr)
    return {"seeds": list(range(1, k + 1)), "test_sr": test_sr, "training_sr": test_sr,
            "snapshot_test_sr": [[v] if v is not None else [] for v in test_sr], "policy_files": [["a.pt"]] * k,
            "status": ["ok" if v is not None else "failed" for v in test_sr], "errors": [""] * k}


def test_each_study_is_drawn_beside_the_paper_and_the_report_shows_it(tmp_path):
    steps = {"steps_per_trial": 80_000_000, "profile": "paper_track"}
    data = {"budget": {"obs": steps, "gamma": steps},
            "studies": {"obs": {"E1": _row([0.9, 0.95, None]), "E4_sincos": _row([0.97])},  # a failed seed
                        "gamma": {"0.995 constant": _row([0.91, 0.92])}}}
    drawn = success_rate_figures(data, tmp_path)
    assert [p.name for p in drawn] == ["test_sr_obs.png", "test_sr_gamma.png"]
    assert all(p.stat().st_size > 10_000 for p in drawn)
    text = report_text(data)
    assert "![Test SR beside the paper's](test_sr_obs.png)" in text and "(test_sr_gamma.png)" in text
    # a study neither side has a number for draws nothing
    assert success_rate_figure({"x": _row([None])}, {}, "t", tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()
    assert success_rate_figure({}, PAPER["reward"], "the paper's only", tmp_path / "paper.png").stat().st_size > 10_000
