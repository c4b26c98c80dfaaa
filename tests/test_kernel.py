"""The compiled physics kernel (ds_sim.kernel) against the numpy path it accelerates."""

import numpy as np
import pytest

from ds_sim.batch import SoaringBatch
from ds_sim.config import make_config

N = 256


def seeded_batch(compiled: bool) -> SoaringBatch:
    batch = SoaringBatch(make_config(), N, compiled=compiled)
    batch.seed(list(range(N)))
    batch.reset_slots(np.arange(N))
    # slot 0 starts 30 m from its target (a success), the rest fly random held actions (crashes)
    batch.reset_slots(np.array([0]), {"state": {"x": 0.0, "y": 0.0, "psi": 0.0}, "target": {"x": 30.0, "y": 0.0}})
    return batch


def test_compiled_and_numpy_paths_fly_the_same_episodes():
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, (N, 2))
    actions[0] = (0.0, 0.0)
    compiled, reference = seeded_batch(True), seeded_batch(False)
    assert compiled.compiled and not reference.compiled
    outcomes = {"compiled": [], "numpy": []}
    for _ in range(40):
        got, want = compiled.step(actions), reference.step(actions)
        np.testing.assert_allclose(compiled.episodes.state, reference.episodes.state, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(compiled.episodes.time, reference.episodes.time, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got["info"]["outcome"], want["info"]["outcome"])
        np.testing.assert_array_equal(got["info"]["crash_reason"], want["info"]["crash_reason"])
        np.testing.assert_allclose(got["reward"], want["reward"], rtol=1e-9, atol=1e-9)
        outcomes["compiled"] += list(got["info"]["outcome"][got["info"]["outcome"] != ""])
        outcomes["numpy"] += list(want["info"]["outcome"][want["info"]["outcome"] != ""])
    # the flights covered every way of ending inside a decision
    assert "success" in outcomes["compiled"] and "crash" in outcomes["compiled"]


def test_one_physics_step_at_a_time_equals_a_whole_decision():
    """The ROS simulator node steps physics one t_sim at a time; env.step runs k at once."""
    actions = np.random.default_rng(4).uniform(-1.0, 1.0, (N, 2))
    whole, stepped = seeded_batch(True), seeded_batch(True)
    for _ in range(25):
        whole.step(actions)
        stepped.set_controls(actions)
        stepped.begin_decision()
        for _ in range(stepped.glider.steps_per_decision):
            stepped.physics_step()
        stepped.finish_decision()
        np.testing.assert_array_equal(whole.episodes.state, stepped.episodes.state)
        np.testing.assert_array_equal(whole.episodes.time, stepped.episodes.time)


def test_physics_step_reports_the_episodes_that_ended_there():
    batch = seeded_batch(True)
    batch.set_controls(np.tile([0.0, -1.0], (N, 1)))  # C_L = -0.2: every bird dives
    batch.begin_decision()
    ended = np.zeros(N, dtype=bool)
    for _ in range(400):
        hit = batch.physics_step()
        assert not (hit & ended).any()
        ended |= hit
    assert ended.all()
    assert (batch.finish_decision()["info"]["outcome"] != "").all()


def test_kernel_only_integrates_the_logistic_layer():
    with pytest.raises(ValueError, match="logistic layer only"):
        SoaringBatch(make_config(wind="log"), 4, compiled=True)
    assert not SoaringBatch(make_config(wind="log"), 4).compiled


def test_kernel_classifies_an_end_as_classify_end_does():
    """ds_sim.kernel mirrors ds_sim.outcomes.classify_end: after a step of dt = 0 (finite states
    stay put; NaN spreads through 0 * NaN) the kernel's codes and reasons equal the function's on
    the kernel's states, which hit every rule, alone and together (success over crash,
    non-finite over altitude over airspeed over steep)."""
    from ds_sim.kernel import advance_logistic
    from ds_sim.outcomes import classify_end, end_conditions

    cfg = make_config()
    radius2, theta_limit = cfg.target_radius**2, np.radians(cfg.theta_limit_deg)
    rng = np.random.default_rng(0)
    n = 4000
    state = np.stack([rng.uniform(0.0, 20.0, n), rng.uniform(-1.6, 1.6, n), rng.uniform(-3, 3, n),
                      rng.uniform(-60, 60, n), rng.uniform(-60, 60, n), rng.uniform(-0.5, 3.0, n)])
    state[rng.integers(0, 6, 200), rng.integers(0, n, 200)] = np.nan
    state[5, :50] = np.inf
    state[3, 50:60] = np.nan  # a non-finite x alone: not a crash for either (unreachable in flight)
    target = np.zeros((2, n))
    code, reason = np.zeros(n, np.int8), np.zeros(n, np.int8)
    trig = np.stack([np.cos(state[1]), np.sin(state[1]), np.cos(state[2]), np.sin(state[2])])
    ones, zeros = np.ones(n), np.zeros(n)
    with np.errstate(all="ignore"):
        advance_logistic(state, np.zeros(n), code, reason, trig, zeros, zeros, zeros, ones * 10.0, ones,
                         ones * 4.0, ones, zeros, target, np.zeros((2, n)), 9.81, 0.0, 1, cfg.z_min, cfg.u_min,
                         theta_limit, radius2)
    want_code, want_reason = classify_end(*end_conditions(state, target[0], target[1], radius2, cfg.z_min,
                                                          cfg.u_min, theta_limit))
    np.testing.assert_array_equal(code, want_code)
    np.testing.assert_array_equal(reason, want_reason)
    assert len(set(want_reason.tolist())) == 5 and len(set(want_code.tolist())) == 3  # every rule was hit
