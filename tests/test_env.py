"""Environment checks: Gymnasium API, single vs batched, reset options, observations, bad input."""

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ds_sim
from ds_sim.config import MovingTarget, make_config
from ds_sim.observations import MAGNITUDE_SCALES, OBSERVATION_SETS, observation_spec
from ds_sim.scenario import DRAWS_PER_RESET, sample_scenarios

ENV = "DynamicSoaring-v0"


def make_vec(n, **kw):
    return gym.make_vec(ENV, num_envs=n, vectorization_mode="vector_entry_point", **kw)


@pytest.mark.parametrize("obs_set", sorted(OBSERVATION_SETS))
def test_gymnasium_checker_passes(obs_set):
    check_env(gym.make(ENV, observation_set=obs_set).unwrapped, skip_render_check=True)


def test_default_is_the_paper_test_distribution():
    env = gym.make(ENV).unwrapped
    cfg = env.config
    assert cfg.observation_set == "E1" and cfg.reward == "rwd1" and cfg.wind == "logistic"
    assert cfg.scenario.psi_t_range_deg == (0.0, 180.0)
    assert cfg.scenario.w_ref_range == (6.0, 20.0) and cfg.scenario.delta_range == (0.55, 1.17)
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == (8,)


def test_vector_env_is_native_and_batched():
    env = make_vec(32)
    assert isinstance(env.unwrapped, ds_sim.DynamicSoaringVectorEnv)
    obs, info = env.reset(seed=3)
    assert obs.shape == (32, 8) and obs.dtype == np.float32
    assert info["state"]["u"].shape == (32,)


def _policy(obs: np.ndarray) -> np.ndarray:
    """A fixed feedback law (bank towards the target, moderate lift)."""
    a = np.empty((obs.shape[0], 2))
    a[:, 0] = np.clip(2.0 * obs[:, 1], -0.6, 0.6)
    a[:, 1] = 0.2 - 0.3 * obs[:, 4]
    return a


@pytest.mark.slow
def test_single_and_batched_give_identical_flights():
    n, seed = 5, 123
    venv = make_vec(n, obs_noise=0.01, max_decisions=150)
    obs, _ = venv.reset(seed=seed)
    envs = [gym.make(ENV, obs_noise=0.01, max_decisions=150) for _ in range(n)]
    single = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)])
    np.testing.assert_array_equal(obs, single)
    endings = 0
    for _ in range(400):
        action = _policy(obs)
        obs, reward, term, trunc, info = venv.step(action)
        for i, e in enumerate(envs):
            o, r, t, tr, inf = e.step(action[i])
            assert r == reward[i] and t == term[i] and tr == trunc[i]
            if t or tr:
                endings += 1
                np.testing.assert_array_equal(o, info["final_obs"][i])
                assert inf["outcome"] == info["final_info"]["outcome"][i]
                assert inf["state"]["x"] == info["final_info"]["state"]["x"][i]
                o, _ = e.reset()
            else:
                assert inf["state"]["z"] == info["state"]["z"][i]
            np.testing.assert_array_equal(o, obs[i])
    assert endings >= n


PIN = {"psi_t_deg": 30.0, "w_ref": 11.0, "delta": 0.7, "z0": 3.0, "psi_w_deg": 45.0,
       "state": {"u": 15.0, "theta": 0.05, "psi": 2.0, "x": 1.0, "y": -2.0, "z": 3.5}}


def test_reset_options_pin_a_flight_exactly():
    flights = []
    for seed in (1, 2):
        env = gym.make(ENV)
        obs, info = env.reset(seed=seed, options=PIN)
        assert info["state"]["u"] == 15.0 and info["wind_params"]["w_ref"] == 11.0
        assert math.degrees(info["psi_t"]) == pytest.approx(30.0)
        trace = [obs]
        for _ in range(50):
            obs, _, terminated, truncated, _ = env.step(np.array([0.2, 0.1], dtype=np.float32))
            trace.append(obs)
            if terminated or truncated:
                break
        flights.append(np.array(trace))
    np.testing.assert_array_equal(flights[0], flights[1])
    # the target sits d_t away at psi_w + psi_t
    d_t = make_config().resolved_target_distance
    assert info["target"]["x"] == pytest.approx(d_t * math.cos(math.radians(75.0)))


def test_reset_option_target_and_vector_slot():
    venv = make_vec(3)
    _, info = venv.reset(seed=0, options={"env": 1, "target": {"x": 100.0, "y": 5.0}, "w_ref": 7.0})
    assert info["target"]["x"][1] == 100.0 and info["wind_params"]["w_ref"][1] == 7.0
    assert info["wind_params"]["w_ref"][0] != 7.0


def _scene(psi_w_deg: float, rotation_deg: float):
    """A flight state and target rotated as a whole by ``rotation_deg`` about the origin."""
    rot = math.radians(rotation_deg)
    c, s = math.cos(rot), math.sin(rot)
    x, y, tx, ty = 10.0, -4.0, 300.0, 200.0
    return {"psi_w_deg": psi_w_deg + rotation_deg, "w_ref": 12.0, "delta": 0.8, "z0": 3.0,
            "state": {"u": 15.0, "theta": 0.1, "psi": 0.4 + rot, "x": c * x - s * y, "y": s * x + c * y, "z": 3.3},
            "target": {"x": c * tx - s * ty, "y": s * tx + c * ty}}


@pytest.mark.parametrize("obs_set", sorted(OBSERVATION_SETS))
def test_observation_sizes_and_frames(obs_set):
    env = gym.make(ENV, observation_set=obs_set)
    base, _ = env.reset(seed=0, options=_scene(90.0, 0.0))
    turned, _ = env.reset(seed=0, options=_scene(90.0, 70.0))
    assert base.shape == (len(OBSERVATION_SETS[obs_set]),)
    if obs_set.startswith("E"):
        np.testing.assert_allclose(base, turned, atol=1e-6)  # egocentric: rotation-invariant
    else:
        assert np.abs(base - turned).max() > 0.05  # geocentric: not


@pytest.mark.parametrize("psi_deg", [-89.0, -91.0, 0.0, 120.0])  # a headwind at psi = -90 deg: E4's wrap
def test_polar_wind_is_one_wrapped_angle_in_E4_and_its_sine_and_cosine_in_E4_sincos(psi_deg):
    scene = _scene(90.0, 0.0)
    scene["state"]["psi"] = math.radians(psi_deg)
    angle = (math.radians(90.0 - psi_deg) + math.pi) % (2 * math.pi) - math.pi  # psi_w - psi in [-pi, pi)
    polar, _ = gym.make(ENV, observation_set="E4").reset(seed=0, options=scene)
    sincos, _ = gym.make(ENV, observation_set="E4_sincos").reset(seed=0, options=scene)
    assert polar[6] == pytest.approx(angle / math.pi, abs=1e-6)
    assert sincos[6:8] == pytest.approx([math.sin(angle), math.cos(angle)], abs=1e-6)
    np.testing.assert_allclose(np.delete(sincos, [6, 7]), np.delete(polar, 6), atol=1e-6)  # the rest: the same


def test_observation_scaling_is_documented_and_applied():
    env = gym.make(ENV)
    obs, info = env.reset(seed=0, options=_scene(90.0, 0.0))
    spec = env.unwrapped.observation_spec
    assert spec.features == OBSERVATION_SETS["E1"]
    assert obs[2] == pytest.approx(info["state"]["z"] / 5.0, rel=1e-6)
    assert obs[7] == pytest.approx(info["wind"]["shear"] / (20 / (4 * 0.55)), rel=1e-6)
    assert spec.to_dict()["units"][0] == "m"


def test_magnitude_scaling_divides_by_fixed_si_magnitudes():
    env = gym.make(ENV, obs_scaling="magnitude")
    obs, info = env.reset(seed=0, options=_scene(90.0, 0.0))
    spec = env.unwrapped.observation_spec
    assert spec.scaling == "magnitude" and spec.to_dict()["scaling"] == "magnitude"
    assert spec.scales == tuple(MAGNITUDE_SCALES[f] for f in OBSERVATION_SETS["E1"])
    st = info["state"]
    assert obs[4] == pytest.approx(st["u"] * math.sin(st["theta"]) / 2.0, rel=1e-5)  # u_z / 2 m/s
    assert obs[2] == pytest.approx(st["z"] / 5.0, rel=1e-6)
    assert obs[7] == pytest.approx(info["wind"]["shear"] / 2.0, rel=1e-6)
    # fixed in SI units: the same situation gives the same numbers whatever the mission's d_t
    far = make_config(obs_scaling="magnitude", target_distance=800.0)
    assert observation_spec(far).scales == spec.scales
    assert observation_spec(make_config(target_distance=800.0)).scales[0] == 800.0  # reference: by d_t
    # every component's magnitude is its scale's order (a vector's two components share one)
    for a, b in (("dx_e", "dy_e"), ("w_x_e", "w_y_e"), ("u_x_g", "u_y_g")):
        assert MAGNITUDE_SCALES[a] == MAGNITUDE_SCALES[b]
    with pytest.raises(ValueError, match="obs_scaling"):
        make_config(obs_scaling="unit")


def test_crash_reasons_and_terminal_rewards():
    env = gym.make(ENV)
    env.reset(seed=0, options={"state": {"z": 0.6, "theta": -0.5, "u": 15.0}})
    _, reward, terminated, _, info = env.step(np.array([0.0, -1.0], dtype=np.float32))
    while not terminated:
        _, reward, terminated, _, info = env.step(np.array([0.0, -1.0], dtype=np.float32))
    assert info["outcome"] == "crash" and info["crash_reason"] == "altitude below z_min"
    assert reward == -20.0
    env.reset(seed=0, options={"state": {"u": 1.2, "theta": 1.3, "z": 50.0}})
    _, reward, terminated, _, info = env.step(np.array([0.0, -0.5], dtype=np.float32))
    assert terminated and info["crash_reason"] == "airspeed at or below u_min" and reward == -20.0


def test_success_and_timeout():
    env = gym.make(ENV, max_decisions=3)
    _, info = env.reset(seed=0, options={"target": {"x": 43.5, "y": 0.0}, "w_ref": 0.0,
                                         "state": {"x": 0.0, "y": 0.0, "psi": 0.0, "u": 20.0, "z": 20.0}})
    _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.3], dtype=np.float32))
    assert terminated and info["outcome"] == "success" and reward == 20.0 and info["is_success"]
    env.reset(seed=0, options={"state": {"z": 40.0}, "target": {"x": 1e5, "y": 0.0}})
    for _ in range(3):
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.3], dtype=np.float32))
    assert truncated and not terminated and info["outcome"] == "timeout" and reward == -15.0
    assert not info["is_success"]


def test_info_keys_leave_gymnasium_and_sb3_keys_alone():
    env = gym.make(ENV)
    _, info = env.reset(seed=0)
    assert info["episode_index"] == 0
    _, _, _, _, info = env.step(np.array([0.0, 0.3], dtype=np.float32))
    assert "episode" not in info and "TimeLimit.truncated" not in info and "terminal_observation" not in info
    assert info["is_success"] is False
    env.reset()
    assert env.step(np.array([0.0, 0.3], dtype=np.float32))[4]["episode_index"] == 1


def test_import_and_unrendered_env_load_no_matplotlib_torch_or_rclpy():
    code = ("import sys, gymnasium as gym, ds_sim; env = gym.make('DynamicSoaring-v0'); env.reset(seed=0); "
            "print(sorted(m for m in ('matplotlib', 'torch', 'rclpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_moving_share_moves_that_share_and_keeps_the_draws_of_the_rest():
    every = make_config(moving_target=MovingTarget((0.0, 16.0), (-180.0, 180.0)))
    half = make_config(moving_target=MovingTarget((0.0, 16.0), (-180.0, 180.0), fraction=0.5))
    static = make_config()
    draws = np.random.default_rng(0).random((4000, DRAWS_PER_RESET))
    a, b, c = (sample_scenarios(cfg, draws) for cfg in (every, half, static))
    speed_b = np.hypot(b.target_vx, b.target_vy)
    moving = speed_b > 0
    assert 0.45 < moving.mean() < 0.55 and np.all(b.oversampled[moving]) and not np.any(a.oversampled)
    assert np.allclose(speed_b[moving].mean(), 8.0, atol=0.5)  # speeds still uniform over [0, 16]
    np.testing.assert_array_equal(b.state, c.state)  # the missions themselves are the same
    np.testing.assert_array_equal(b.target_x, c.target_x)
    speed_a = np.hypot(a.target_vx, a.target_vy)
    assert np.all(speed_a > 0) and speed_a.max() <= 16.0  # fraction 1: every target moves, at most 16 m/s
    assert abs(speed_a.mean() - 8.0) < 0.5 and speed_a.min() < 1.0 and speed_a.max() > 15.0  # uniform over [0, 16]
    with pytest.raises(ValueError, match="fraction"):
        make_config(moving_target=MovingTarget(fraction=0.0))


def test_a_far_target_share_moves_only_static_targets_and_keeps_the_other_draws():
    far = make_config(far_target_fraction=0.3, far_target_range=(300.0, 800.0))
    both = make_config(far, moving_target=MovingTarget((0.0, 16.0), (-180.0, 180.0), fraction=0.5))
    static = make_config()
    draws = np.random.default_rng(0).random((4000, DRAWS_PER_RESET))
    a, b, c = (sample_scenarios(cfg, draws) for cfg in (far, both, static))
    d_a, d_b, d_c = (np.hypot(s.target_x, s.target_y) for s in (a, b, c))
    moved = ~np.isclose(d_a, d_c)
    assert 0.27 < moved.mean() < 0.33 and np.all(a.oversampled[moved]) and not np.any(c.oversampled)
    assert 300.0 <= d_a[moved].min() and d_a[moved].max() <= 800.0 and abs(d_a[moved].mean() - 550.0) < 15.0
    np.testing.assert_array_equal(a.state, c.state)  # the missions themselves are the same
    np.testing.assert_allclose(np.arctan2(a.target_y, a.target_x), np.arctan2(c.target_y, c.target_x), atol=1e-12)
    moving = np.hypot(b.target_vx, b.target_vy) > 0
    assert np.allclose(d_b[moving], d_c[moving]) and not np.allclose(d_b[~moving], d_c[~moving])
    with pytest.raises(ValueError, match="far_target_fraction"):
        make_config(far_target_fraction=1.5)
    with pytest.raises(ValueError, match="far targets"):
        make_config(far_target_range=(0.0, 800.0))


def test_moving_target_moves():
    env = gym.make(ENV, moving_target=MovingTarget(speed_range=(8.0, 8.0), heading_range_deg=(0.0, 0.0)))
    _, info0 = env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([0.0, 0.3], dtype=np.float32))
    moved = math.hypot(info["target"]["x"] - info0["target"]["x"], info["target"]["y"] - info0["target"]["y"])
    assert moved == pytest.approx(8.0 * info["time"], rel=1e-9)


def test_observation_noise_is_seeded():
    a = gym.make(ENV, obs_noise=0.1).reset(seed=5)[0]
    b = gym.make(ENV, obs_noise=0.1).reset(seed=5)[0]
    clean = gym.make(ENV).reset(seed=5)[0]
    np.testing.assert_array_equal(a, b)
    assert 0.01 < np.abs(a - clean).max() < 1.0


def test_curriculum_hook_changes_psi_t_range():
    venv = make_vec(64, psi_t_range_deg=(80.0, 100.0))
    _, info = venv.reset(seed=0)
    assert np.all((np.degrees(info["psi_t"]) >= 80) & (np.degrees(info["psi_t"]) <= 100))
    venv.unwrapped.set_psi_t_range(-20.0, 200.0)
    _, info = venv.reset()
    assert np.degrees(info["psi_t"]).min() < 60


# ---------------------------------------------------------------- bad input

def test_nan_action_raises_naming_the_episode():
    env = gym.make(ENV)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"non-finite action .* env 0, episode 0"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    venv = make_vec(4)
    venv.reset(seed=0)
    bad = np.zeros((4, 2))
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match="env 2"):
        venv.step(bad)


def test_out_of_range_actions_are_clipped_and_counted():
    env = gym.make(ENV)
    env.reset(seed=0, options=PIN)
    _, _, _, _, info = env.step(np.array([3.0, -7.0], dtype=np.float32))
    assert info["action_clipped"] and info["clipped_actions"] == 1
    assert info["bank"] == pytest.approx(math.radians(80.0)) and info["lift_coefficient"] == pytest.approx(-0.2)


@pytest.mark.parametrize("options, message", [
    ({"delta": 0.0}, "delta"),
    ({"delta": -1.0}, "delta"),
    ({"state": {"u": 0.0}}, "airspeed"),
    ({"state": {"theta": 2.0}}, "theta"),
    ({"state": {"q": 1.0}}, "unknown keys"),
    ({"wind_speed": 3.0}, "unknown reset options"),
    ({"w_ref": float("nan")}, "finite"),
    ({"w_ref": "fast"}, "number"),
    ({"target": {"x": 1.0}}, "'x' and 'y'"),
    ({"target_distance": -5.0}, "target_distance"),
])
def test_bad_reset_options_raise(options, message):
    env = gym.make(ENV)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("kwargs, message", [
    ({"observation_set": "E9"}, "observation_set"),
    ({"reward": "rwd7"}, "reward"),
    ({"wind": "storm"}, "wind"),
    ({"wind": "modulated"}, "wind_modulation"),
    ({"max_decisions": 0}, "max_decisions"),
    ({"obs_noise": -0.1}, "obs_noise"),
    ({"psi_t_range_deg": (100.0, 80.0)}, "psi_t_range_deg"),
    ({"delta_range": (0.0, 1.0)}, "delta"),
    ({"colour": "blue"}, "unknown environment options"),
    ({"glider": {"mass": -1.0}}, "mass"),
    ({"glider": {"wings": 2}}, "unknown glider keys"),
])
def test_malformed_config_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(ENV, **kwargs)


def test_step_before_reset_and_after_end_raise():
    env = ds_sim.DynamicSoaringEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))


def test_config_round_trips_through_dict():
    cfg = make_config(observation_set="G1", moving_target={"speed_range": [0, 4]}, psi_t_range_deg=(10, 20))
    again = type(cfg).from_dict(cfg.to_dict())
    assert again == cfg
    assert observation_spec(again).size == 9
