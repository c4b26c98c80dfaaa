"""Shared pieces of the ROS stack tests (and benchmarks/faults.py): reference env flights, bag contents,
subprocess runs, a launcher to act on while it flies."""

from __future__ import annotations

import fcntl
import itertools
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

import ds_msgs_py  # noqa: F401  (loopback discovery before anything loads rclpy)
import rclpy

from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from ds_mission.bag import read_bag
from ds_mission.launch_plan import NODES, StackConfig, node_configs
from ds_mission.monitor import Monitor
from ds_mission.processes import ProcessGroup
from ds_msgs_py.topics import STATE_LABELS
from ds_msgs_py.node_tools import make_executor
from ds_policy.policy_file import default_policy_path, load_policy
from ds_sim.config import EnvConfig, make_config
from ds_sim.env import DynamicSoaringEnv

REPO = Path(__file__).resolve().parents[1]
SHIPPED = default_policy_path()
LONG = ["--seed", "3", "--options", json.dumps({"state": {"z": 60.0}}), "--max-decisions", "2000",
        "--mode", "realtime", "--rtf", "2"]  # up to a minute of wall clock: long enough to act on
SHORT = ["--seed", "3", "--options", json.dumps({"state": {"z": 20.0}}), "--max-decisions", "120",
         "--mode", "realtime", "--rtf", "4"]  # a 120-decision glide, ~2 s of wall clock
SHM = Path("/dev/shm")


@dataclass
class EnvFlight:
    """A Gymnasium env flight: per-decision observations, actions, states and the outcome."""

    observations: np.ndarray  # (D + 1, n) float32, the first from reset
    actions: np.ndarray  # (D, 2) float32 as the policy gave them
    states: np.ndarray  # (D, 6) after each decision
    outcome: str
    crash_reason: str
    decisions: int


def env_flight(policy_path: str | Path, seed: int, options: dict[str, Any] | None = None,
               **config: Any) -> EnvFlight:
    """Fly ``policy_path`` in ``DynamicSoaring-v0`` (its env config, ``config`` overrides) for the
    episode of ``seed`` and ``options``."""
    policy = load_policy(policy_path)
    env = DynamicSoaringEnv(make_config(EnvConfig.from_dict(policy.metadata["env_config"]), **config))
    obs, _ = env.reset(seed=seed, options=options)
    observations, actions, states = [obs], [], []
    while True:
        action = policy(obs[None])[0]
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        states.append([info["state"][k] for k in ("u", "theta", "psi", "x", "y", "z")])
        if terminated or truncated:
            break
    return EnvFlight(np.array(observations), np.array(actions), np.array(states), info["outcome"],
                     info["crash_reason"], len(actions))


@dataclass
class BagFlight:
    """The recorded flight: per-topic message counts and the arrays the tests compare."""

    counts: dict[str, int]
    state_vector: np.ndarray  # (steps + 1, 10) u,theta,psi,x,y,z,phi,CL,t,step
    observations: np.ndarray  # (decisions, n)
    actions: np.ndarray  # (decisions, 2) phi, C_L, in stamp order
    action_times: np.ndarray  # (decisions,) s, their stamps
    mission_status: list[dict[str, str]]
    sim_status: list[dict[str, str]]
    policy_status: list[dict[str, str]]


def bag_flight(path: str | Path) -> BagFlight:
    counts: dict[str, int] = {}
    rows: dict[str, list[Any]] = {k: [] for k in ("sv", "obs", "act", "at", "ms", "ss", "ps")}
    for record in read_bag(path):
        counts[record.topic] = counts.get(record.topic, 0) + 1
        msg = record.decode()
        if record.topic == "/ds/state_vector":
            assert msg.layout.dim[0].label == ",".join(STATE_LABELS)
            rows["sv"].append(np.asarray(msg.data))
        elif record.topic == "/ds/observation":
            rows["obs"].append(np.asarray(msg.position))
        elif record.topic == "/ds/action":
            rows["act"].append([msg.vector.x, msg.vector.y])
            rows["at"].append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        elif record.topic in ("/ds/mission_status", "/ds/sim_status", "/ds/policy_status"):
            key = {"/ds/mission_status": "ms", "/ds/sim_status": "ss", "/ds/policy_status": "ps"}[record.topic]
            rows[key].append({kv.key: kv.value for kv in msg.values})
    order = np.argsort(rows["at"], kind="stable")  # arrival order may differ from decision order
    return BagFlight(counts, np.array(rows["sv"]), np.array(rows["obs"]), np.array(rows["act"])[order],
                     np.array(rows["at"])[order], rows["ms"], rows["ss"], rows["ps"])


# This process's share of the stack domains 101-232 (conftest's run-wide domains are 1-100): under
# xdist (`-n N`) worker w takes every N-th one from 101 + w, so the workers' stacks never meet.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").lstrip("gw") or "0")
_STACK_DOMAINS = list(range(101 + _WORKER, 233, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))
_stack_numbers = itertools.count(random.SystemRandom().randrange(len(_STACK_DOMAINS)))


def fresh_domain() -> str:
    """A ROS domain for one stack of a test: the next of this process's share (from a random
    start, so that two test runs on one machine rarely meet), so two stacks of one run, or of
    two xdist workers, never hear each other."""
    return str(_STACK_DOMAINS[next(_stack_numbers) % len(_STACK_DOMAINS)])


def run_script(args: list[str], timeout: float, env: dict[str, str] | None = None,
               domain: str | None = None) -> subprocess.CompletedProcess:
    """Run ``python args...`` in its own session and ROS domain (a fresh one unless ``domain``);
    on timeout kill the whole group and fail."""
    env = {**(os.environ if env is None else env), "ROS_DOMAIN_ID": domain or fresh_domain()}
    proc = subprocess.Popen([sys.executable, *args], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        raise AssertionError(f"{args} did not finish within {timeout} s:\n{out[-4000:]}") from None
    return subprocess.CompletedProcess(args, proc.returncode, out, "")


class StackDriver:
    """A stack of node processes plus a monitor in the test process, to act on a flight while it
    flies (swap the policy, kill a node), in a ROS domain of its own. Use as a context manager;
    always stops every node."""

    def __init__(self, stack: StackConfig) -> None:
        self.stack = stack

    def __enter__(self) -> "StackDriver":
        self.run_domain = os.environ.get("ROS_DOMAIN_ID")
        os.environ["ROS_DOMAIN_ID"] = fresh_domain()  # the nodes inherit it, rclpy.init reads it
        self.group = ProcessGroup(self.stack, node_configs(self.stack), chain_priority=self.stack.chain_priority)
        rclpy.init()
        self.monitor = Monitor(None, self.stack.record, self.stack.roles)
        self.executor = make_executor()
        self.executor.add_node(self.monitor)
        return self

    def wait(self, condition, timeout: float, what: str) -> None:
        """Spin until ``condition()``; fail with the node logs after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                logs = "\n".join(f"--- {r}\n{self.group.log_tail(r, 15)}" for r in self.group.procs)
                raise AssertionError(f"timed out waiting for {what}\n{logs}")
            self.executor.spin_once(timeout_sec=0.05)

    def sim_time(self) -> float:
        status = self.monitor.mission
        return float(status.values["time"]) if status else 0.0

    def set_policy(self, path: str | Path) -> tuple[bool, str]:
        """Set the policy node's ``policy`` parameter; (accepted, reason)."""
        client = AsyncParameterClient(self.monitor, "ds_policy")
        assert client.wait_for_services(timeout_sec=10.0), "policy node has no parameter services"
        future = client.set_parameters([Parameter("policy", value=str(path))])
        self.wait(future.done, 30.0, "the parameter service to answer")
        result = future.result().results[0]
        return result.successful, result.reason

    def kill(self, role: str) -> None:
        proc = self.group.procs[role]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)

    def __exit__(self, *exc: object) -> None:
        try:
            self.monitor.destroy_node()
        finally:
            rclpy.try_shutdown()
            self.group.stop()
            if self.run_domain is None:
                os.environ.pop("ROS_DOMAIN_ID", None)
            else:
                os.environ["ROS_DOMAIN_ID"] = self.run_domain


class Launcher:
    """``scripts/run_stack.py ARGS --out DIR`` in a session of its own; output in a file."""

    def __init__(self, work: Path, args: list[str], env: dict[str, str] | None = None) -> None:
        """Start it with ``--out work/run``, its output to ``work/launcher.out``, in ``env`` (default:
        this environment in a fresh ROS domain)."""
        self.run_dir = work / "run"
        self.log = work / "launcher.out"
        env = {**os.environ, "ROS_DOMAIN_ID": fresh_domain()} if env is None else env
        with self.log.open("w") as out:
            self.proc = subprocess.Popen([sys.executable, "scripts/run_stack.py", *args, "--out", str(self.run_dir)],
                                         cwd=REPO, stdout=out, stderr=subprocess.STDOUT, env=env,
                                         start_new_session=True)

    def output(self) -> str:
        """Everything it printed so far (stdout and stderr)."""
        return self.log.read_text(errors="replace")

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Poll ``condition()`` every 0.1 s; fail after ``timeout`` s or when the launcher ended without it."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline or self.proc.poll() is not None and not condition():
                raise AssertionError(f"no {what} within {timeout} s (launcher: {self.proc.poll()}):\n"
                                     f"{self.output()[-3000:]}")
            time.sleep(0.1)

    def sim_time(self) -> float:
        """The newest progress line's simulation time (s)."""
        times = re.findall(r"t = +([0-9.]+) s", self.output())
        return float(times[-1]) if times else 0.0

    def wait_flying(self, seconds: float = 1.0) -> None:
        """Until a progress line shows the flight past ``seconds`` s of simulation time."""
        self.wait_for(lambda: self.sim_time() > seconds, 90, f"flight past t = {seconds} s")

    def nodes(self) -> dict[str, int]:
        """role -> pid of the launcher's node processes (its children, by their module)."""
        roles = {spec.module: spec.role for spec in NODES}
        found: dict[str, int] = {}
        try:
            children = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text().split()
        except FileNotFoundError:  # the launcher is gone
            return found
        for pid in children:
            try:
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except FileNotFoundError:
                continue
            module = argv[argv.index(b"-m") + 1].decode() if b"-m" in argv else ""
            if module in roles:
                found[roles[module]] = int(pid)
        return found

    def kill_node(self, role: str) -> None:
        os.kill(self.nodes()[role], signal.SIGKILL)

    def finish(self, timeout: float) -> int:
        """Its exit code; fails if it runs longer than ``timeout`` s."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the launcher did not end within {timeout} s:\n{self.output()[-3000:]}") from None

    def close(self) -> None:
        """Whatever the test did: no process of this launch survives it."""
        pids = list(self.nodes().values()) if self.proc.poll() is None else []
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def stop_process(proc: subprocess.Popen | None, grace: float = 10.0) -> None:
    """SIGTERM ``proc`` (a node: it shuts down cleanly), SIGKILL it after ``grace`` s."""
    if proc is None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=grace)


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs (neither gone nor a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def unlocked_segments(names: set[str]) -> list[str]:
    """The Fast DDS segments and ports among ``names`` whose ``_el`` lock no live process holds."""
    zombies = []
    for name in sorted(n for n in names if n.endswith("_el")):
        try:
            fd = os.open(SHM / name, os.O_WRONLY | os.O_APPEND)  # never creates one
        except FileNotFoundError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            zombies.append(name)
        except BlockingIOError:
            pass
        finally:
            os.close(fd)
    return zombies
