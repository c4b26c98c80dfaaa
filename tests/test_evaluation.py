"""Monte Carlo runner, Wilson intervals, binning, reproducibility, policy checks and the CLI."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest
import torch
from scipy.stats import binomtest

from ds_policy.baseline import SteerToTarget, baseline_policy
from ds_mission.analysis.evaluate import main
from ds_sim.rollout import evaluate
from ds_mission.analysis.evaluation import (Episodes, PolicyHandle, evaluation_config, outcome_maps,
                                   outcome_summary, outcomes_by_bin, resolve_policy)
from ds_mission.analysis.parallel import Cell, run_cells
from ds_mission.analysis.statistics import bin_index, binned_mean_2d, binned_rates, mean_std, separated, wilson_interval
from ds_policy import export_policy
from ds_sim.config import make_config
from ds_sim.observations import observation_spec
from interrupted_commands import assert_ray_gone, sigterm_when_working

torch.set_num_threads(1)
STEER = baseline_policy()


@pytest.mark.parametrize("k, n, low, high", [(0, 10, 0.0, 0.2775), (5, 10, 0.2366, 0.7634), (10, 10, 0.7225, 1.0),
                                             (973, 1000, 0.9610, 0.9814), (1, 3, 0.0615, 0.7923)])
def test_wilson_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert float(lo) == pytest.approx(low, abs=1e-4) and float(hi) == pytest.approx(high, abs=1e-4)
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert float(lo) == pytest.approx(ref.low, abs=1e-9) and float(hi) == pytest.approx(ref.high, abs=1e-9)


def test_wilson_vectorised_and_empty():
    lo, hi = wilson_interval(np.array([0, 3]), np.array([0, 4]))
    assert np.isnan(lo[0]) and np.isnan(hi[0]) and 0 < lo[1] < 0.75 < hi[1] < 1


def test_bins_half_open_last_closed():
    edges = (0.0, 20.0, 40.0, 60.0)
    assert bin_index([0.0, 19.999, 20.0, 59.0, 60.0, -1e-9, 60.1], edges).tolist() == [0, 0, 1, 2, 2, -1, -1]
    rates = binned_rates(np.array([5.0, 25.0, 30.0, 60.0, 99.0]), np.array([1, 0, 1, 1, 1], bool), edges)
    assert rates.trials.tolist() == [1, 2, 1] and rates.count.tolist() == [1, 1, 1]
    assert rates.rate.tolist() == [1.0, 0.5, 1.0]


def test_map_layout_and_occupancy():
    x = np.array([10.0, 10.0, 10.0, 170.0, 100.0])
    y = np.array([7.0, 7.0, 19.0, 19.0, 13.0])
    v = np.array([1.0, 0.0, 1.0, 1.0, np.nan])
    m = binned_mean_2d(x, y, v, (0.0, 90.0, 180.0), (6.0, 13.0, 20.0), min_count=1, names=("psi_t_deg", "w_ref"))
    assert m.value.shape == (2, 2)  # (y bins, x bins)
    assert m.value[0, 0] == 0.5 and m.value[1, 0] == 1.0 and m.value[1, 1] == 1.0
    assert np.isnan(m.value[0, 1])  # the NaN sample (13 m/s falls in the upper bin) is left out
    assert m.count.tolist() == [[2, 0], [1, 1]]
    strict = binned_mean_2d(x, y, v, (0.0, 90.0, 180.0), (6.0, 13.0, 20.0), min_count=2)
    assert np.isfinite(strict.value).sum() == 1


def test_mean_std():
    assert mean_std([0.95, 0.97]) == pytest.approx({"mean": 0.96, "std": np.std([0.95, 0.97], ddof=1), "n": 2})
    assert mean_std([0.5]) == {"mean": 0.5, "std": None, "n": 1}  # one value has no spread


@pytest.mark.parametrize("difference, stds, resolved", [
    (0.05, (0.01, 0.02), True),
    (-0.05, (0.01, 0.06), False),  # within the larger spread, whichever sign
    (0.02, (0.02,), False),  # equal to it: not beyond
    (0.5, (None, 0.01), False),  # one seed has no spread to measure a difference against
    (0.5, (None, None), False),
])
def test_a_difference_is_resolved_beyond_the_larger_spread(difference, stds, resolved):
    assert separated(difference, *stds) is resolved


def _same(a: Episodes, b: Episodes) -> bool:
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in fields(Episodes))


@pytest.mark.slow
def test_small_evaluation_reproducible_for_its_seed():
    config = make_config()
    a = evaluate(STEER, config, 24, seed=7, batch_size=12, record=True)
    b = evaluate(STEER, config, 24, seed=7, batch_size=12, record=True)
    c = evaluate(STEER, config, 24, seed=8, batch_size=12)
    assert _same(a.episodes, b.episodes)
    data_a, data_b = a.trajectories.data, b.trajectories.data
    assert all(np.array_equal(data_a[k], data_b[k], equal_nan=True) for k in data_a)
    assert not np.array_equal(a.episodes.psi_t_deg, c.episodes.psi_t_deg)
    assert a.episodes.seed.tolist() == list(range(7, 31))
    cells = run_cells(STEER, [Cell("same", config, 24, 7)], batch_size=12)
    assert _same(cells[0].episodes, a.episodes)  # the cell runner chunks the same way


def test_trajectories_and_summaries_are_consistent():
    config = make_config(target_distance=80.0)  # short flights: some reach the target
    ev = evaluate(STEER, config, 30, seed=0, record=True)
    ep = ev.episodes
    assert set(ep.outcome) <= {"success", "crash", "timeout"} and (ep.outcome != "").all()
    lengths = np.diff(ev.trajectories.offsets)
    assert lengths.tolist() == (ep.decisions + 1).tolist()
    for i in range(len(ep)):
        f = ev.flight(i)
        assert np.isnan(f["bank"][-1]) and np.isfinite(f["bank"][:-1]).all()
        assert f["time"][0] == 0 and f["time"][-1] == pytest.approx(ep.duration[i], rel=1e-5)
        assert f["distance"][-1] == pytest.approx(ep.final_distance[i], rel=1e-4)
        if ep.outcome[i] == "success":
            assert ep.final_distance[i] <= config.target_radius + 1e-6
        if ep.outcome[i] == "crash" and ep.crash_reason[i] == "altitude below z_min":
            assert f["z"][-1] < config.z_min
    summary = outcome_summary(ep)
    assert sum(summary[o]["count"] for o in ("success", "crash", "timeout")) == 30
    assert 0 < summary["success"]["count"] < 30
    bins = outcomes_by_bin(ep, "psi_t_deg", (0.0, 90.0, 180.0))
    assert bins["success"].trials.sum() == 30
    maps = outcome_maps(ep, "psi_t_deg", "w_ref", (0.0, 90.0, 180.0), (6.0, 13.0, 20.0))
    total = sum(np.nan_to_num(maps[o].value) * maps[o].count for o in ("success", "crash", "timeout"))
    assert total.sum() == pytest.approx(30)


def test_reset_options_pin_every_slot():
    config = make_config()
    ev = evaluate(STEER, config, 6, seed=0, reset_options={"target_distance": 300.0})
    assert np.allclose(ev.episodes.target_distance, 300.0)


def _export(path, scales=None, config=None, drop_scaling=False):
    config = config or make_config()
    observation = observation_spec(config).to_dict()
    if scales is not None:
        observation["scales"] = scales
    if drop_scaling:  # a file written before the scaling was stored: the reference scaling
        del observation["scaling"]
    meta = {"algorithm": "hand-written", "observation_set": "E1", "observation": observation, "reward": "rwd1",
            "env_config": config.to_dict()}
    return export_policy(SteerToTarget(), path, meta)


def test_policy_file_matches_callable_and_scaling_is_checked(tmp_path):
    handle = resolve_policy(str(_export(tmp_path / "steer.pt")))
    config = evaluation_config(handle)
    a = evaluate(handle.act, config, 8, seed=1)
    b = evaluate(STEER, config, 8, seed=1)
    assert _same(a.episodes, b.episodes)
    bad = resolve_policy(str(_export(tmp_path / "bad.pt", scales=[1.0] * 8)))
    with pytest.raises(ValueError, match="differs in: scales"):
        evaluation_config(bad)
    assert isinstance(resolve_policy(STEER), PolicyHandle) and resolve_policy(STEER).metadata is None


def test_evaluation_follows_the_scaling_stored_in_the_policy_file(tmp_path):
    magnitude = resolve_policy(str(_export(tmp_path / "m.pt", config=make_config(obs_scaling="magnitude"))))
    assert evaluation_config(magnitude).obs_scaling == "magnitude"
    assert evaluation_config(magnitude, target_distance=800.0).obs_scaling == "magnitude"
    old = resolve_policy(str(_export(tmp_path / "old.pt", drop_scaling=True)))
    assert evaluation_config(old).obs_scaling == "reference"
    with pytest.raises(ValueError, match="differs in: scaling"):  # asking for another scaling is refused
        evaluation_config(magnitude, obs_scaling="reference")


@pytest.mark.slow
def test_ray_workers_give_the_same_results(tmp_path):
    path = str(_export(tmp_path / "steer.pt"))
    cells = [Cell(f"cell {s}", make_config(), 12, s, key=(s,)) for s in (0, 100)]
    local = run_cells(path, cells, workers=1, batch_size=6)
    remote = run_cells(path, cells, workers=2, batch_size=6)
    assert all(_same(a.episodes, b.episodes) for a, b in zip(local, remote))
    assert [r.cell.key for r in remote] == [(0,), (100,)]


@pytest.mark.slow
def test_sigterm_ends_the_evaluation_and_its_local_ray(tmp_path):
    """SIGTERM while the cells fly on 2 Ray workers: exit 130 with one line, no report, and
    nothing of the command's Ray left (no process, no session folder)."""
    import subprocess
    import sys

    out = tmp_path / "report"
    proc = subprocess.Popen([sys.executable, "-m", "ds_mission.evaluate", "--policy", "default", "--suite", "test",
                             "--episodes", "100000", "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)

    def working() -> None:
        while "== suite test ==" not in (line := proc.stdout.readline()):  # printed once Ray is up
            assert line, proc.communicate()

    ray_dir = sigterm_when_working(proc, working)
    assert not (out / "report.json").exists()
    assert_ray_gone(ray_dir)


def test_cli_test_suite_writes_report(tmp_path, capsys):
    path = str(_export(tmp_path / "steer.pt"))
    out = tmp_path / "report"
    assert main(["--policy", path, path, "--suite", "test", "--out", str(out), "--episodes", "16"]) == 0
    data = json.loads((out / "report.json").read_text())
    test = data["suites"]["test"]
    assert test["episodes_per_policy"] == 16 and test["success_rate"]["n"] == 2
    assert test["success_rate"]["std"] == 0.0  # the same deterministic policy twice
    direct = outcome_summary(evaluate(STEER, evaluation_config(resolve_policy(path)), 16, seed=0).episodes)
    assert test["policies"][0]["success"]["count"] == direct["success"]["count"]
    md = (out / "report.md").read_text()
    assert "97.3 %" in md and "test_outcomes_by_bin.png" in md
    assert "(+- 0.0 %; 2 policies x 16 episodes)" in md  # two policies: a spread, here none
    assert (out / "test_outcomes_by_bin.png").stat().st_size > 0
    assert "[test]" in capsys.readouterr().out  # progress lines


def test_cli_takes_run_directories_for_their_snapshots(tmp_path, capsys):
    run = tmp_path / "run"
    for step in (20, 100):  # numeric order, not text order
        _export(run / f"snapshot_{step}.pt")
    out = tmp_path / "report"
    assert main(["--policy", str(run), "--suite", "test", "--out", str(out), "--episodes", "8"]) == 0
    test = json.loads((out / "report.json").read_text())["suites"]["test"]
    assert test["success_rate"]["n"] == 2
    (tmp_path / "empty").mkdir()
    assert main(["--policy", str(tmp_path / "empty"), "--suite", "test", "--out", str(out)]) == 2
    assert "no snapshot_*.pt" in capsys.readouterr().err


def test_cell_runner_bar_over_chunks_keeps_the_progress_lines(capsys):
    lines: list[str] = []
    cells = [Cell(f"cell {s}", make_config(max_decisions=5), 4, s) for s in (0, 1)]
    run_cells(STEER, cells, batch_size=2, progress=lines.append, name="bar", bar=True)
    assert [line.split()[:3] for line in lines] == [["[bar]", "1/2", "cell"], ["[bar]", "2/2", "cell"]]
    assert "4/4" in capsys.readouterr().err  # the bar counted the four chunks on stderr
    run_cells(STEER, cells[:1], batch_size=2, progress=lines.append)  # stderr is no terminal here: no bar
    assert capsys.readouterr().err == ""


def test_policy_card_shows_robustness_and_compares_the_shipped_policies(tmp_path):
    """The card quotes the generalization checks and puts the policy beside the other cards
    next to it; ``--stages-from`` reuses an earlier card's stages."""
    from ds_policy.policy_card import main as card_main

    shipped = tmp_path / "policies"
    shipped.mkdir()
    config = make_config()
    meta = {"algorithm": "hand-written", "observation_set": "E1", "observation": observation_spec(config).to_dict(),
            "reward": "rwd1", "env_config": config.to_dict(),
            "training": {"command": "python -m ds_policy.train --config x", "steps": 100, "wall_time_s": 60.0}}
    path = export_policy(SteerToTarget(), shipped / "steer.pt", meta)
    meta_path = shipped / "steer.pt"
    report = tmp_path / "report"
    assert main(["--policy", str(path), "--suite", "test", "--out", str(report), "--episodes", "8"]) == 0
    checks = {"noise sigma = 0.1": {"trials": 500, "success_rate": 0.96, "ci_low": 0.94, "ci_high": 0.97,
                                    "crashes": 15, "timeouts": 5, "target": 0.95, "met": True},
              "moving-target cells where crashes outnumber timeouts": {"cells": [[16.0, 90.0, 7, 2]], "of": 25,
                                                                       "met": False}}
    robust = tmp_path / "robust"
    robust.mkdir()
    (robust / "report.json").write_text(json.dumps({"command": "python -m ds_mission.evaluate --suite generalization",
                                                    "suites": {"generalization": {"checks": checks, "noise": {
                                                        "x_values": [0.0, 0.1], "success_rate": [0.99, 0.96],
                                                        "trials": [500, 500]}}}}))
    other = {"algorithm": "ppo", "training_steps": 2e8, "training_wall_time_s": 600.0,
             "test": {"success": {"rate": 0.977}}, "checks": {"noise sigma = 0.1": {**checks["noise sigma = 0.1"],
                                                                                   "success_rate": 0.74}}}
    (shipped / "ppo.json").write_text(json.dumps({**other, "stages": [{"command": "stage one", "steps": 5}]}))
    (shipped / "ppo.pt").write_bytes(meta_path.read_bytes())
    out = shipped / "steer"
    assert card_main([str(path), "--report", str(report), "--robustness", str(robust), "--out", str(out)]) == 0
    md = out.with_suffix(".md").read_text()
    assert "## Robustness" in md and "| noise sigma = 0.1 | >= 95 % | 500 | 96.0 %" in md
    assert "(16 m/s, 90 deg): 7/2" in md and "**no**" in md
    assert "| `ppo.pt` | PPO | 200.0 M | 10 | 97.7 % | 74.0 % |" in md  # the comparison row
    assert "Git commit of the training code" in md
    assert json.loads(out.with_suffix(".json").read_text())["checks"] == checks
    again = shipped / "again"
    assert card_main([str(path), "--report", str(report), "--stages-from", str(shipped / "ppo.json"),
                      "--out", str(again)]) == 0
    assert "1. `stage one`" in again.with_suffix(".md").read_text()


def test_policy_card_names_the_training_aids():
    from dataclasses import asdict

    from ds_policy.config import PROFILES
    from ds_policy.policy_card import training_aids

    aids = training_aids(json.loads(json.dumps(asdict(PROFILES["fast"].env))))
    assert len(aids) == 4 and "10% of the static targets at d_t ~ U[300.0, 900.0] m" in aids
    assert aids[-1].startswith("20% of the targets moving") and aids[-1].endswith("from 50% of the run on")
    assert training_aids(json.loads(json.dumps(asdict(PROFILES["paper"].env)))) == []
