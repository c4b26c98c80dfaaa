"""Optimal control (ds_mission.analysis.optimal_control): the collocation model is ds_sim's, a
solved cycle flies in ds_sim, the minimum wind behaves, bad input is refused. Coarse meshes
keep the file fast (well under a minute on one core)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ds_mission.analysis.optimal_control.cli import run
from ds_mission.analysis.optimal_control.config import SolverSettings
from ds_mission.analysis.optimal_control.cycles import (
    WindCase,
    check_psi_t,
    fly_open_loop,
    solve_cycle,
    solve_min_wind,
    solve_request,
)
from ds_mission.analysis.optimal_control.problem import dynamics_function
from ds_sim.config import EnvConfig
from ds_sim.dynamics import AeroControls, load_factor, state_derivative
from ds_sim.wind import LogisticShear, WindParams

CONFIG = EnvConfig()
COARSE = SolverSettings(intervals=30)
# One period of ds_sim's Euler flight of the cycle's held controls returns to the start within:
CLOSURE = {"u": 0.5, "theta": 0.03, "psi": 0.05, "z": 0.5}  # m/s, rad, rad, m


@pytest.fixture(scope="module")
def crosswind_cycle():
    cycle = solve_cycle(WindCase(10.0, 0.8, 4.0), 90.0, COARSE)
    assert cycle.ok, cycle.solver_status
    return cycle


def test_collocation_dynamics_are_ds_sim_derivatives():
    rng = np.random.default_rng(3)
    n = 64
    state = np.stack([rng.uniform(5, 40, n), rng.uniform(-1, 1, n), rng.uniform(-4, 4, n),
                      rng.uniform(-200, 200, n), rng.uniform(-200, 200, n), rng.uniform(0.5, 12, n)])
    bank, cl = rng.uniform(-1.4, 1.4, n), rng.uniform(-0.2, 1.5, n)
    wind = np.stack([rng.uniform(0, 20, n), rng.uniform(0.3, 1.5, n), rng.uniform(1, 7, n), rng.uniform(-3, 3, n)])
    params = WindParams(*wind)
    expected = state_derivative(state, AeroControls.from_controls(bank, cl, CONFIG.glider),
                                LogisticShear().sample(params, *state[3:]), CONFIG.glider.gravity)
    f = dynamics_function(CONFIG)
    got = np.asarray(f.map(n)(state, np.stack([bank, cl]), wind))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_cycle_flown_in_ds_sim_closes_within_limits(crosswind_cycle):
    c = crosswind_cycle
    assert c.period_s > 0 and c.travel_speed > 0
    times, states = fly_open_loop(c, CONFIG)
    assert times[-1] == pytest.approx(c.period_s)
    error = states[:, -1] - c.state[:, 0]
    for i, name in ((0, "u"), (1, "theta"), (2, "psi"), (5, "z")):
        assert abs(error[i]) <= CLOSURE[name], (name, error[i])
    n_int = c.interval_lift.size
    held_cl = c.interval_lift[np.minimum((times / c.period_s * n_int).astype(int), n_int - 1)]
    assert load_factor(states, held_cl, CONFIG.glider).max() <= CONFIG.weights.load_limit
    assert states[5].min() >= CONFIG.z_min
    # the collocation's own samples obey the same limits and are a closed orbit
    assert load_factor(c.state, c.lift_coefficient, CONFIG.glider).max() <= CONFIG.weights.load_limit
    assert c.state[5].min() >= CONFIG.z_min
    np.testing.assert_allclose(c.state[[0, 1, 2, 5], -1], c.state[[0, 1, 2, 5], 0], atol=1e-6)


def test_cycle_json_has_the_documented_form(crosswind_cycle, tmp_path):
    data = crosswind_cycle.to_json()
    assert data["status"] == "optimal"
    assert len(data["t"]) >= 200 and data["t"][0] == 0 and data["t"][-1] == pytest.approx(data["period_s"])
    assert set(data["state"]) == {"u", "theta", "psi", "x", "y", "z"}
    assert all(len(v) == len(data["t"]) for v in data["state"].values())
    assert set(data["controls"]) == {"bank_rad", "lift_coefficient"}
    heading = math.radians(data["psi_w_deg"] + data["psi_t_deg"])
    shift = (data["state"]["x"][-1] * math.cos(heading) + data["state"]["y"][-1] * math.sin(heading))
    assert data["travel_speed"] == pytest.approx(shift / data["period_s"])
    json.dumps(data, allow_nan=False)


@pytest.mark.slow
def test_min_wind_grows_with_delta_and_below_it_is_infeasible():
    thin = solve_min_wind(0.4, 4.0, COARSE, turns=(0,))
    thick = solve_min_wind(1.2, 4.0, COARSE, turns=(0,), warm=thin)
    assert thin.status == thick.status == "optimal"
    assert 0 < thin.w_ref_min < thick.w_ref_min
    below = solve_request(WindCase(0.6 * thin.w_ref_min, 0.4, 4.0), 90.0, COARSE)
    assert below.status == "infeasible"
    assert below.t.size == 0 and below.to_json()["state"] == {}


@pytest.mark.parametrize("wind, psi_t, message", [
    (WindCase(-1.0, 0.8, 4.0), 90.0, "w_ref"),
    (WindCase(10.0, 0.0, 4.0), 90.0, "delta"),
    (WindCase(10.0, -0.5, 4.0), 90.0, "delta"),
    (WindCase(10.0, 0.8, 4.0), math.nan, "psi_t"),
    (WindCase(10.0, 0.8, 4.0), math.inf, "psi_t"),
])
def test_bad_input_is_a_clear_value_error(wind, psi_t, message):
    with pytest.raises(ValueError, match=message):
        wind.validate()
        check_psi_t(psi_t)
    with pytest.raises(ValueError, match=message):
        solve_cycle(wind, psi_t, COARSE)


@pytest.mark.parametrize("argv", [
    ["cycle", "--w-ref", "-3", "--delta", "0.8", "--z0", "4", "--psi-t", "90"],
    ["cycle", "--w-ref", "10", "--delta", "0", "--z0", "4", "--psi-t", "90"],
    ["cycle", "--w-ref", "10", "--delta", "0.8", "--z0", "4", "--psi-t", "nan"],
    ["min-wind", "--delta", "-1", "--z0", "4"],
])
def test_cli_bad_input_exits_2_with_one_line(argv, tmp_path, capsys):
    assert run([*argv, "--json", str(tmp_path / "out.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("python -m ds_mission.optimal_control: ") and "\n" not in err
    assert not (tmp_path / "out.json").exists()


@pytest.mark.slow
def test_command_module_exit_status_and_layering():
    """``python -m ds_mission.optimal_control`` exits 2 on bad input; the package imports no
    ROS module."""
    bad = subprocess.run([sys.executable, "-m", "ds_mission.optimal_control", "min-wind", "--delta", "0", "--z0", "4",
                          "--json", "/dev/null"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
    code = ("import sys, ds_mission.optimal_control, ds_mission.analysis.optimal_control.sweeps, "
            "ds_mission.analysis.optimal_control.figures, ds_mission.analysis.optimal_control.tracker, "
            "ds_mission.analysis.optimal_control.results; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'ds_msgs_py') "
            "or (m.startswith('ds_') and m.endswith('_node'))]; "
            "print(bad); sys.exit(bool(bad))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
def test_cycle_tracker_flies_a_mission_through_the_evaluation_path():
    """``--policy cycle-tracker`` resolves to the privileged planner, and it flies a mission of
    the test distribution (seed 10: psi_t 24 deg, w_ref 19.4 m/s) to the target; a second
    batch flies it again exactly (plans live for one batch, so results do not depend on what a
    worker flew before)."""
    from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
    from ds_mission.analysis.optimal_control.tracker import CYCLE_TRACKER
    from ds_sim.rollout import run_batch

    handle = resolve_policy("cycle-tracker")
    assert handle.spec is CYCLE_TRACKER  # what a Ray worker resolves it from (it registers there on unpickling)
    assert handle.act.privileged and handle.metadata is None and handle.observation_set == "E1"
    evaluation = run_batch(handle.act, evaluation_config(handle), [10], record=True)
    assert evaluation.episodes.outcome.tolist() == ["success"]
    flight = evaluation.flight(0)
    assert flight["z"].min() >= CONFIG.z_min
    again = run_batch(handle.act, evaluation_config(handle), [10], record=True).flight(0)
    for name in ("u", "z", "bank", "lift_coefficient"):
        np.testing.assert_array_equal(again[name], flight[name])


@pytest.mark.slow
def test_failure_feasibility_flies_the_planner_on_exactly_the_failed_missions(tmp_path):
    """scripts/failure_feasibility.py: a stand-in that fails every mission hands all of them to
    the planner, the table holds one row per mission with every controller's outcome; a policy
    file that cannot be loaded exits 2 with one line."""
    from ds_policy.stand_in import export_stand_in

    policy = export_stand_in(tmp_path / "glide.pt")
    cmd = [sys.executable, "scripts/failure_feasibility.py", "--policy", str(policy), "--episodes", "2",
           "--seed", "5", "--out", str(tmp_path / "out")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "out" / "failures.json").read_text())
    assert report["summary"]["failed_missions"] == 2 and [r["seed"] for r in report["missions"]] == [5, 6]
    assert all(r[str(policy)] != "success" and r["cycle-tracker"] in ("success", "crash", "timeout")
               for r in report["missions"])
    assert "| 5 |" in (tmp_path / "out" / "failures.md").read_text()
    bad = subprocess.run([*cmd[:3], str(tmp_path / "missing.pt"), *cmd[4:]], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "missing.pt" in bad.stderr


# --- the planner comparison: per-cell cache, one column per policy; Fig. 1E's picture ---


@pytest.fixture(scope="module")
def comparison_cells():
    """The comparison's cells for the shipped default (``magnitude`` scaling) and ppo.pt
    (``reference``), small counts."""
    from ds_mission.analysis.optimal_control.compare import ComparisonSettings, cells, reduced_grid

    settings = ComparisonSettings(policies=("default", "ppo"), test_episodes=3, grid=reduced_grid(2, 2))
    return settings, {p: cells(p, settings) for p in settings.policies}


def _planner_key(cell, batch_size=10, digest="d0"):
    from ds_mission.analysis.optimal_control.planner_cache import definition, key_of, planner_cell

    return key_of(definition(planner_cell(cell), batch_size, digest))


def test_planner_cache_key_changes_with_the_cell_definition_only(comparison_cells):
    from dataclasses import replace

    from ds_sim.config import make_config

    _, by_policy = comparison_cells
    cell = by_policy["default"]["test"][0]
    key = _planner_key(cell)
    assert _planner_key(replace(cell, label="renamed", key=("x",))) == key  # presentation only
    assert _planner_key(by_policy["default"]["test"][0]) == key
    changed = [replace(cell, config=make_config(cell.config, w_ref_range=(6.0, 12.0))), replace(cell, seed=1),
               replace(cell, episodes=4), replace(cell, reset_options={"target_distance": 300.0})]
    assert len({key, *map(_planner_key, changed)}) == 1 + len(changed)
    assert _planner_key(cell, batch_size=5) != key and _planner_key(cell, digest="d1") != key


def test_planner_cells_are_shared_by_policies_except_where_the_noise_draws_in_their_scaling(comparison_cells):
    _, by_policy = comparison_cells
    assert by_policy["default"]["noise"][0].config.obs_scaling == "magnitude"
    assert by_policy["ppo"]["noise"][0].config.obs_scaling == "reference"
    for suite, group in by_policy["default"].items():
        for mine, theirs in zip(group, by_policy["ppo"][suite], strict=True):
            same = _planner_key(mine) == _planner_key(theirs)
            assert same == (suite != "noise"), (suite, mine.label)


def test_planner_source_files_are_the_planner_and_the_simulator_it_flies():
    from ds_mission.analysis.optimal_control.planner_cache import REPO, source_digest, source_files

    files = {str(p.relative_to(REPO)) for p in source_files()}
    assert {"ds_mission/analysis/optimal_control/tracker.py", "ds_mission/analysis/optimal_control/cycles.py",
            "ds_sim/dynamics.py", "ds_sim/rollout.py", "ds_sim/wind.py"} <= files
    # the table, figures and command line can change without re-flying the planner
    assert not files & {f"ds_mission/analysis/optimal_control/{m}.py" for m in ("compare", "summary", "figures", "cli")}
    assert len(source_digest()) == 64 and source_digest() == source_digest()


def test_planner_cache_stores_finds_and_marks_stale_rows(tmp_path, comparison_cells):
    from ds_mission.analysis.optimal_control.planner_cache import PlannerCache, definition, planner_cell

    _, by_policy = comparison_cells
    cell = planner_cell(by_policy["default"]["moving_target"][0])
    now, before = definition(cell, 10, "new"), definition(cell, 10, "old")
    cache = PlannerCache.load(tmp_path / "planner_cache.json")
    assert cache.find(now) is None
    cache.put(before, {"success": {"rate": 0.5}}, {"commit": "abc", "date": "2026-12-16 07:00 UTC"})
    again = PlannerCache.load(tmp_path / "planner_cache.json")  # written at once
    assert again.find(before).row == {"success": {"rate": 0.5}} and not again.find(before).stale
    assert again.find(now) is None
    hit = again.find(now, stale_ok=True)
    assert hit.stale and hit.flown["commit"] == "abc"
    assert again.find(definition(cell, 5, "old"), stale_ok=True) is None  # another batch size is another cell


@pytest.mark.parametrize("content", ["not json", '{"format_version": 99, "entries": {}}', "[]"])
def test_compare_refuses_an_unreadable_planner_cache_with_exit_2(tmp_path, capsys, content):
    (tmp_path / "planner_cache.json").write_text(content)
    assert run(["compare", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "planner_cache.json" in err and "\n" not in err
    assert (tmp_path / "planner_cache.json").read_text() == content


def test_compare_refuses_an_unknown_policy_with_exit_2(tmp_path, capsys):
    assert run(["compare", "--out", str(tmp_path), "--policy", "default", "--policy", "no-such-policy"]) == 2
    assert "no-such-policy" in capsys.readouterr().err


def test_policies_are_named_by_their_file_and_paper_joins_when_shipped(tmp_path, monkeypatch):
    from ds_mission.analysis.optimal_control import compare
    from ds_policy.policy_file import default_policy_path

    assert compare.policy_label("default") == f"{default_policy_path().name} (default)"
    assert compare.policy_label("ppo") == "ppo.pt"
    monkeypatch.setattr(compare, "POLICY_DIR", tmp_path)
    assert compare.default_policies() == ("default",)
    (tmp_path / "paper.pt").write_bytes(b"")
    assert compare.default_policies() == ("default", "paper")


def _fake_row(count, trials):
    from ds_mission.analysis.statistics import rate_summary

    return {"success": rate_summary(np.arange(trials) < count), "wall_time_s": 1.0}


def test_two_policies_give_two_columns_and_noise_rows_per_scaling(tmp_path, comparison_cells):
    """The table and the chart from rows of the form the flights give (counts made up here):
    one column per policy named by its file; a noise cell, whose planner row differs between
    the two scalings, is one line per scaling."""
    from ds_mission.analysis.optimal_control.compare import display_rows, table
    from ds_mission.analysis.optimal_control.figures import comparison_chart
    from ds_mission.analysis.optimal_control.summary import write_summary

    settings, by_policy = comparison_cells
    rl = {p: [_fake_row(1, c.episodes) for g in by_policy[p].values() for c in g] for p in settings.policies}
    planner = {}
    for p in settings.policies:
        for g in by_policy[p].values():
            for c in g:
                planner[_planner_key(c, digest="d0")] = {**_fake_row(c.episodes, c.episodes), "reused": True,
                                                          "stale": False, "flown": {"commit": "abc", "date": "d"}}
    data = table(settings, by_policy, rl, planner, "d0")
    assert [p["label"] for p in data["policies"]] == ["fast.pt (default)", "ppo.pt"]
    lines = display_rows(data)
    noise = [r["label"] for r in lines if r["suite"] == "noise"]
    assert noise == ["noise sigma=0.05 (magnitude scaling)", "noise sigma=0.05 (reference scaling)",
                     "noise sigma=0.1 (magnitude scaling)", "noise sigma=0.1 (reference scaling)"]
    assert all(len(r["policies"]) == 2 for r in lines if r["suite"] != "noise")
    data.update(command="python -m ds_mission.optimal_control compare ...", wall_time_s=60.0)
    (tmp_path / "comparison.json").write_text(json.dumps(data))
    text = write_summary(tmp_path).read_text()
    header = next(line for line in text.splitlines() if line.startswith("| suite | cell |"))
    assert "| fast.pt (default) | ppo.pt | planner (cycle-tracker) |" in header and "default)" not in header[:20]
    assert "(other scaling)" in text and "cache: abc" in text
    assert comparison_chart(data, tmp_path / "comparison.png").stat().st_size > 0
    # a planner row never flown (compare --no-planner-flights) is said so, in the table and the list
    missing = _planner_key(by_policy["default"]["noise"][0], digest="d0")
    data = {**table(settings, by_policy, rl, {k: v for k, v in planner.items() if k != missing}, "d0"),
            "command": "c", "wall_time_s": 1.0}
    assert data["suites"]["noise"][0]["policies"]["fast.pt (default)"]["verdict"] == "not flown"
    (tmp_path / "comparison.json").write_text(json.dumps(data))
    text = write_summary(tmp_path).read_text()
    assert "| noise | noise sigma=0.05 (magnitude scaling) | " in text and "| not flown | not flown |" in text
    assert comparison_chart(data, tmp_path / "comparison.png").stat().st_size > 0


def test_min_wind_range_figure_draws_the_study_range_box(tmp_path):
    import matplotlib.pyplot as plt

    from ds_mission.analysis.optimal_control.figures import range_box
    from ds_mission.analysis.optimal_control.results import RANGE_FIGURE, min_wind_range_figure

    fig, ax = plt.subplots()
    patch = range_box(ax, CONFIG.scenario.w_ref_range, CONFIG.scenario.delta_range)
    assert patch in ax.patches
    assert (patch.get_x(), patch.get_y()) == (6.0, 0.55)
    assert patch.get_width() == pytest.approx(14.0) and patch.get_height() == pytest.approx(0.62)
    plt.close(fig)
    curve = [{"delta": 0.4, "w_ref_min": 2.6, "status": "optimal"}, {"delta": 1.2, "w_ref_min": 3.2, "status": "optimal"},
             {"delta": 0.1, "w_ref_min": None, "status": "failed"}]
    path = min_wind_range_figure({"curve": curve, "thin_shear_theory": 0.96}, tmp_path)
    assert path == tmp_path / RANGE_FIGURE and path.stat().st_size > 0
    assert run(["min-wind-range", "--out", str(tmp_path / "empty")]) == 2


def test_summary_sets_a_stale_row_beside_the_same_cell_flown_today(tmp_path):
    from dataclasses import replace

    from ds_mission.analysis.optimal_control.planner_cache import PlannerCache, definition, planner_cell
    from ds_mission.analysis.optimal_control.summary import _stale_checks
    from ds_mission.analysis.parallel import Cell

    cell = planner_cell(Cell("test distribution", CONFIG, 4, 0))
    cache = PlannerCache.load(tmp_path / "planner_cache.json")
    for digest, commit, count in (("old", "aaa", 3), ("new", "bbb", 4)):
        row = {"label": cell.label, "success": {"count": count, "trials": 4}, "mean_success_time_s": 30.0}
        cache.put(definition(cell, 10, digest), row, {"commit": commit, "date": "d"})
    cache.put(definition(replace(cell, seed=1), 10, "old"), {"label": "other"}, {"commit": "ccc", "date": "d"})
    assert _stale_checks(tmp_path, "new") == [
        "- test distribution: today's sources (bbb) 4/4, mean success time 30.000 s; "
        "stale entry (aaa) 3/4, mean success time 30.000 s"]
    assert _stale_checks(tmp_path, "newer") == []


def test_reused_solves_keep_the_committed_cycles_and_fly_the_policy_side_again(tmp_path):
    """``results --reuse-solves``: the committed solves (envelopes, minimum-wind curve,
    eta-epsilon cycles) come back unchanged with the command that solved them; the policy's
    side is flown and drawn again, and the summary names the policy and both commands."""
    from pathlib import Path

    from ds_mission.analysis.optimal_control.results import BoundarySettings, add_policy_side, reused_solves
    from ds_mission.analysis.optimal_control.summary import write_summary

    committed = json.loads((Path(__file__).parents[1] / "docs/results/optimal_control/results.json").read_text())
    solved = reused_solves(committed)
    assert solved["envelopes"] == committed["envelopes"] and solved["eta_epsilon"] == committed["eta_epsilon"]
    assert solved["min_wind"]["curve"] == committed["min_wind"]["curve"]
    assert solved["solves_command"].startswith("python -m ds_mission.optimal_control results")
    report = {"policy": "default", "suites": {"generalization": {}}}
    data = add_policy_side(solved, tmp_path, lambda message: None, "default", report,
                           boundary_cells=BoundarySettings(w_refs=(8.0,), deltas=(0.8,), episodes=2))
    assert data["policy_report_label"] == "fast.pt (default)"
    assert data["min_wind"]["policy_boundary_map"]["policy"] == "fast.pt (default)"
    assert len(data["min_wind"]["policy_boundary_map"]["success_rate"]) == 1
    for figure in ("envelope.png", "min_wind.png", "min_wind_range.png", "eta_epsilon.png"):
        assert (tmp_path / figure).stat().st_size > 0
    (tmp_path / "results.json").write_text(json.dumps({**data, "command": "the reuse command",
                                                       "policy_report": "report.json"}))
    text = write_summary(tmp_path).read_text()
    assert f"solved by `{solved['solves_command']}`" in text and "by `the reuse command`" in text
    assert "RL policy fast.pt (default) mean ground speed" in text
    with pytest.raises(ValueError, match="other solver settings"):
        reused_solves({**committed, "solver_settings": {**committed["solver_settings"], "intervals": 12}})
    with pytest.raises(ValueError, match="no envelopes"):
        reused_solves({k: v for k, v in committed.items() if k != "envelopes"})
