"""Messages of the ROS stack: pack/unpack round trips and validation, the exact action map,
the mission judge against the env, typed node configs, loading a training checkpoint.
No DDS traffic here."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

import ds_msgs_py  # noqa: F401
from ds_mission.judge import MissionJudge
from ds_msgs_py import status as s
from ds_msgs_py import topics as t
from ds_msgs_py.node_tools import config_arguments
from ds_sim.actions import ActionMap
from ds_policy.config import TrainConfig
from ds_policy.policy_file import PolicyFileError
from ds_policy.checkpoints import load_any
from ds_policy.ppo import PPOAgent
from ds_sim.batch import SoaringBatch
from ds_sim.config import make_config
from ds_sim.scenario import target_position
from ds_sim.sim_node import SimConfig


def sample(**kw) -> t.StateSample:
    base = dict(state=np.array([15.0, 0.1, 1.2, 3.0, -4.0, 5.0]), bank=0.3, lift_coefficient=0.9, time=0.059, step=4)
    return t.StateSample(**{**base, **kw})


def test_state_vector_round_trip_is_exact_and_labelled():
    s = sample()
    msg = t.pack_state_vector(s)
    assert msg.layout.dim[0].label == "u,theta,psi,x,y,z,phi,CL,t,step"
    back = t.unpack_state_vector(msg)
    assert np.array_equal(back.state, s.state) and back.time == s.time and back.step == 4
    assert (back.bank, back.lift_coefficient) == (0.3, 0.9)


@pytest.mark.parametrize("mutate, match", [
    (lambda m: setattr(m.layout.dim[0], "label", "u,theta"), "labelled"),
    (lambda m: setattr(m, "data", list(m.data)[:-1]), "expected 10 values"),
    (lambda m: m.data.__setitem__(0, math.nan), "must be finite"),
    (lambda m: m.data.__setitem__(9, 2.5), "non-negative integer"),
])
def test_state_vector_refuses_malformed(mutate, match):
    msg = t.pack_state_vector(sample())
    mutate(msg)
    with pytest.raises(t.MessageError, match=match):
        t.unpack_state_vector(msg)


def test_state_vector_non_finite_state_can_be_judged():
    msg = t.pack_state_vector(sample(state=np.array([math.nan, 0.0, 0.0, 0.0, 0.0, 1.0])))
    assert math.isnan(t.unpack_state_vector(msg, require_finite=False).state[0])


def test_odometry_attitude_round_trip():
    s = sample(state=np.array([12.0, -0.2, 2.5, 1.0, 2.0, 3.0]), bank=-0.7)
    state, bank = t.unpack_odometry(t.pack_odometry(s))
    assert np.allclose(state, s.state) and bank == pytest.approx(-0.7)


def test_stamps_are_nanosecond_exact():
    stamp = t.to_stamp(12.3456789012)
    assert (stamp.sec, stamp.nanosec) == (12, 345678901)
    assert t.stamp_ns(stamp) == 12_345_678_901


def test_physical_controls_reproduce_the_action_map_bit_for_bit():
    glider = make_config().glider
    amap = ActionMap.from_glider(glider)
    batch = SoaringBatch(make_config(), 1)
    direct = SoaringBatch(make_config(), 1)
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, (2000, 2)).astype(np.float32):
        phi, cl = amap.to_controls(a)
        batch.set_physical_controls(np.array([phi]), np.array([cl]))
        direct.set_controls(a.astype(np.float64)[None])
        assert batch.episodes.bank[0] == direct.episodes.bank[0] == phi
        assert batch.episodes.lift_coefficient[0] == direct.episodes.lift_coefficient[0] == cl
    with pytest.raises(ValueError, match="non-finite controls"):
        batch.set_physical_controls(np.array([math.nan]), np.array([0.5]))


def test_action_unpack_refuses_nan_and_out_of_limits():
    amap = ActionMap.from_glider(make_config().glider)
    with pytest.raises(t.MessageError, match="finite"):
        t.unpack_action(t.pack_action(t.to_stamp(1.0), math.nan, 0.5))
    assert t.unpack_action(t.pack_action(t.to_stamp(1.0), 2.0, 0.5))[1:] == (2.0, 0.5)  # the limits: the glider's
    assert "bank limit" in amap.beyond_limits(2.0, 0.5) and "outside" in amap.beyond_limits(0.1, 1.6)
    assert amap.beyond_limits(amap.bank_limit, amap.cl_max) == "" == amap.beyond_limits(-amap.bank_limit, amap.cl_min)


def test_observation_checks_labels_size_and_clip():
    features = ("dx_e", "dy_e")
    obs = t.Observation(t.to_stamp(0.5), "X", features, np.array([0.5, -1.0], dtype=np.float32))
    back = t.unpack_observation(t.pack_observation(obs), features, 10.0)
    assert np.array_equal(back.values, obs.values) and t.stamp_ns(back.stamp) == t.stamp_ns(obs.stamp)
    with pytest.raises(t.MessageError, match="do not match"):
        t.unpack_observation(t.pack_observation(obs), ("dx_e", "z"), 10.0)
    msg = t.pack_observation(obs)
    msg.position = [0.5, 11.0]
    with pytest.raises(t.MessageError, match="clip"):
        t.unpack_observation(msg, features, 10.0)


def test_mission_and_status_round_trip():
    config = json.loads(json.dumps(make_config().to_dict()))
    m = t.Mission(2, 7, {"psi_t_deg": 90.0}, config, (1.5, -2.0), (0.0, 3.0))
    back = t.unpack_mission(t.pack_mission(m))
    assert back == m and target_position(back.target, back.target_velocity, 2.0) == (1.5, 4.0)
    with pytest.raises(t.MessageError, match="not a mission"):
        t.unpack_mission(t.String(data="{}"))
    status = s.Status(t.DiagnosticStatus.WARN, "x", "hello", {"a": "1.5"})
    assert s.unpack_status(s.pack_status(status), "x", ("a",)).number("a") == 1.5
    with pytest.raises(t.MessageError, match="lacks"):
        s.unpack_status(s.pack_status(status), "x", ("b",))


def test_a_status_declares_what_its_node_published():
    declared = s.Status(b"\x00", "x", "", {"a": "1", **s.declare({"/ds/action": 3, "/ds/policy_status": 2}, True)})
    assert s.declaration(declared) == s.Declaration({"/ds/action": 3, "/ds/policy_status": 2}, True)
    for values in ({}, s.declare({"/ds/nowhere": 1}, False), {**s.declare({}, False), s.FINAL: "yes"}):
        with pytest.raises(t.MessageError):
            s.declaration(s.Status(b"\x00", "x", "", values))
    assert set(s.declaring_roles(t.ALL_ROLES)) == set(t.CORE_ROLES)  # the recorder holds, it does not declare
    assert set(s.STATUS_TOPICS.values()) == {n for n, spec in t.TOPICS.items() if spec.msg_type is t.DiagnosticStatus}
    assert all(t.TOPICS[topic].publisher == role for role, topic in s.STATUS_TOPICS.items())


def test_every_topic_has_a_documented_publisher_and_type():
    assert set(t.TOPICS) >= {"/clock", "/ds/state", "/ds/state_vector", "/ds/wind", "/ds/wind_gradient",
                             "/ds/observation", "/ds/action", "/ds/target", "/ds/mission_status"}
    for spec in t.TOPICS.values():
        assert spec.publisher in t.ALL_ROLES and spec.doc and "/msg/" in spec.type_name
    assert t.TOPICS["/ds/mission_status"].latched and not t.TOPICS["/ds/state"].latched


def test_config_arguments_quote_strings_and_lists():
    args = config_arguments(SimConfig(mode="realtime", rtf=2.0, roles=("sim", "policy")))
    assert args[0] == "--ros-args"
    assert 'mode:="realtime"' in args and "rtf:=2.0" in args and 'roles:=["sim", "policy"]' in args


@pytest.mark.parametrize("seed, options", [(0, None), (1, {"state": {"z": 2.0}}), (5, {"psi_t_deg": 20.0}),
                                           (9, {"state": {"u": 3.0, "theta": 0.5}})])
def test_judge_agrees_with_the_env_step_by_step(seed, options):
    """Feed the judge every physics step of an env episode (random actions): same verdict."""
    config = make_config(max_decisions=150)
    batch = SoaringBatch(config, 1)
    batch.seed([seed])
    batch.reset_slots(np.array([0]), options)
    judge = MissionJudge(config, seed, options)
    rng = np.random.default_rng(seed)
    step, verdict = 0, None
    while verdict is None:
        batch.set_controls(rng.uniform(-1, 1, (1, 2)))
        batch.begin_decision()
        for _ in range(config.glider.steps_per_decision):
            batch.physics_step()
            step += 1
            s = t.StateSample(batch.episodes.state[:, 0].copy(), 0.0, 0.0, float(batch.episodes.time[0]), step)
            verdict = verdict or judge.judge(s)
        result = batch.finish_decision()
        if result["terminated"][0] or result["truncated"][0]:
            break
    info = result["info"]
    assert verdict is not None
    assert verdict.outcome == info["outcome"][0]
    assert verdict.decisions == int(info["decision"][0])
    if verdict.outcome == "crash":
        assert verdict.reason == info["crash_reason"][0]


def test_target_round_trip_and_frame_check():
    msg = t.pack_target(3.0, 10.5, -2.25)
    assert t.unpack_target(msg) == (10.5, -2.25) and t.stamp_ns(msg.header.stamp) == 3_000_000_000
    msg.header.frame_id = "map"
    with pytest.raises(t.MessageError, match="frame_id"):
        t.unpack_target(msg)


def test_training_checkpoint_is_exported_on_load(tmp_path):
    torch.manual_seed(0)
    agent = PPOAgent(8, TrainConfig())
    torch.save({"algorithm": "ppo", "agent": agent.state_dict(), "config": TrainConfig().to_dict(), "step": 7},
               tmp_path / "last.ckpt")
    policy = load_any(str(tmp_path / "last.ckpt"))
    obs = np.random.default_rng(0).normal(size=(5, 8)).astype(np.float32)
    with torch.no_grad():
        expected = agent.policy()(torch.from_numpy(obs)).numpy()
    assert policy.observation_set == "E1" and np.allclose(policy(obs), expected, atol=1e-6)
    torch.save({"algorithm": "sac", "config": {}}, tmp_path / "sac.ckpt")
    with pytest.raises(PolicyFileError, match="only ppo"):
        load_any(str(tmp_path / "sac.ckpt"))
    (tmp_path / "junk.ckpt").write_bytes(b"junk")
    with pytest.raises(PolicyFileError, match="neither a policy file nor a usable training checkpoint"):
        load_any(str(tmp_path / "junk.ckpt"))


def test_network_opt_in_and_friendly_node_arguments():
    """``--discovery`` / ``--peers`` set the discovery variables when ds_msgs_py is imported,
    before rclpy loads (checked in a fresh interpreter; nothing is started, no packet is sent);
    a node's ``--NAME VALUE`` becomes its ROS parameter."""
    import os
    import subprocess
    import sys

    from ds_msgs_py.node_tools import node_arguments
    from ds_msgs_py.ros_env import network_opt_in
    from ds_policy.policy_node import PolicyConfig

    probe = ("import sys; sys.argv += ['--policy', 'x.pt', '--discovery', 'subnet', '--peers=10.1.2.3, 10.1.2.4']; "
             "import ds_msgs_py, os; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], os.environ['ROS_STATIC_PEERS'], "
             "'rclpy' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=60)
    assert out.stdout.split() == ["SUBNET", "10.1.2.3;10.1.2.4", "False"], out.stderr
    plain = subprocess.run([sys.executable, "-c", "import ds_msgs_py, os; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])"],
                           capture_output=True, text=True, env={**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}, timeout=60)
    assert plain.stdout.strip() == "OFF"  # the user's own setting is respected
    assert network_opt_in(["--discovery=localhost", "a"]) == ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, ["a"])
    with pytest.raises(ValueError, match="--discovery must be"):
        network_opt_in(["--discovery", "everywhere"])
    from ds_msgs_py.ros_env import REFUSED
    from ds_sim.command_line import CANNOT_RUN

    assert REFUSED == CANNOT_RUN
    for bad in (["--discovery", "everywhere"], ["--peers", ","]):  # refused at import, one line, exit 2
        refused = subprocess.run([sys.executable, "-c", "import ds_msgs_py", *bad], capture_output=True, text=True,
                                 env=env, timeout=60)
        assert refused.returncode == CANNOT_RUN and refused.stderr.count("\n") == 1, refused.stderr
        assert refused.stderr.startswith("-c: --") and "Traceback" not in refused.stderr
    assert node_arguments(["--policy", "f.pt", "--threads=2", "--peers", "h"], PolicyConfig) == [
        "--ros-args", "-p", 'policy:="f.pt"', "-p", "threads:=2"]
    assert node_arguments(["--ros-args", "-p", "a:=1", "--policy", "g.pt"], PolicyConfig) == [
        "--ros-args", "-p", 'policy:="g.pt"', "-p", "a:=1"]


@pytest.mark.parametrize("flags, parameters", [
    (["--options", '{"psi_t_deg": 90}'], ['options:="{\\"psi_t_deg\\": 90}"']),  # JSON text, not a YAML mapping
    (["--policy", "1.5"], ['policy:="1.5"']),  # a file name, not a number
    (["--rtf", "2"], ["rtf:=2.0"]),  # rcl would type "2" an integer, the field is a float
    (["--rtf", "fast"], ["rtf:=fast"]),  # not a float: passed on for declare_config to refuse
    (["--topics", "/ds/state, /ds/action"], ['topics:=["/ds/state", "/ds/action"]']),
    (["--topics", "[/ds/state]"], ["topics:=[/ds/state]"]),  # already YAML
    (["--seed", "4"], ["seed:=4"]),
])
def test_node_flags_are_typed_as_their_fields(flags, parameters):
    """``--NAME VALUE`` becomes ``-p`` text that rcl reads as the type of the config field, so the
    flags of each node's docstring start that node (docs/ros-stack.md, "Nodes by hand")."""
    from dataclasses import make_dataclass

    from ds_msgs_py.node_tools import node_arguments

    config = make_dataclass("Config", [("options", str), ("policy", str), ("rtf", float), ("seed", int),
                                       ("topics", tuple[str, ...])])
    assert node_arguments(flags, config) == ["--ros-args", *[a for p in parameters for a in ("-p", p)]]
