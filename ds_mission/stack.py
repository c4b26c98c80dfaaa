"""Launch the autopilot stack (no ``launch`` package exists here): as separate processes or
all nodes in one process on one executor, watch the mission, stop it cleanly.

:func:`fly` is what ``scripts/run_stack.py``, the tests and the benchmark call. Every node is
configured through its typed config (:func:`node_configs`); child processes inherit the
environment with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (set by ``import ds_msgs_py``
above) and each node sets it again itself.

Faults (docs/ros-stack.md, "Failure handling"): :func:`preflight` checks everything the user gave
before any process starts (:class:`StackError`); the nodes live no longer than the launcher
(their own sessions, so a terminal's Ctrl-C reaches the launcher only, and a parent-death
SIGKILL, so the launcher's death, SIGKILL included, takes them along); each run gets a ROS domain
of its own unless ``ROS_DOMAIN_ID`` is set; a node that dies ends the flight at once (after the
outcome: the outcome stands); a dead recorder's bag is repaired where it lies; the Fast DDS
shared memory that killed nodes leave is removed.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import contextlib
import ctypes
import gc
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from ds_mission import scheduling
from ds_mission.bag import BagError, repair_in_place
from ds_mission.foxglove_live import LiveConfig, LiveNode
from ds_mission.exit_codes import CANNOT_RUN, FLIGHT_FAILED, INTERRUPTED, RECORDER_DIED, SUCCESS, one_line
from ds_mission.mission_node import MissionConfig, MissionNode, plan_mission
from ds_mission.recorder import RecorderConfig, RecorderNode
from ds_msgs_py.node_tools import (
    StackNode,
    config_arguments,
    config_overrides,
    freeze_startup_objects,
    make_executor,
    ros_session,
    spin_until,
    subscription,
)
from ds_msgs_py.topics import (
    CORE_ROLES,
    LIVE,
    MISSION,
    MISSION_STATUS_KEYS,
    MISSION_STATUS_NAME,
    POLICY_STATUS_NAME,
    OBSERVATION,
    POLICY,
    RECORDER,
    RECORDER_STATUS_NAME,
    RUNNING,
    SIM,
    SIM_STATUS_KEYS,
    SIM_STATUS_NAME,
    TOPICS,
    Status,
    unpack_status,
)
from ds_msgs_py.ros_env import DOMAIN_ID, run_domain_id
from ds_policy.observation_node import ObservationConfig, ObservationNode
from ds_policy.policy_file import PolicyFileError, load_policy, read_metadata
from ds_policy.checkpoints import resolve_policy_file
from ds_policy.policy_node import PolicyConfig, PolicyNode
from ds_sim.sim_node import SimConfig, SimulatorNode

MODULES = {SIM: "ds_sim.sim_node", OBSERVATION: "ds_policy.observation_node", POLICY: "ds_policy.policy_node",
           MISSION: "ds_mission.mission_node", RECORDER: "ds_mission.recorder", LIVE: "ds_mission.foxglove_live"}
NODE_CLASSES: dict[str, Callable[..., Node]] = {
    SIM: SimulatorNode, OBSERVATION: ObservationNode, POLICY: PolicyNode, MISSION: MissionNode, RECORDER: RecorderNode,
    LIVE: LiveNode}
NODE_NAMES = {SIM: "simulator", OBSERVATION: "observation builder", POLICY: "policy", MISSION: "mission",
              RECORDER: "recorder", LIVE: "Foxglove live view"}
START_ORDER = (LIVE, RECORDER, MISSION, POLICY, OBSERVATION, SIM)  # listeners first: they hear everything
BYSTANDERS = (RECORDER, LIVE)  # their death is a fault of the run, not the end of the flight
INTERRUPTED_REASON = "interrupted"
FASTDDS_TOOL = Path(sys.prefix) / "tools" / "fastdds" / "fastdds.py"  # what the venv's bin/fastdds runs


class StackError(ValueError):
    """What the user gave cannot fly (one line saying why); nothing was started."""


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
    domain_id: int | None = None  # ROS domain of the run; None: ROS_DOMAIN_ID, else a fresh one (run_domain_id)
    without: tuple[str, ...] = ()  # roles of the flight that run elsewhere (hardware in the loop): not started here
    live: bool = False  # serve the flight to Foxglove (ds_mission.foxglove_live)
    live_port: int = 8765
    swaps: tuple[tuple[float, str], ...] = ()  # (sim time s, policy): set the policy node's file when t >= T
    # realtime mode: SCHED_FIFO priority of the simulator, observation builder and policy where the
    # system permits it (ds_mission.scheduling); 0: normal scheduling
    realtime_priority: int = 40

    @property
    def chain_priority(self) -> int:
        """The SCHED_FIFO priority the critical chain gets in this flight (0: none)."""
        if self.mode != "realtime" or self.realtime_priority <= 0 or not scheduling.allowed(self.realtime_priority):
            return 0
        return self.realtime_priority

    @property
    def roles(self) -> tuple[str, ...]:
        """The nodes present, whose subscriptions every publisher waits for before the flight."""
        return (*CORE_ROLES, *((RECORDER,) if self.record else ()), *((LIVE,) if self.live else ()))

    @property
    def bag_path(self) -> Path:
        return self.out / "bag"


def node_configs(stack: StackConfig) -> dict[str, Any]:
    """The typed config of every node of ``stack`` (:class:`StackError` for a policy file that
    cannot be read)."""
    try:
        policy = str(resolve_policy_file(stack.policy))  # a checkpoint is exported once, here
        env = {**read_metadata(policy)["env_config"], **stack.env}  # the policy's test env, then overrides
    except PolicyFileError as exc:
        raise StackError(f"cannot fly: {exc}") from None
    configs: dict[str, Any] = {
        SIM: SimConfig(mode=stack.mode, rtf=stack.rtf, failsafe_timeout=stack.failsafe_timeout,
                       answer_timeout=stack.answer_timeout, start_timeout=stack.start_timeout, roles=stack.roles),
        OBSERVATION: ObservationConfig(policy=policy, roles=stack.roles),
        POLICY: PolicyConfig(policy=policy, threads=stack.threads, roles=stack.roles),
        MISSION: MissionConfig(seed=stack.seed, options=json.dumps(stack.options), config=json.dumps(env),
                               roles=stack.roles),
    }
    if stack.record:
        configs[RECORDER] = RecorderConfig(out=str(stack.bag_path))
    if stack.live:
        configs[LIVE] = LiveConfig(port=stack.live_port)
    return configs


def started_here(stack: StackConfig, configs: dict[str, Any]) -> list[str]:
    """The roles this launcher starts, in start order (those ``without`` run elsewhere)."""
    return [role for role in START_ORDER if role in configs and role not in stack.without]


def check_out(out: Path) -> None:
    """Refuse a run directory that holds a run already (``bag/`` or ``logs/``: never overwritten)
    or that cannot be written (read-only file system, no permission, a file in the way)."""
    if out.exists() and not out.is_dir():
        raise StackError(f"--out {out} exists and is not a directory")
    taken = [name for name in ("bag", "logs") if (out / name).exists()]
    if taken:
        raise StackError(f"--out {out} already holds a run ({' and '.join(taken)}); give a new directory")
    existing = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise StackError(f"--out {out} cannot be written ({existing} is not a writable directory)")


def preflight(stack: StackConfig) -> dict[str, Any]:
    """Check everything ``stack`` holds before any process starts and return :func:`node_configs`:
    the launcher's and the simulator's numbers, the run directory (:func:`check_out`), the policy
    file (loaded and run on its probe, as the policy node will) and the mission (recreated as the
    mission node will, so the env's own rules refuse NaN, w_ref < 0, N < 1 and unknown options);
    last, it creates the run directory. Raises :class:`StackError` with the reason."""
    if not isinstance(stack.options, dict) or not isinstance(stack.env, dict):
        raise StackError("the reset options and env overrides must be JSON objects (dicts)")
    if not (math.isfinite(stack.flight_timeout) and stack.flight_timeout > 0) or stack.threads < 1:
        raise StackError(f"flight_timeout must be > 0 s and threads >= 1, got {stack.flight_timeout}, {stack.threads}")
    if not 0 <= stack.realtime_priority <= 99:
        raise StackError(f"--realtime-priority is a SCHED_FIFO priority in 0..99 (0: none), got {stack.realtime_priority}")
    unknown = sorted(set(stack.without) - set(CORE_ROLES))
    if unknown:
        raise StackError(f"--without takes roles of the flight {list(CORE_ROLES)}, got {unknown}")
    if stack.without and stack.in_process:
        raise StackError("--without runs nodes elsewhere: it needs separate processes, not --in-process")
    for at, candidate in stack.swaps:
        if not (math.isfinite(at) and at >= 0):
            raise StackError(f"--swap-at times are sim seconds >= 0, got {at}")
        try:
            load_policy(resolve_policy_file(candidate))
        except PolicyFileError as exc:
            raise StackError(f"--swap-at {at:g}:{candidate}: {exc}") from None
    check_out(stack.out)
    configs = node_configs(stack)
    try:
        configs[SIM].validate()
    except ValueError as exc:
        raise StackError(str(exc)) from None
    try:
        load_policy(configs[POLICY].policy)
    except PolicyFileError as exc:
        raise StackError(f"cannot fly: {exc}") from None
    try:
        plan_mission(configs[MISSION])
    except ValueError as exc:
        raise StackError(f"the mission is refused: {exc}") from None
    try:  # last: a refused run leaves no directory behind
        stack.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StackError(f"--out {stack.out} cannot be created: {exc}") from None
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
    faults: list[str] = field(default_factory=list)  # nodes that died before the launcher stopped them, repairs
    recorder_died: bool = False
    domain_id: int | None = None  # the ROS domain the run flew in
    swaps: list[dict[str, Any]] = field(default_factory=list)  # --swap-at: asked, answered, from which time
    realtime_priority: int = 0  # SCHED_FIFO priority the realtime chain ran at (0: normal scheduling)

    def exit_code(self) -> int:
        """The run's exit code (:mod:`ds_mission.exit_codes`)."""
        if self.outcome == "aborted":
            return INTERRUPTED if self.reason == INTERRUPTED_REASON else CANNOT_RUN
        if self.recorder_died:
            return RECORDER_DIED
        return SUCCESS if self.outcome == "success" else FLIGHT_FAILED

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
        lines += [f"fault         {fault}" for fault in self.faults]
        lines += [f"policy swap   at t = {w['asked_at']:.2f} s: {w['policy']} "
                  + (f"accepted, flies the decisions after t = {w['flies_after']:.2f} s" if w["accepted"]
                     else f"refused ({w['reason']})") for w in self.swaps]
        if self.sim.get("mode") == "realtime":
            lines.append("scheduling    " + (f"SCHED_FIFO {self.realtime_priority} for simulator, observation, policy"
                                           if self.realtime_priority else
                                           "normal (SCHED_FIFO off or not permitted: docs/ros-stack.md, 'The deadline')"))
        if self.domain_id is not None:
            lines.append(f"ROS domain    {self.domain_id}")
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
        self.expect_recorder = expect_recorder  # False once the recorder died: nothing to wait for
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
        subscription(self, "/ds/policy_status", self._on_policy)
        self.swapped_after: dict[str, float] = {}  # policy file -> sim time after which it flies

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

    def _on_policy(self, msg) -> None:
        status = unpack_status(msg, POLICY_STATUS_NAME, ("event", "policy"))
        if status.values["event"] == "swapped":
            self.swapped_after[status.values["policy"]] = float(status.values.get("answered_until", "nan"))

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
        last flush period, with every state, an observation per decision, the policy's answer
        (action and latency) to every recorded observation and the mission node's energy of every
        decision point on record (the mission node is outside the lockstep loop and may lag behind
        the flight on a busy machine; a reliable writer's lost samples come back only on its next
        heartbeat: under load the bag lacked the last 28 actions of a flight); or, where
        a node died and some never came, nothing new for longer than DDS's repair period (a
        reliable writer resends what a lagging reader lost on its heartbeat, every 3 s)."""
        if self.sim is None or self.sim.values["phase"] not in ("ended", "aborted"):
            return False
        if not self.expect_recorder:
            return True
        if self.recorder is None:
            return False
        counts = self.recorder.values
        decisions = int(self.sim.values["decisions"])
        count = {name: int(counts.get(name, 0)) for name in
                 ("/ds/state_vector", "/ds/observation", "/ds/action", "/ds/policy_latency", "/ds/energy")}
        complete = (count["/ds/state_vector"] >= int(self.sim.values["steps"]) + 1
                    and count["/ds/observation"] >= decisions
                    and count["/ds/action"] >= count["/ds/observation"]
                    and count["/ds/policy_latency"] >= count["/ds/action"]
                    and count["/ds/energy"] >= decisions + 1)
        quiet_long = time.monotonic() - self.recorder_changed_at > QUIET_AFTER_REPAIR_S
        return self.recorder_quiet and (complete or quiet_long)


class PolicySwapper:
    """``--swap-at T:FILE``: once the mission status reports sim time >= T, set the policy node's
    ``policy`` parameter to FILE (a real parameter client, as ``scripts/swap_policy.py``); the
    policy node's answer and ``/ds/policy_status`` (``answered_until``) say which decisions the
    new file flies. Times are as the launcher learns them (the mission status of every
    ``status_period`` decisions), so a swap lands at the first decision boundary after that."""

    def __init__(self, monitor: Monitor, swaps: tuple[tuple[float, str], ...]) -> None:
        self.monitor = monitor
        self.pending = sorted(swaps)
        self.asked: list[tuple[dict[str, Any], Any]] = []  # (record, future)
        self.client = AsyncParameterClient(monitor, "ds_policy") if swaps else None

    def poll(self) -> bool:
        """Ask for the swaps that are due (False: the caller goes on waiting)."""
        status = self.monitor.mission
        now = float(status.values["time"]) if status else -1.0
        while self.pending and now >= self.pending[0][0] and self.client is not None:
            at, candidate = self.pending.pop(0)
            file = str(resolve_policy_file(candidate))
            future = self.client.set_parameters([Parameter("policy", value=file)])
            self.asked.append(({"at": at, "asked_at": now, "policy": candidate, "file": file}, future))
        return False

    @staticmethod
    def _answer(future: Any) -> Any:
        """The policy node's ``SetParametersResult`` for one swap, or None while it has not answered."""
        return future.result().results[0] if future.done() else None

    def settled(self) -> bool:
        """Every swap asked for has its answer, and each accepted one its ``/ds/policy_status``
        (a swap asked for late in a fast lockstep flight may be answered after the outcome)."""
        answers = [(record, self._answer(future)) for record, future in self.asked]
        return all(answer is not None and (not answer.successful or record["file"] in self.monitor.swapped_after)
                   for record, answer in answers)

    def report(self) -> list[dict[str, Any]]:
        """One record per swap asked for: accepted or refused (with the node's reason), and the sim
        time after which the new file flies (from ``/ds/policy_status``)."""
        out = []
        for record, future in self.asked:
            answer = self._answer(future)
            flies_after = self.monitor.swapped_after.get(record["file"], float("nan"))
            out.append({**record, "accepted": bool(answer and answer.successful),
                        "reason": answer.reason if answer else "no answer from the policy node",
                        "flies_after": flies_after})
        for at, candidate in self.pending:
            out.append({"at": at, "asked_at": float("nan"), "policy": candidate, "file": "", "accepted": False,
                        "reason": "the flight ended before this time", "flies_after": float("nan")})
        return out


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


def _settle(executor: Executor, monitor: Monitor, swapper: PolicySwapper,
            give_up: Callable[[], bool] = lambda: False, seconds: float = 30.0) -> None:
    """After the outcome: wait for the simulator's final status, for the recorder to catch up
    with the flight (it may lag on a busy machine; KEEP_ALL queues keep what it has not taken)
    and for the answers to the swaps asked for, at most ``seconds`` s, or until ``give_up()``
    (the simulator died)."""
    if monitor.done:
        deadline = time.monotonic() + seconds
        spin_until(executor, lambda: time.monotonic() > deadline or monitor.settled() and swapper.settled()
                   or give_up())


def fly(stack: StackConfig, progress: Callable[[Status], None] | None = None,
        configs: dict[str, Any] | None = None) -> FlightResult:
    """Fly one mission with ``stack``; returns when it has an outcome (or gave up) and every
    node is stopped. The bag (if recording) is finalised when this returns. ``configs`` are what
    :func:`preflight` returned (``None``: it is called here); :class:`StackError` if it refuses.

    The nodes die with the thread that calls this (parent-death signal): call it from a thread
    that outlives the flight."""
    configs = preflight(stack) if configs is None else configs
    domain_id = run_domain_id()[0] if stack.domain_id is None else stack.domain_id
    started = time.monotonic()
    chain = stack.chain_priority  # asks the kernel: once per flight
    result = (_fly_in_process if stack.in_process else _fly_processes)(stack, configs, progress, started, domain_id,
                                                                       chain)
    result.domain_id = domain_id
    result.realtime_priority = chain
    return result


def _fly_in_process(stack: StackConfig, configs: dict[str, Any], progress: Callable[[Status], None] | None,
                    started: float, domain_id: int, chain: int) -> FlightResult:
    with scheduling.realtime_thread(chain) if chain else contextlib.nullcontext(), ros_session(domain_id=domain_id):
        return _fly_nodes_here(stack, configs, progress, started)


def _fly_nodes_here(stack: StackConfig, configs: dict[str, Any], progress: Callable[[Status], None] | None,
                    started: float) -> FlightResult:
    nodes: list[Node] = []
    try:
        executor = make_executor()
        for role in started_here(stack, configs):
            nodes.append(NODE_CLASSES[role](parameter_overrides=config_overrides(configs[role])))
        monitor = Monitor(progress, stack.record)
        swapper = PolicySwapper(monitor, stack.swaps)
        nodes.append(monitor)
        for node in nodes:
            executor.add_node(node)
        freeze_startup_objects()
        deadline = started + stack.flight_timeout
        spin_until(executor, lambda: swapper.poll() or monitor.done or time.monotonic() > deadline)
        timed_out = time.monotonic() > deadline  # else an interrupt (SIGINT/SIGTERM: a stop request)
        _settle(executor, monitor, swapper)
        result = _result(monitor, stack, started, reason=f"no outcome within {stack.flight_timeout:g} s wall clock"
                         if timed_out else INTERRUPTED_REASON)
        result.swaps = swapper.report()
        return result
    finally:
        for node in reversed(nodes):
            closer = getattr(node, "close", None)
            if closer is not None:
                closer()
            node.destroy_node()
        gc.unfreeze()  # this process goes on (tests, benchmarks): what the flight froze is collectable again


_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_LIBC = ctypes.CDLL(None, use_errno=True)


def _die_with(launcher_pid: int, priority: int = 0) -> Callable[[], None]:
    """A ``preexec_fn`` that makes the child die (SIGKILL) with the launcher thread that starts it
    (``prctl(PR_SET_PDEATHSIG)``, Linux; kept across exec, so across the wheels' re-exec too); a
    child whose launcher died before that took hold exits at once. ``priority`` > 0: the child
    runs under SCHED_FIFO at that priority (:mod:`ds_mission.scheduling`)."""
    def preexec() -> None:
        if priority:
            scheduling.become_realtime(priority)
        _LIBC.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != launcher_pid:
            os._exit(1)
    return preexec


def how_it_ended(code: int) -> str:
    """A process's exit status in words: ``signal 9`` or ``exit code 1``."""
    return f"signal {-code}" if code < 0 else f"exit code {code}"


REALTIME_CHAIN = (SIM, OBSERVATION, POLICY)  # the nodes a decision's deadline waits on


class ProcessGroup:
    """The stack's node processes, each in a session of its own (a terminal's Ctrl-C reaches the
    launcher only, which stops them in order) and killed by the kernel when the launcher dies; in
    ROS domain ``domain_id`` (``None``: the inherited environment's). Stops them with SIGINT, then
    SIGTERM, then SIGKILL."""

    def __init__(self, stack: StackConfig, configs: dict[str, Any], domain_id: int | None = None,
                 chain_priority: int = 0) -> None:
        self.log_dir = stack.out / "logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.stopping: set[str] = set()  # roles the launcher has begun to stop
        self.deaths: dict[str, int] = {}  # role -> exit code of each node that exited before that
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
        if domain_id is not None:
            env[DOMAIN_ID] = str(domain_id)
        for role in started_here(stack, configs):
            log = (self.log_dir / f"{role}.log").open("x")  # a run's logs are never overwritten
            self.procs[role] = subprocess.Popen(
                [sys.executable, "-m", MODULES[role], *config_arguments(configs[role])],
                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                preexec_fn=_die_with(os.getpid(), chain_priority if role in REALTIME_CHAIN else 0))
            log.close()

    def died(self) -> dict[str, int]:
        """Nodes that exited before the launcher began to stop them, with their exit codes."""
        for role, p in self.procs.items():
            if role not in self.stopping and role not in self.deaths and p.poll() is not None:
                self.deaths[role] = p.returncode
        return dict(self.deaths)

    def death_report(self, roles: dict[str, int], log_lines: int) -> str:
        """``simulator node died (signal 9)`` for each of ``roles`` (role -> exit code), with the
        last ``log_lines`` lines of the log of each that exited by itself."""
        parts = []
        for role, code in roles.items():
            tail = self.log_tail(role, log_lines) if code >= 0 and log_lines else ""
            parts.append(f"{NODE_NAMES[role]} node died ({how_it_ended(code)})" + (f": {one_line(tail)}" if tail else ""))
        return "; ".join(parts)

    def log_tail(self, role: str, lines: int = 8) -> str:
        text = (self.log_dir / f"{role}.log").read_text(errors="replace").strip().splitlines()
        return "\n".join(text[-lines:])

    def stop(self, roles: list[str] | None = None, grace: float = 5.0) -> None:
        """Stop ``roles`` (all but the recorder first, then the recorder, when None)."""
        if roles is None:
            self.stop([r for r in self.procs if r not in BYSTANDERS], grace)
            self.stop([r for r in self.procs if r in BYSTANDERS], 2 * grace)
            return
        self.died()
        self.stopping.update(roles)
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

    def clean_shared_memory(self) -> None:
        """After a node was killed (it cannot unlink its Fast DDS segments): ``fastdds shm clean``,
        which removes only segments and ports whose lock no live process holds."""
        if any(code is not None and code < 0 for code in self.exit_codes().values()) and FASTDDS_TOOL.exists():
            subprocess.run([sys.executable, str(FASTDDS_TOOL), "shm", "clean"], capture_output=True, timeout=60)

    def exit_codes(self) -> dict[str, int | None]:
        return {role: p.poll() for role, p in self.procs.items()}


def _repair_bag(stack: StackConfig) -> str:
    """What became of the bag a dead recorder left: repaired where it lies, or why not."""
    try:
        counts = repair_in_place(stack.bag_path, TOPICS)
    except BagError as exc:
        return f"no bag to repair: {exc}"
    return f"bag repaired from its MCAP file: {sum(counts.values())} messages kept"


def _fly_processes(stack: StackConfig, configs: dict[str, Any], progress: Callable[[Status], None] | None,
                   started: float, domain_id: int, chain: int) -> FlightResult:
    reason = INTERRUPTED_REASON
    with ros_session(domain_id=domain_id):  # first: a Ctrl-C while the nodes start is a stop request too
        group = ProcessGroup(stack, configs, domain_id, chain)
        try:
            monitor = Monitor(progress, stack.record)
            swapper = PolicySwapper(monitor, stack.swaps)
            executor = make_executor()
            executor.add_node(monitor)
            deadline = started + stack.flight_timeout

            def stop_waiting() -> bool:
                nonlocal reason
                swapper.poll()
                died = group.died()
                if RECORDER in died:
                    monitor.expect_recorder = False  # in flight: it goes on; the launcher repairs the bag
                if monitor.done:
                    return True
                dead = {r: c for r, c in died.items() if r not in BYSTANDERS or not monitor.flying_since}
                if dead:  # before the flight: with the tail of its log (why it did not start)
                    reason = group.death_report(dead, 0 if monitor.flying_since else 3)
                    return True
                if time.monotonic() > deadline:
                    reason = f"no outcome within {stack.flight_timeout:g} s wall clock"
                    return True
                return False

            spin_until(executor, stop_waiting)
            _settle(executor, monitor, swapper, give_up=lambda: SIM in group.died())
            result = _result(monitor, stack, started, reason)
            result.swaps = swapper.report()
            executor.remove_node(monitor)
            monitor.destroy_node()
        finally:
            group.stop()
            group.clean_shared_memory()
    died = group.died()
    result.exit_codes = group.exit_codes()
    result.faults = [group.death_report({r: c}, 0) for r, c in died.items()]
    if RECORDER in died:
        result.recorder_died = True
        result.faults.append(_repair_bag(stack))
    result.total_wall_s = time.monotonic() - started
    return result
