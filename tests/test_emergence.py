"""What makes the two-phase strategy emerge: a setting's t* share against its reference, with
the verdict the seed spreads allow, and the report's section built from ablations.json."""

from pathlib import Path

import pytest

from ds_mission.analysis.ablation_report import report_text
from ds_mission.analysis.emergence import compare, emergence_figure, emergence_lines, rank_p


def _row(shares: list[float | None]) -> dict:
    """A configuration row of ablations.json with the given t* shares (None: a failed trial)."""
    return {"seeds": list(range(1, len(shares) + 1)), "training_sr": [0.9] * len(shares),
            "test_sr": [0.9] * len(shares), "snapshot_test_sr": [[0.9]] * len(shares),
            "status": ["ok"] * len(shares), "policy_files": [["a.pt"]] * len(shares), "errors": [""] * len(shares),
            "two_phase": [None if s is None else {"t_star_share": s} for s in shares]}


@pytest.mark.parametrize("shares, reference, difference, verdict", [
    ([0.90, 0.94], [0.40, 0.50], 47.0, "higher"),
    ([0.20, 0.30], [0.40, 0.50], -20.0, "lower"),
    ([0.50, 0.60], [0.20, 0.80], 5.0, "higher, not resolved (within the spreads)"),  # inside the reference's spread
    ([0.10, 0.90], [0.40, 0.50], 5.0, "higher, not resolved (within the spreads)"),  # inside the setting's own
    ([0.70], [0.60], 10.0, "higher, not resolved (one seed)"),  # no spread to measure it against
    ([0.90], [0.40, 0.42], 49.0, "higher, not resolved (one seed)"),  # one side is enough
    ([0.483], [0.40, 0.5665], 0.0, "the same (to 0.1 points)"),  # a difference the table shows as 0.0
])
def test_a_difference_is_resolved_only_beyond_both_spreads(shares, reference, difference, verdict):
    found, words, resolved = compare(shares, reference)
    assert found == pytest.approx(difference) and words == verdict
    assert resolved is (verdict in ("higher", "lower"))


def test_the_section_compares_each_setting_with_the_configuration_it_changes(tmp_path):
    steps = {"steps_per_trial": 80_000_000, "minutes_per_trial": None, "profile": "paper_track"}
    data = {"budget": {"obs": steps, "gamma": steps, "reward": steps,
                       "algorithm": {"steps_per_trial": None, "minutes_per_trial": 180, "profile": "paper_track"}},
            "studies": {"obs": {"E1": _row([0.2, 0.6, 0.4]), "E4": _row([0.30, None, 0.34]),
                                "E0": {**_row([0.93]), "curriculum_range_deg": [[50.0, 130.0]]}},
                        "gamma": {"0.995 constant": _row([0.90, 0.95])},
                        "algorithm": {"sac": _row([0.5, 0.3])},
                        "reward": {"rwd1": _row([0.5, 0.6]), "rwd3": _row([None, None])}}}
    lines = emergence_lines(data)
    assert "| discount | 0.995 constant | 90.0, 95.0 | 92.5 +- 3.5 | E1 | 40.0 +- 20.0 | +52.5 | 0.200 | higher |" in lines
    assert "| observation set | E4 | 30.0, 34.0 | 32.0 +- 2.8 | E1 | 40.0 +- 20.0 | -8.0 | 0.800 | " \
           "lower, not resolved (within the spreads) |" in lines  # the failed seed is left out
    assert any(line.startswith("| algorithm | sac |") and "(the two studies have different budgets)" in line
               for line in lines)
    assert not any("rwd3" in line for line in lines)  # no two-phase figures: no row
    assert "| observation set | E0 | 93.0 | 93.0 | E1 | 40.0 +- 20.0 | +53.0 | 0.500 | higher, not resolved (one seed) (its curriculum " \
           "reached [50, 130] deg only: a share over other missions, not comparable one to one) |" in lines
    assert "Resolved at this budget: discount (0.995 constant: higher than E1 by 52.5 points)." in lines  # not E0
    assert "## What makes the two-phase strategy emerge" in report_text(data)
    assert emergence_figure(data, tmp_path / "f.png").stat().st_size > 10_000  # drawn


def test_the_rank_test_says_how_much_few_seeds_can_tell():
    assert rank_p([0.081, 0.168], [0.178, 0.617, 0.286, 0.492, 0.456, 0.867]) == pytest.approx(2 / 28)  # all below
    assert rank_p([0.5], [0.4]) == 1.0  # one seed each: nothing to tell


def test_without_a_resolved_difference_the_section_says_so_and_gives_the_reference_spread():
    data = {"budget": {"obs": {}}, "studies": {"obs": {"E1": _row([0.2, 0.6]), "E2": _row([0.3, 0.5])}}}
    assert emergence_lines(data)[-4] == ("No setting studied so far moves the share beyond the seed spread of the "
                                         "configuration it changes. E1's own seeds span 20.0-60.0 %.")
    alone = {"budget": {}, "studies": {"obs": {"E1": _row([0.2, 0.6])}}}
    assert emergence_lines(alone) == [] and emergence_figure(alone, Path("/nonexistent/f.png")) is None  # nothing beside it
