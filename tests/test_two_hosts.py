"""Beyond one machine, on two hosts made of two network namespaces and a veth pair
(``two_hosts.py``; root only, skipped elsewhere with the reason):

- hardware in the loop: the policy node alone on host B, the rest of the stack on host A
  (docs/hil.md), flies the loopback flight;
- a Ray cluster of a head on host A and a worker on host B that sees a private tmpfs over the
  sweep's folder (no shared storage, docs/cluster.md): every trial's files end in the driver's
  ``--out``, and a cut-short trial continues on the worker from the driver's copy of its files.

Everything stays on the namespaces' own addresses (198.18.0.1, 198.18.0.2); DDS runs over UDP
only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, as between two computers: no shared-memory shortcut),
in a ROS domain of its own; Ray's session folders are the test's own (``RAY_TMPDIR``), never
/tmp/ray.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from ros_helpers import REPO, bag_flight, env_flight, fresh_domain
from two_hosts import Unavailable, two_hosts

pytestmark = pytest.mark.slow  # namespaced hosts, a stack flight and a Ray cluster (the quick tier: -m "not slow")
FAST = REPO / "ds_policy" / "policies" / "fast.pt"
RAY = [sys.executable, "-m", "ray.scripts.scripts"]
RAY_PORT = "6390"
# Fixed agent ports: the raylet then need not wait for the agents' port files, which it gives up
# on after a few seconds on a loaded machine. Each namespace has its own ports.
RAY_NODE_PORTS = ["--dashboard-agent-grpc-port", "52366", "--runtime-env-agent-port", "52367",
                  "--metrics-export-port", "52368", "--object-store-memory", "100000000"]
TINY = ["total_steps=4096", "eval_every_steps=100000000", "snapshot_fractions=(0.5,1.0)", "env.max_decisions=40"]


@pytest.fixture(scope="module")
def hosts():
    try:
        with two_hosts() as made:
            yield made
    except Unavailable as exc:
        pytest.skip(str(exc))


def run_on(hosts, host: str, args: list[str], env: dict[str, str], timeout: float) -> subprocess.CompletedProcess:
    """``args`` on ``host``; fails with its output after ``timeout`` s."""
    try:
        return subprocess.run(hosts.argv(host, args), cwd=REPO, env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        printed = b"".join(part or b"" for part in (exc.stdout, exc.stderr)).decode(errors="replace")
        raise AssertionError(f"{args[:4]} on host {host} did not end within {timeout} s:\n{printed[-4000:]}") from None


@pytest.mark.skipif(not FAST.exists(), reason="ds_policy/policies/fast.pt is not shipped")
def test_hil_flight_across_two_hosts_equals_the_loopback_flight(hosts, tmp_path):
    """docs/hil.md's two commands, host B the flight computer: the flight is the loopback one
    (the env's flight of the same seed, which the loopback stack flies bit for bit:
    test_ros_stack.py), decision by decision, and its traffic crossed the veth pair."""
    env = {**os.environ, "ROS_DOMAIN_ID": fresh_domain(), "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    a, b = hosts.address["A"], hosts.address["B"]
    received = hosts.rx_bytes("A"), hosts.rx_bytes("B")
    with (tmp_path / "policy_node.log").open("w") as log:
        node = subprocess.Popen(hosts.argv("B", [sys.executable, "-m", "ds_policy.policy_node", "--policy", str(FAST),
                                                 "--discovery", "subnet", "--peers", a]),
                                cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        proc = run_on(hosts, "A", [sys.executable, "scripts/run_stack.py", "--without", "policy", "--discovery",
                                   "subnet", "--peers", b, "--wait-for", "60", "--seed", "1", "--out",
                                   str(tmp_path / "run"), "--quiet", "--json"], env, timeout=400)
    finally:
        node.terminate()
        node.wait(timeout=30)
    assert proc.returncode in (0, 1), proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["exit_codes"].get("policy") is None  # it flew on host B
    loopback = env_flight(FAST, 1)
    flight = bag_flight(tmp_path / "run" / "bag")
    assert result["outcome"] == loopback.outcome and result["decisions"] == loopback.decisions
    assert np.array_equal(flight.state_vector[4::4, :6], loopback.states), "the trajectory differs"
    assert flight.mission_status[-1]["outcome"] == loopback.outcome
    assert hosts.rx_bytes("A") - received[0] > 100_000 and hosts.rx_bytes("B") - received[1] > 100_000


def test_sweep_on_two_hosts_without_a_shared_folder(hosts, tmp_path):
    """Head (0 CPUs: every trial runs on the worker) and driver on host A, a worker on host B with
    a private tmpfs over the sweep's folder. Every trial's result, snapshots, log and checkpoint
    come back to the driver's --out; a trial cut short there (stop_at_steps) continues on the
    worker from the driver's copies (its checkpoint's stage list names both runs)."""
    token = tmp_path / "auth_token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    tag = hosts.netns["A"][2:8]
    ray_dirs = {h: Path(f"/tmp/dsr{tag}{h.lower()}") for h in "AB"}  # short: Ray's Unix socket paths
    # without the single-machine switch that a local Ray of this test run set (ray_runtime.start_ray):
    # with it, ray start refuses to form a cluster of several nodes
    inherited = {k: v for k, v in os.environ.items() if k != "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"}
    base_env = {**inherited, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token),
                "RAY_USAGE_STATS_ENABLED": "0"}
    env = {h: {**base_env, "RAY_TMPDIR": str(d)} for h, d in ray_dirs.items()}
    out = tmp_path / "sweep"
    out.mkdir()
    study = tmp_path / "two.json"
    configs = [{"name": "E1", "overrides": TINY}, {"name": "E2", "overrides": [*TINY, "env.observation_set=E2"]},
               {"name": "cut", "overrides": [*TINY, "stop_at_steps=2048"]}]
    study.write_text(json.dumps(configs))
    head_address = f"{hosts.address['A']}:{RAY_PORT}"
    try:
        for d in ray_dirs.values():
            d.mkdir()
        start_ray_node(hosts, "A", ["--head", "--include-dashboard=false", "--node-ip-address", hosts.address["A"],
                                    "--port", RAY_PORT, "--num-cpus", "0"], env["A"], tmp_path / "ray_A.log")
        private = ["unshare", "-m", "sh", "-c", 'mount -t tmpfs tmpfs "$0" && exec "$@"', str(out)]
        start_ray_node(hosts, "B", ["--address", head_address, "--node-ip-address", hosts.address["B"],
                                    "--num-cpus", "2"], env["B"], tmp_path / "ray_B.log", private)
        sweep = [sys.executable, "-m", "ds_mission.sweep", "--study", str(study), "--seeds", "1", "--budget-minutes",
                 "0.1", "--profile", "tiny", "--episodes", "8", "--address", head_address, "--out", str(out)]
        first = run_on(hosts, "A", sweep, env["A"], timeout=480)
        assert first.returncode == 1, first.stdout + first.stderr[-3000:]  # the cut trial stopped early
        cut = json.loads((out / "two" / "cut" / "seed1" / "result.json").read_text())
        assert cut["status"] == "failed" and "130" in cut["error"]
        assert (out / "two" / "cut" / "seed1" / "last.ckpt").exists()  # the driver's copy
        study.write_text(json.dumps([{**c, "overrides": [o.replace("=2048", "=0") for o in c["overrides"]]}
                                     for c in configs]))
        second = run_on(hosts, "A", sweep, env["A"], timeout=480)
        assert second.returncode == 0, second.stdout + second.stderr[-3000:]
        assert "3 trials: 2 done before, 1 to run" in second.stdout
    finally:
        hosts.kill_all()  # every Ray process of both hosts: only this test's live there
        for d in ray_dirs.values():
            subprocess.run(["rm", "-rf", str(d)], timeout=60)
    for name in ("E1", "E2", "cut"):
        run_dir = out / "two" / name / "seed1"
        result = json.loads((run_dir / "result.json").read_text())
        assert result["status"] == "ok" and result["outputs"] == "sent to the driver", result
        assert len(result["policy_files"]) == 2 and all(Path(f).parent == run_dir for f in result["policy_files"])
        assert all(Path(f).stat().st_size > 0 for f in result["policy_files"])
        for file in ("summary.json", "log.csv", "config.json", "last.ckpt"):
            assert (run_dir / file).stat().st_size > 0, file
    stages = torch.load(out / "two" / "cut" / "seed1" / "last.ckpt", weights_only=False)["stages"]
    assert len(stages) == 2  # the first run and its continuation, each in a scratch folder of the worker
    assert json.loads((out / "ablations.json").read_text())["studies"]["two"]["cut"]["status"] == ["ok"]
    assert not list(out.glob(".sweep_*"))  # the driver's marker went with the sweep


def start_ray_node(hosts, host: str, args: list[str], env: dict[str, str], log: Path, prefix: list[str] = ()) -> None:
    """``ray start --block ARGS`` on ``host`` (after ``prefix``), returning once the node is up.
    A node that gives up during its start (Ray waits 30 s for its raylet to register: too short
    on a loaded machine) is started again, three tries in all."""
    command = hosts.argv(host, [*prefix, *RAY, "start", "--block", "--disable-usage-stats", *args, *RAY_NODE_PORTS])
    for _ in range(3):
        with log.open("a") as out:
            node = subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 240
        while node.poll() is None and time.monotonic() < deadline:
            if "will now block forever" in log.read_text(errors="replace"):
                return
            time.sleep(0.5)
        hosts.kill_all(host)  # the node's processes, which live on after it
        node.wait(timeout=30)
    raise AssertionError(f"the Ray node on host {host} did not start:\n{log.read_text()[-3000:]}")
