"""Faults: checkpoint swap in flight (bad files refused), a policy node killed mid-flight, a
policy that outputs NaN, a recorder killed with SIGKILL, bad policy files at start-up, and the
loopback-only discovery range the stack sets by itself."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from ds_mission.bag import is_finalized, read_bag
from ds_mission.launch_plan import StackConfig
from ds_mission.processes import clean_fastdds_shm
from ds_msgs_py import topics
from ds_policy.stand_in import StandInActor, export_stand_in
from ds_sim.actions import ActionMap
from ds_policy.policy_file import export_policy, load_policy, read_metadata
from ds_sim.config import make_config
from ros_helpers import REPO, StackDriver, bag_flight, run_script

pytestmark = pytest.mark.slow  # real node processes (the quick tier: -m "not slow")

MISSION = {"state": {"z": 20.0}}  # seed 3: a 200-decision glide between 20 m and 7 m


@pytest.fixture(scope="module", autouse=True)
def shm_cleanup():
    yield
    clean_fastdds_shm()  # these tests SIGKILL nodes


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    d = tmp_path_factory.mktemp("policies")
    corrupt = d / "corrupt.pt"
    corrupt.write_bytes(b"PK\x03\x04 this is no TorchScript archive" * 10)
    return {
        "a": export_stand_in(d / "a.pt"),
        "b": export_stand_in(d / "b.pt", bank_deg=3.0, lift_coefficient=1.0, seed=1),
        "e2": export_stand_in(d / "e2.pt", config=make_config(observation_set="E2")),
        "corrupt": corrupt,
        "trap": export_trap(d / "trap.pt", d / "a.pt"),
    }


class TrapActor(torch.nn.Module):
    """The stand-in, but NaN while the scaled altitude obs[2] lies in (3.0, 3.4), i.e. 15-17 m
    (the load-time probe, all zeros or +-clip, never sees it)."""

    def __init__(self, inner: torch.nn.Module) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.inner(obs)
        trapped = (obs[:, 2:3] > 3.0) & (obs[:, 2:3] < 3.4)
        return torch.where(trapped, torch.full_like(a, float("nan")), a)


def export_trap(path, like):
    meta = {k: v for k, v in read_metadata(like).items() if k not in ("format", "format_version", "git_commit")}
    return export_policy(TrapActor(StandInActor(8, (0.0, 0.294), 0.05, 0)), path, meta)


def stack(tmp_path, policy, **kw) -> StackConfig:
    base = dict(policy=str(policy), seed=3, options=MISSION, env={"max_decisions": 200}, out=tmp_path,
                start_timeout=60.0)
    return StackConfig(**{**base, **kw})


def controls_of(policy_path, observations: np.ndarray) -> np.ndarray:
    policy = load_policy(policy_path)
    amap = ActionMap.from_metadata(policy.metadata)
    # one at a time, as the node infers (a batch may round differently)
    return np.array([amap.to_controls(policy(o[None].astype(np.float32))[0]) for o in observations])


def test_policy_swap_mid_flight_refuses_bad_files_and_flies_on(tmp_path, policies):
    with StackDriver(stack(tmp_path, policies["a"], mode="realtime", rtf=3.0)) as d:
        d.wait(lambda: d.sim_time() > 1.0, 90, "the flight to get going")
        ok, reason = d.set_policy(policies["corrupt"])
        assert not ok and "corrupt" in reason
        ok, reason = d.set_policy(policies["e2"])
        assert not ok and "trained on E2 (7 inputs" in reason
        ok, reason = d.set_policy(tmp_path / "missing.pt")
        assert not ok and "does not exist" in reason
        ok, _ = d.set_policy(policies["b"])
        assert ok
        d.wait(lambda: d.monitor.done, 60, "the outcome")
        assert d.monitor.mission.values["outcome"] == "timeout"  # 200 decisions flown to the end
    ros = bag_flight(tmp_path / "bag")
    final = ros.policy_status[-1]
    assert (final["swaps"], final["refusals"]) == ("1", "3") and final["policy"].endswith("b.pt")
    refused = [r.decode().message for r in read_bag(tmp_path / "bag", ["/ds/policy_status"])
               if r.decode().message.startswith("swap refused")]
    assert refused == ["swap refused: corrupt.pt", "swap refused: e2.pt", "swap refused: missing.pt"]
    by_a, by_b = controls_of(policies["a"], ros.observations), controls_of(policies["b"], ros.observations)
    from_a = np.all(ros.actions == by_a[: len(ros.actions)], axis=1)
    from_b = np.all(ros.actions == by_b[: len(ros.actions)], axis=1)
    assert np.all(from_a | from_b), "an action came from neither policy"
    switch = int(np.argmax(from_b))
    assert from_a[:switch].all() and from_b[switch:].all(), "the swap was not between two decisions"
    assert 10 < switch < len(ros.actions) - 10


def test_policy_killed_mid_flight_realtime_holds_then_fails_safe(tmp_path, policies):
    with StackDriver(stack(tmp_path, policies["a"], mode="realtime", rtf=3.0)) as d:
        d.wait(lambda: d.sim_time() > 1.0, 90, "the flight to get going")
        d.kill("policy")
        d.wait(lambda: d.monitor.done and d.monitor.settled(), 60, "the outcome")
        status = d.monitor.mission.values
        assert status["outcome"] in ("crash", "timeout") and (status["outcome"] == "timeout" or status["reason"])
        sim = d.monitor.sim.values
        assert int(sim["failsafe_engagements"]) >= 1 and int(sim["deadline_misses"]) > 0
        outcome_count = d.monitor.declared[topics.MISSION].published["/ds/mission_status"]  # the outcome's status included
        d.wait(lambda: d.monitor.recorder is not None
               and int(d.monitor.recorder.values.get("/ds/mission_status", 0)) >= outcome_count,
               30, "a recorder flush holding the outcome")
        d.kill("recorder")  # SIGKILL: no summary, no metadata.yaml
    bag = tmp_path / "bag"
    assert not is_finalized(bag)
    ros = bag_flight(bag)  # recovered with the mcap stream reader
    assert ros.mission_status[-1]["outcome"] == status["outcome"]
    assert any(s["autopilot"] == "failsafe" for s in ros.mission_status)
    glider = make_config().glider
    sv, t, t_last = ros.state_vector, ros.state_vector[:, 8], ros.action_times[-1]
    held = sv[(t > t_last + 2 * glider.t_decision) & (t < t_last + 0.3)]
    assert len(held) and np.all(held[:, 6:8] == ros.actions[-1]), "the last action was not held"
    fallback = sv[t > t_last + 0.3 + 2 * glider.t_decision]
    assert len(fallback) and np.all(fallback[:, 6] == 0.0), "not wings level after the failsafe timeout"
    assert np.allclose(fallback[:, 7], glider.cl_best_glide, rtol=0, atol=1e-12)


def test_policy_killed_mid_flight_lockstep_ends_with_the_reason(tmp_path, policies):
    with StackDriver(stack(tmp_path, policies["a"], answer_timeout=1.0, env={"max_decisions": 2000},
                           options={"state": {"z": 60.0}})) as d:
        d.wait(lambda: d.sim_time() > 0.5, 90, "the flight to get going")
        d.kill("policy")
        # settled: the flight is on record (the recorder holds the final mission status too)
        d.wait(lambda: d.monitor.done and d.monitor.settled(), 60, "the outcome on record")
        status = d.monitor.mission.values
    assert status["outcome"] == "timeout" and "policy silent" in status["reason"]
    assert is_finalized(tmp_path / "bag")
    ros = bag_flight(tmp_path / "bag")
    assert ros.mission_status[-1]["reason"] == status["reason"]


def test_nan_actions_are_never_flown_failsafe_then_handback(tmp_path, policies):
    with StackDriver(stack(tmp_path, policies["trap"], mode="realtime", rtf=3.0)) as d:
        d.wait(lambda: d.monitor.done and d.monitor.settled(), 120, "the outcome")
    ros = bag_flight(tmp_path / "bag")
    assert int(ros.policy_status[-1]["nonfinite_outputs"]) > 0
    autopilot = [s["autopilot"] for s in ros.mission_status]
    first = autopilot.index("failsafe")
    assert "policy" in autopilot[first:], "the policy never got control back"
    assert np.all(np.isfinite(ros.actions)) and np.all(np.isfinite(ros.state_vector))


@pytest.mark.parametrize("name, message", [("corrupt", "not a TorchScript policy file"),
                                           ("missing", "does not exist")])
def test_bad_policy_at_start_is_refused_clearly(tmp_path, policies, name, message):
    path = policies.get(name, tmp_path / "missing.pt")
    proc = run_script(["scripts/run_stack.py", "--policy", str(path), "--no-record", "--out", str(tmp_path)], 60)
    assert proc.returncode == 2 and message in proc.stdout, proc.stdout


@pytest.mark.parametrize("module", ["ds_sim.sim_node", "ds_policy.observation_node", "ds_policy.policy_node",
                                    "ds_mission.mission_node", "ds_mission.recorder", "ds_mission.flight"])
def test_every_entry_point_keeps_discovery_on_loopback(module):
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY")}
    code = (f"import {module}, os, rclpy; rclpy.init(); "
            "print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']); rclpy.try_shutdown()")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "LOCALHOST", out.stderr


def test_stack_started_without_the_range_sets_it_for_every_node(tmp_path, policies):
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY")}
    proc = run_script(["scripts/run_stack.py", "--policy", str(policies["a"]), "--seed", "3", "--options",
                       json.dumps(MISSION), "--max-decisions", "50", "--no-record", "--out", str(tmp_path)], 120, env)
    assert "timeout" in proc.stdout, proc.stdout  # the nodes found each other and flew the 50 decisions
    for log in sorted((tmp_path / "logs").glob("*.log")):
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in log.read_text(), log.name
