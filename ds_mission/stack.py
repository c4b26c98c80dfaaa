"""Launch the autopilot stack (no ``launch`` package exists here): as separate processes or
all nodes in one process on one SingleThreadedExecutor, watch the mission, stop it cleanly.

:func:`fly` is what ``scripts/run_stack.py``, the tests and the benchmark call. Every node is
configured through its typed config (:func:`node_configs`); child processes inherit the
environment with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (set by ``import ds_msgs_py``
above) and each node sets it again itself.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ds_mission.mission_node import MissionConfig, MissionNode
from ds_mission.recorder import RecorderConfig, RecorderNode
from ds_msgs_py.node_tools import StackNode, config_arguments, config_overrides, spin_until, subscription
from ds_msgs_py.topics import (
    CORE_ROLES,
    MISSION,
    MISSION_STATUS_KEYS,
    MISSION_STATUS_NAME,
    OBSERVATION,
    POLICY,
    RECORDER,
    RECORDER_STATUS_NAME,
    RUNNING,
    SIM,
    SIM_STATUS_KEYS,
    SIM_STATUS_NAME,
    Status,
    unpack_status,
)
from ds_policy.observation_node import ObservationConfig, ObservationNode
from ds_policy.policy_file import PolicyFileError, read_metadata
from ds_policy.checkpoints import resolve_policy_file
from ds_policy.policy_node import PolicyConfig, PolicyNode
from ds_sim.sim_node import SimConfig, SimulatorNode

MODULES = {SIM: "ds_sim.sim_node", OBSERVATION: "ds_policy.observation_node", POLICY: "ds_policy.policy_node",
           MISSION: "ds_mission.mission_node", RECORDER: "ds_mission.recorder"}
NODE_CLASSES: dict[str, Callable[..., Node]] = {
    SIM: SimulatorNode, OBSERVATION: ObservationNode, POLICY: PolicyNode, MISSION: MissionNode, RECORDER: RecorderNode}


@dataclass(frozen=True)
class StackConfig:
    """One flight of the stack."""

    policy: str = "default"  # policy file, shipped name, or training checkpoint
    mode: str = "lockstep"  # lockstep | realtime
    rtf: float = 1.0  # realtime factor (realtime mode)
    seed: int = 0
    options: dict[str, Any] = field(default_factory=dict)  # env reset options (psi_t_deg, w_ref, ...)
    env: dict[str, Any] = field(default_factory=dict)  # overrides of the policy's env config (moving_target, ...)
    record: bool = True
    out: Path = Path("runs/stack")  # run directory: bag/ and logs/
    in_process: bool = False
    answer_timeout: float = 5.0  # s wall clock (lockstep: a silent policy ends the flight)
    failsafe_timeout: float = 0.3  # s simulation time
    start_timeout: float = 60.0  # s wall clock for every node to come up and match
    flight_timeout: float = 900.0  # s wall clock for the whole flight (the launcher gives up)
    threads: int = 1  # torch threads of the policy node

    @property
    def roles(self) -> tuple[str, ...]:
        return (*CORE_ROLES, RECORDER) if self.record else CORE_ROLES

    @property
    def bag_path(self) -> Path:
        return self.out / "bag"


def node_configs(stack: StackConfig) -> dict[str, Any]:
    """The typed config of every node of ``stack``."""
    try:
        policy = str(resolve_policy_file(stack.policy))  # a checkpoint is exported once, here
        env = {**read_metadata(policy)["env_config"], **stack.env}  # the policy's test env, then overrides
    except PolicyFileError as exc:
        raise SystemExit(f"cannot fly: {exc}") from None
    configs: dict[str, Any] = {
        SIM: SimConfig(mode=stack.mode, rtf=stack.rtf, failsafe_timeout=stack.failsafe_timeout,
                       answer_timeout=stack.answer_timeout, start_timeout=stack.start_timeout, roles=stack.roles),
        OBSERVATION: ObservationConfig(policy=policy, roles=stack.roles),
        POLICY: PolicyConfig(policy=policy, threads=stack.threads, roles=stack.roles),
        MISSION: MissionConfig(seed=stack.seed, options=json.dumps(stack.options), config=json.dumps(env)),
    }
    if stack.record:
        configs[RECORDER] = RecorderConfig(out=str(stack.bag_path))
    return configs


@dataclass
class FlightResult:
    """What a flight gave: the mission's verdict, timing, the simulator's counters, the bag."""

    outcome: str
    reason: str
    time: float  # s simulation time
    decisions: int
    distance: float  # m to the target at the end
    energy_gained: float  # J
    wall_s: float  # s from the first step to the outcome
    total_wall_s: float  # s including start-up and shut-down
    rtf: float  # simulated seconds per wall second while flying
    bag: Path | None
    sim: dict[str, str] = field(default_factory=dict)
    exit_codes: dict[str, int | None] = field(default_factory=dict)

    def summary(self) -> str:
        lines = [
            f"outcome       {self.outcome}" + (f" ({self.reason})" if self.reason else ""),
            f"flight time   {self.time:.2f} s ({self.decisions} decisions)",
            f"distance      {self.distance:.1f} m to the target",
            f"energy gained {self.energy_gained:+.1f} J",
            f"wall time     {self.wall_s:.2f} s flying, {self.total_wall_s:.2f} s in all",
            f"real-time     {self.rtf:.1f}x",
        ]
        if self.sim:
            lines.append(f"simulator     {self.sim.get('mode')}: deadline misses {self.sim.get('deadline_misses')}, "
                         f"failsafe engagements {self.sim.get('failsafe_engagements')}, answer latency median "
                         f"{self.sim.get('answer_ms_median')} ms, p99 {self.sim.get('answer_ms_p99')} ms")
        lines.append(f"bag           {self.bag if self.bag else '(not recorded)'}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["bag"] = str(self.bag) if self.bag else None
        return out


QUIET_AFTER_REPAIR_S = 4.0  # s without new messages after which the recorder has all it will get


class Monitor(StackNode):
    """Watches ``/ds/mission_status`` and ``/ds/sim_status`` for progress and the outcome."""

    def __init__(self, progress: Callable[[Status], None] | None, expect_recorder: bool) -> None:
        super().__init__("ds_stack_monitor")
        self.expect_recorder = expect_recorder
        self.mission: Status | None = None
        self.sim: Status | None = None
        self.recorder: Status | None = None
        self.recorder_quiet = False  # the last two recorder statuses counted the same
        self.recorder_changed_at = time.monotonic()  # when its counts last changed
        self.flying_since: float | None = None
        self.ended_at: float | None = None
        self.progress = progress
        subscription(self, "/ds/mission_status", self._on_mission)
        subscription(self, "/ds/sim_status", self._on_sim)
        subscription(self, "/ds/recorder_status", self._on_recorder)

    def _on_mission(self, msg) -> None:
        self.mission = unpack_status(msg, MISSION_STATUS_NAME, MISSION_STATUS_KEYS)
        if self.mission.values["outcome"] != RUNNING and self.ended_at is None:
            self.ended_at = time.monotonic()
        if self.progress is not None:
            self.progress(self.mission)

    def _on_sim(self, msg) -> None:
        self.sim = unpack_status(msg, SIM_STATUS_NAME, SIM_STATUS_KEYS)
        if self.sim.values["phase"] != "waiting" and self.flying_since is None:
            self.flying_since = time.monotonic()

    def _on_recorder(self, msg) -> None:
        status = unpack_status(msg, RECORDER_STATUS_NAME, ("path",))
        self.recorder_quiet = self.recorder is not None and status.values == self.recorder.values
        if not self.recorder_quiet:
            self.recorder_changed_at = time.monotonic()
        self.recorder = status

    @property
    def done(self) -> bool:
        return self.ended_at is not None

    def settled(self) -> bool:
        """The simulator reported its end and the recorder (if any) took nothing new over its
        last flush period, with every state and an observation per decision on record; or, where
        a node died and some never came, nothing new for longer than DDS's repair period (a
        reliable writer resends what a lagging reader lost on its heartbeat, every 3 s)."""
        if self.sim is None or self.sim.values["phase"] not in ("ended", "aborted"):
            return False
        if self.recorder is None:
            return not self.expect_recorder
        counts = self.recorder.values
        complete = (int(counts.get("/ds/state_vector", 0)) >= int(self.sim.values["steps"]) + 1
                    and int(counts.get("/ds/observation", 0)) >= int(self.sim.values["decisions"]))
        quiet_long = time.monotonic() - self.recorder_changed_at > QUIET_AFTER_REPAIR_S
        return self.recorder_quiet and (complete or quiet_long)


def _result(monitor: Monitor, stack: StackConfig, started: float, reason: str = "") -> FlightResult:
    values = monitor.mission.values if monitor.mission else {}
    outcome = values.get("outcome", "aborted") if monitor.done else "aborted"
    wall = (monitor.ended_at or time.monotonic()) - (monitor.flying_since or started)
    sim_time = float(values.get("time", 0.0))
    return FlightResult(
        outcome=outcome, reason=values.get("reason", "") if monitor.done else reason,
        time=sim_time, decisions=int(values.get("decisions", 0)), distance=float(values.get("distance", "nan")),
        energy_gained=float(values.get("energy_gained", "nan")), wall_s=wall,
        total_wall_s=time.monotonic() - started, rtf=sim_time / wall if wall > 0 else float("nan"),
        bag=stack.bag_path if stack.record else None, sim=dict(monitor.sim.values) if monitor.sim else {},
    )


def _settle(executor: SingleThreadedExecutor, monitor: Monitor, seconds: float = 30.0) -> None:
    """After the outcome: wait for the simulator's final status and for the recorder to catch up
    with the flight (it may lag on a busy machine; KEEP_ALL queues keep what it has not taken)."""
    if monitor.done:
        deadline = time.monotonic() + seconds
        spin_until(executor, lambda: time.monotonic() > deadline or monitor.settled())


def fly(stack: StackConfig, progress: Callable[[Status], None] | None = None) -> FlightResult:
    """Fly one mission with ``stack``; returns when it has an outcome (or gave up) and every
    node is stopped. The bag (if recording) is finalised when this returns."""
    configs = node_configs(stack)
    stack.out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    return (_fly_in_process if stack.in_process else _fly_processes)(stack, configs, progress, started)


def _fly_in_process(stack: StackConfig, configs: dict[str, Any], progress, started: float) -> FlightResult:
    rclpy.init()
    nodes: list[Node] = []
    try:
        executor = SingleThreadedExecutor()
        for role in (RECORDER, MISSION, POLICY, OBSERVATION, SIM):  # recorder first: it hears everything
            if role in configs:
                nodes.append(NODE_CLASSES[role](parameter_overrides=config_overrides(configs[role])))
        monitor = Monitor(progress, stack.record)
        nodes.append(monitor)
        for node in nodes:
            executor.add_node(node)
        deadline = started + stack.flight_timeout
        spin_until(executor, lambda: monitor.done or time.monotonic() > deadline)
        _settle(executor, monitor)
        return _result(monitor, stack, started, reason="interrupted or flight_timeout reached")
    finally:
        for node in reversed(nodes):
            closer = getattr(node, "close", None)
            if closer is not None:
                closer()
            node.destroy_node()
        rclpy.try_shutdown()


class ProcessGroup:
    """The stack's node processes; stops them with SIGINT, then SIGTERM, then SIGKILL."""

    def __init__(self, stack: StackConfig, configs: dict[str, Any]) -> None:
        self.log_dir = stack.out / "logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
        for role in (RECORDER, MISSION, POLICY, OBSERVATION, SIM):
            if role in configs:
                log = (self.log_dir / f"{role}.log").open("w")
                self.procs[role] = subprocess.Popen(
                    [sys.executable, "-m", MODULES[role], *config_arguments(configs[role])],
                    stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
                log.close()

    def dead(self) -> dict[str, int]:
        """Nodes that exited, with their exit codes."""
        return {role: p.returncode for role, p in self.procs.items() if p.poll() is not None}

    def log_tail(self, role: str, lines: int = 8) -> str:
        text = (self.log_dir / f"{role}.log").read_text(errors="replace").strip().splitlines()
        return "\n".join(text[-lines:])

    def stop(self, roles: list[str] | None = None, grace: float = 5.0) -> None:
        """Stop ``roles`` (all but the recorder first, then the recorder, when None)."""
        if roles is None:
            self.stop([r for r in self.procs if r != RECORDER], grace)
            self.stop([r for r in self.procs if r == RECORDER], 2 * grace)
            return
        running = [self.procs[r] for r in roles if self.procs[r].poll() is None]
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, grace), (signal.SIGKILL, grace)):
            for p in running:
                if p.poll() is None:
                    p.send_signal(sig)
            deadline = time.monotonic() + wait
            while any(p.poll() is None for p in running) and time.monotonic() < deadline:
                time.sleep(0.02)
            if all(p.poll() is not None for p in running):
                return

    def exit_codes(self) -> dict[str, int | None]:
        return {role: p.poll() for role, p in self.procs.items()}


def _fly_processes(stack: StackConfig, configs: dict[str, Any], progress, started: float) -> FlightResult:
    group = ProcessGroup(stack, configs)
    reason = "interrupted"
    rclpy.init()
    try:
        monitor = Monitor(progress, stack.record)
        executor = SingleThreadedExecutor()
        executor.add_node(monitor)
        deadline = started + stack.flight_timeout

        def stop_waiting() -> bool:
            nonlocal reason
            if monitor.done:
                return True
            dead = {r: c for r, c in group.dead().items() if r != RECORDER or c != 0}
            if dead and monitor.flying_since is None:
                reason = "; ".join(f"{r} exited with {c}: {group.log_tail(r, 3)}" for r, c in dead.items())
                return True
            if time.monotonic() > deadline:
                reason = f"no outcome within {stack.flight_timeout:g} s wall clock"
                return True
            return False

        spin_until(executor, stop_waiting)
        _settle(executor, monitor)
        result = _result(monitor, stack, started, reason)
        executor.remove_node(monitor)
        monitor.destroy_node()
    finally:
        rclpy.try_shutdown()
        group.stop()
    result.exit_codes = group.exit_codes()
    result.total_wall_s = time.monotonic() - started
    return result
