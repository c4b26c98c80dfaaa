"""The ROS stack end to end: lockstep flights equal the env's, the bag holds every topic at its
rate and opens with both readers, the tools work on it, the shipped policy flies the mission."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import matplotlib.image
import numpy as np
import pytest

import ds_msgs_py  # noqa: F401  (loopback discovery before anything loads rclpy)
import rclpy
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from ds_mission.bag import is_finalized, read_bag
from ds_mission.mission_node import MissionConfig, MissionNode
from ds_policy.stand_in import export_stand_in
from ds_msgs_py.node_tools import config_overrides, make_executor, ros_session, spin_until, subscription
from ds_msgs_py.topics import CORE_ROLES, RECORDER, TOPICS, StateSample, pack_state_vector
from ros_helpers import REPO, SHIPPED, bag_flight, env_flight, fresh_domain, run_script

MISSION = ["--seed", "3", "--options", json.dumps({"state": {"z": 30.0}})]  # ~530 decisions with the stand-in


@pytest.fixture(scope="module")
def stand_in(tmp_path_factory):
    return export_stand_in(tmp_path_factory.mktemp("policy") / "stand_in.pt")


def run_stack(args: list[str], timeout: float = 150.0):
    proc = run_script(["scripts/run_stack.py", "--quiet", "--json", *map(str, args)], timeout)
    lines = proc.stdout.strip().splitlines()
    result = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else None
    return proc, result


@pytest.fixture(scope="module")
def process_flight(stand_in, tmp_path_factory):
    """One lockstep flight, every node its own process, recorded."""
    out = tmp_path_factory.mktemp("run")
    proc, result = run_stack(["--policy", stand_in, *MISSION, "--out", out])
    assert result is not None, proc.stdout
    return result, out / "bag"


def assert_same_flight(bag, env) -> None:
    ros = bag_flight(bag)
    steps = ros.state_vector[:, 9]
    assert np.array_equal(steps, np.arange(len(steps))), "state messages lost or reordered"
    decision_states = ros.state_vector[4::4, :6]
    assert len(decision_states) == env.decisions
    assert np.array_equal(decision_states, env.states), "trajectory differs from the env's"
    assert np.array_equal(ros.observations, env.observations.astype(np.float64)), "observations differ"
    final = ros.mission_status[-1]
    assert final["outcome"] == env.outcome and int(final["decisions"]) == env.decisions
    if env.outcome == "crash":
        assert final["reason"] == env.crash_reason


@pytest.mark.slow
def test_ros_flight_equals_env_flight_bit_for_bit(process_flight, stand_in):
    result, bag = process_flight
    env = env_flight(stand_in, 3, {"state": {"z": 30.0}})
    assert result["outcome"] == env.outcome
    assert_same_flight(bag, env)


@pytest.mark.slow
def test_bag_holds_every_topic_at_its_rate_and_opens_with_both_readers(process_flight):
    result, bag = process_flight
    ros = bag_flight(bag)
    decisions = result["decisions"]
    assert set(ros.counts) == {name for name, spec in TOPICS.items() if spec.publisher != "recorder"}
    for topic in ("/clock", "/ds/state", "/ds/state_vector", "/ds/wind", "/ds/wind_gradient"):
        assert ros.counts[topic] == 4 * decisions + 1, topic  # the reset state, then k = 4 per decision
    for topic in ("/ds/observation", "/ds/action", "/ds/policy_latency", "/ds/energy"):
        assert ros.counts[topic] == decisions + 1, topic  # the last observation is the final state's
    assert ros.counts["/ds/path"] == decisions // 8 + 1 + (decisions % 8 != 0)  # every path_every and the end
    assert ros.counts["/ds/markers"] == 1  # a static target
    total = sum(ros.counts.values())
    with Reader(bag) as reader:
        assert reader.message_count == total
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == total
        assert sum(1 for _ in reader.iter_messages(topics=["/ds/action"])) == decisions + 1


@pytest.mark.slow
def test_plot_and_hardware_in_the_loop_compare(process_flight, stand_in, tmp_path):
    _, bag = process_flight
    proc = run_script(["scripts/plot_bag.py", bag, "--out", tmp_path / "flight.png"], 120)
    assert proc.returncode == 0 and (tmp_path / "flight.png").stat().st_size > 10_000, proc.stdout
    rgb = matplotlib.image.imread(tmp_path / "flight.png")[..., :3]
    assert 0.002 < (rgb.min(axis=-1) < 0.8).mean() < 0.9  # drawn, not blank (nor a black square)
    same = run_script(["scripts/compare_policy.py", bag, "--policy", stand_in, "--json"], 120)
    assert same.returncode == 0, same.stdout
    report = json.loads(same.stdout.strip().splitlines()[-1])
    assert report["answered"] == report["decisions"] and report["phi_deg"]["max"] == 0.0
    other = export_stand_in(tmp_path / "other.pt", bank_deg=5.0, lift_coefficient=1.0, seed=1)
    differs = run_script(["scripts/compare_policy.py", bag, "--policy", other], 120)
    assert differs.returncode == 1 and "beyond" in differs.stdout


@pytest.mark.slow
def test_in_process_flight_with_noise_and_moving_target_equals_env(stand_in, tmp_path):
    options = {"state": {"z": 20.0}, "psi_t_deg": 60.0}
    proc, result = run_stack(["--policy", stand_in, "--in-process", "--seed", "11", "--options", json.dumps(options),
                              "--noise", "0.05", "--moving-target", "--out", tmp_path])
    assert result is not None, proc.stdout
    env = env_flight(stand_in, 11, options, obs_noise=0.05, moving_target={})
    assert result["outcome"] == env.outcome
    assert_same_flight(tmp_path / "bag", env)


def first_success(policy, seeds=range(40)):
    """The first seed of the paper's test distribution that ``policy`` flies to success in the env."""
    for seed in seeds:
        env = env_flight(policy, seed)
        if env.outcome == "success":
            return seed, env
    pytest.fail(f"{policy} succeeds on none of the seeds {seeds} in the env: a policy problem, not the stack's")


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED.exists(), reason="the default policy is not shipped yet (training)")
def test_shipped_policy_flies_the_mission(tmp_path):
    seed, env = first_success(SHIPPED)
    proc, result = run_stack(["--seed", seed, "--out", tmp_path], timeout=300)  # no --policy: the shipped one
    assert proc.returncode == 0 and result["outcome"] == "success", proc.stdout
    assert_same_flight(tmp_path / "bag", env)
    ros = bag_flight(tmp_path / "bag")
    assert ros.counts["/ds/state"] == 4 * result["decisions"] + 1
    assert ros.counts["/ds/action"] == result["decisions"] + 1
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == sum(ros.counts.values())
    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == sum(ros.counts.values())


def test_missing_shipped_policy_is_a_clear_error(monkeypatch, tmp_path, capsys):
    """A clone without the shipped default (before training): the launcher says so and how to
    fly another, and starts nothing. The shipped file exists here, so the launcher is pointed at
    one that does not."""
    monkeypatch.syspath_prepend(str(REPO / "scripts"))
    import run_stack

    monkeypatch.setattr(run_stack, "default_policy_path", lambda: tmp_path / "fast.pt")
    assert run_stack.main(["--no-record", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "does not exist yet" in err and "--policy" in err and err.count("\n") == 1, err
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_replay_into_a_recorder_gives_the_same_messages(process_flight, tmp_path):
    """replay.py publishes a bag onto the graph; a recorder (stopped with SIGTERM) writes it again."""
    _, bag = process_flight
    topics = ["/clock", "/ds/state_vector", "/ds/action", "/ds/mission"]
    domain = fresh_domain()
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    recorder = subprocess.Popen([sys.executable, "-m", "ds_mission.recorder", "--ros-args", "-p",
                                 f"out:={tmp_path / 'again'}", "-p", f"topics:={json.dumps(topics)}"],
                                env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        proc = run_script(["scripts/replay.py", bag, "--rate", "20", "--topics", *topics,
                           "--wait-for-subscribers", "1"], 120, domain=domain)
        assert proc.returncode == 0 and "not all acknowledged" not in proc.stdout, proc.stdout
    finally:
        recorder.send_signal(signal.SIGTERM)
        try:
            out, _ = recorder.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            recorder.kill()
            out, _ = recorder.communicate()
    assert is_finalized(tmp_path / "again"), out
    original = [(r.topic, r.data) for r in read_bag(bag, topics)]
    again = [(r.topic, r.data) for r in read_bag(tmp_path / "again")]
    assert sorted(again) == sorted(original)


@pytest.mark.slow
def test_a_node_started_elsewhere_joins_and_the_flight_is_the_same(stand_in, tmp_path):
    """``--without policy`` plus a ``ds-policy-node`` started separately (another process, the
    same ROS domain: what a flight computer would run) flies the env's flight bit for bit; a
    ``--swap-at`` to the same file is accepted and reported with the time it takes effect."""
    domain = fresh_domain()
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    remote = subprocess.Popen([sys.executable, "-m", "ds_policy.policy_node", "--policy", str(stand_in)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        proc = run_script(["scripts/run_stack.py", "--quiet", "--json", "--policy", stand_in, *MISSION, "--out",
                           tmp_path / "run", "--without", "policy", "--wait-for", "150", "--swap-at",
                           f"2.0:{stand_in}"], 240, domain=domain)
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        assert "waiting up to" in proc.stdout and f"ROS domain {domain}" in proc.stdout
    finally:
        remote.send_signal(signal.SIGINT)
        remote.wait(timeout=30)
    assert result["exit_codes"].get("policy") is None  # never started here
    flight = env_flight(stand_in, 3, {"state": {"z": 30.0}})
    assert result["outcome"] == flight.outcome, result["reason"]  # e.g. the remote node did not join in time
    assert_same_flight(tmp_path / "run" / "bag", flight)
    (swap,) = result["swaps"]
    assert swap["accepted"] and swap["asked_at"] >= 2.0 and swap["flies_after"] >= swap["asked_at"] - 1.0


def test_mission_energy_waits_for_the_recorder_to_match():
    """The simulator's start gate cannot see the mission node's publishers: its first /ds/energy
    messages are held until the recorder matched (on a busy machine they were lost)."""
    with ros_session(domain_id=int(fresh_domain())):
        mission = MissionNode(parameter_overrides=config_overrides(MissionConfig(seed=3,
                                                                                 roles=(*CORE_ROLES, RECORDER))))
        start = StateSample(mission.judge.initial_state, 0.0, 0.5, 0.0, 0)  # step 0: a decision point
        mission._on_state(pack_state_vector(start))
        assert len(mission.energy_pub.pub.held) == 1  # no recorder yet: held, not published into the void
        received = []
        recorder = rclpy.create_node("recorder_stand_in")
        subscription(recorder, "/ds/energy", received.append)
        executor = make_executor()
        for node in (mission, recorder):
            executor.add_node(node)
        deadline = time.monotonic() + 20
        spin_until(executor, lambda: bool(received) or time.monotonic() > deadline)
        assert len(received) == 1 and not mission.energy_pub.pub.held
        for node in (recorder, mission):
            node.destroy_node()
