"""Simulator node: the Gymnasium env's physics (:class:`ds_sim.batch.SoaringBatch`) as a ROS 2 node.

Publishes ``/clock``, ``/ds/state``, ``/ds/state_vector``, ``/ds/wind`` and ``/ds/wind_gradient``
after every t_sim physics step (~14.75 ms of simulation time), and ``/ds/sim_status``. Flies the
mission of ``/ds/mission`` with the actions of ``/ds/action`` (phi rad, C_L), held between
decisions (zero-order hold over k = 4 steps).

Timing modes:

- ``lockstep`` (default): decision k is flown as soon as the action answering it (stamp = the
  decision's time) arrives, so a flight is deterministic and equals the env's flight for the same
  seed and policy. If no answer comes within ``answer_timeout`` wall-clock seconds
  (``start_timeout`` for the first decision), the flight ends with that reason instead of hanging.
- ``realtime``: one physics step per wall-clock tick of t_sim / ``rtf``, the clock started by the
  answer to the reset state. The action answering decision k must arrive before the decision's
  first step; a late one counts as a deadline miss and the held command flies on (the late
  command is held from the next decision).

Failsafe: when the newest valid action answers a decision more than ``failsafe_timeout`` seconds
of simulation time old, the node flies the fallback law (wings level, C_L = C_L* of best glide),
reports ``autopilot=failsafe`` on ``/ds/sim_status`` (the mission node relays it on the mission
status) and hands back to the policy with its next timely answer. Actions that are malformed or
out of limits are refused (logged, counted) and count as missing.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import math
import time
from dataclasses import dataclass
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from ds_msgs_py.ledger import Ledger
from ds_msgs_py.node_tools import (RefusedInput, StackNode, StartGate, declare_config, node_arguments, run_node,
                                   subscription)
from ds_msgs_py.status import ABORTED, ENDED, FLYING, SIM_FINAL_PHASES, WAITING
from ds_msgs_py.topics import (
    CORE_ROLES,
    POLICY,
    SIM,
    MessageError,
    StateSample,
    pack_clock,
    pack_odometry,
    pack_state_vector,
    pack_vector,
    stamp_ns,
    to_stamp,
    unpack_action,
    unpack_mission,
)
from ds_sim.actions import ActionMap
from ds_sim.batch import SoaringBatch
from ds_sim.command_line import fail
from ds_sim.config import EnvConfig

LOCKSTEP, REALTIME = "lockstep", "realtime"


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the simulator node (ROS parameters of the same names)."""

    mode: str = LOCKSTEP  # lockstep | realtime
    rtf: float = 1.0  # realtime: simulated seconds per wall-clock second
    failsafe_timeout: float = 0.3  # s of simulation time without a fresh valid action -> fallback law
    answer_timeout: float = 5.0  # s wall clock: lockstep gives up on a silent policy after this
    start_timeout: float = 60.0  # s wall clock to get the mission and every subscriber matched
    roles: tuple[str, ...] = CORE_ROLES  # nodes present in the stack (whose subscriptions to wait for)

    def validate(self) -> None:
        if self.mode not in (LOCKSTEP, REALTIME):
            raise ValueError(f"mode must be {LOCKSTEP!r} or {REALTIME!r}, got {self.mode!r}")
        for name in ("rtf", "failsafe_timeout", "answer_timeout", "start_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


def warm_up(config: EnvConfig) -> None:
    """Fly one decision of a scratch batch of ``config``: the first call of the compiled kernel
    loads (or compiles) it, ~0.1-0.5 s that must not fall inside the flight."""
    scratch = SoaringBatch(config, 1)
    scratch.seed([0])
    scratch.reset_slots(np.array([0]), None)
    scratch.set_physical_controls(np.array([0.0]), np.array([config.glider.cl_best_glide]))
    scratch.begin_decision()
    for _ in range(config.glider.steps_per_decision):
        scratch.physics_step()
    scratch.finish_decision()


class SimulatorNode(StackNode):
    """One episode of :class:`SoaringBatch` driven by ``/ds/action``; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("ds_sim", **node_kwargs)
        self.cfg = declare_config(self, SimConfig)
        try:
            self.cfg.validate()
        except ValueError as exc:
            raise RefusedInput(exc) from None
        self.ledger = Ledger(self, SIM)
        self.pubs = {name: self.ledger.publisher(name)
                     for name in ("/clock", "/ds/state", "/ds/state_vector", "/ds/wind", "/ds/wind_gradient")}
        self.gate = StartGate(self.pubs, self.cfg.roles)
        subscription(self, "/ds/mission", self._on_mission)
        self.action_sub = subscription(self, "/ds/action", self._on_action)
        self.batch: SoaringBatch | None = None
        self.phase = WAITING
        self.reason = ""
        self.outcome = ""
        self.step = 0
        self.decisions = 0
        self.deadline_misses = 0
        self.rejected = 0
        self.failsafe_engagements = 0
        self.autopilot = "policy"
        self.answer_wall_s: list[float] = []  # decision state published -> its action received
        self._created = time.monotonic()
        self._asked_at = 0.0  # wall clock when the current decision's state went out
        self._asked_stamp = -1  # its stamp (ns): the stamp of the action that answers it
        self._answer: tuple[int, np.ndarray] | None = None  # newest valid (stamp ns, (phi rad, C_L))
        self._watchdog = self.create_timer(0.05, self._check)
        self._ticker = None
        zero = StateSample(np.zeros(6), 0.0, 0.0, 0.0, 0)
        self._messages = {"/clock": pack_clock(0.0), "/ds/state": pack_odometry(zero), "/ds/wind": pack_vector(0, 0, 0),
                          "/ds/wind_gradient": pack_vector(0, 0, 0), "/ds/state_vector": pack_state_vector(zero)}
        self._publish_status()

    # ------------------------------------------------------------------ set-up
    def _on_mission(self, msg) -> None:
        if self.batch is not None:
            return
        try:
            mission = unpack_mission(msg)
            config = EnvConfig.from_dict(mission.config)
            batch = SoaringBatch(config, 1)
            batch.seed([mission.seed])
            batch.reset_slots(np.array([0]), mission.options or None)
            warm_up(config)
        except (MessageError, ValueError, TypeError) as exc:
            self._abort(f"unusable mission: {exc}")
            return
        self.batch = batch
        g = config.glider
        self.k = g.steps_per_decision
        self.action_map = ActionMap.from_glider(g)
        self.fallback = np.array([0.0, g.cl_best_glide])  # (phi rad, C_L)
        self.held = np.array([batch.episodes.bank[0], batch.episodes.lift_coefficient[0]])
        self.last_fresh = 0.0  # s: decision time answered by the newest valid action
        self.get_logger().info(
            f"mission {mission.episode} (seed {mission.seed}): {self.cfg.mode}"
            + (f" at RTF {self.cfg.rtf:g}" if self.cfg.mode == REALTIME else "")
            + f", t_sim = {g.t_sim * 1e3:.2f} ms, k = {self.k}")

    def _check(self) -> None:
        """Wall-clock watchdog: start the flight once everything matched; lockstep timeouts."""
        now = time.monotonic()
        if self.phase == WAITING:
            if self.batch is not None and self.gate.check() and self._policy_matched():
                self._start()
            elif now - self._created > self.cfg.start_timeout:
                what = "no mission on /ds/mission" if self.batch is None else \
                    "unmatched: " + ", ".join(self.gate.missing() or ["/ds/action has no publisher"])
                self._abort(f"could not start within {self.cfg.start_timeout:g} s ({what})")
        elif self.phase == FLYING and self._waiting_for_answer() and now - self._asked_at > self._answer_limit():
            self._abort(f"policy silent: no valid action for decision {self.decisions} "
                        f"(t = {self.batch.episodes.time[0]:.3f} s) within {self.cfg.answer_timeout:g} s wall clock")

    def _answer_limit(self) -> float:
        """s wall clock to wait for the current decision's action: ``answer_timeout``, but
        ``start_timeout`` for the first decision (its answer includes the last matching and the
        policy's first, slowest inference: on a loaded machine seconds)."""
        return self.cfg.answer_timeout if self.decisions > 0 else max(self.cfg.answer_timeout, self.cfg.start_timeout)

    def _policy_matched(self) -> bool:
        return POLICY not in self.cfg.roles or self.action_sub.get_publisher_count() > 0

    def _start(self) -> None:
        """Send the reset state. Realtime starts its clock with the first answer: only then is the
        whole chain (observation builder, policy, their subscribers) known to be up."""
        self.phase = FLYING
        self._publish_step()
        self._ask()
        self._publish_status()

    def _waiting_for_answer(self) -> bool:
        return self.cfg.mode == LOCKSTEP or self._ticker is None

    # ------------------------------------------------------------------ actions
    def _ask(self) -> None:
        """The state that starts a decision just went out: wait for the action stamped with it."""
        self._asked_stamp = stamp_ns(to_stamp(float(self.batch.episodes.time[0])))
        self._asked_at = time.monotonic()

    def _on_action(self, msg) -> None:
        if self.phase != FLYING:
            return
        try:
            stamp, bank, lift = unpack_action(msg)
            beyond = self.action_map.beyond_limits(bank, lift)
            if beyond:
                raise MessageError(f"/ds/action: {beyond}")
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"action refused, holding the previous command: {exc}")
            return
        if self._answer is not None and stamp < self._answer[0]:
            return  # older than what we hold
        self._answer = (stamp, np.array([bank, lift]))
        if stamp == self._asked_stamp:
            self.answer_wall_s.append(time.monotonic() - self._asked_at)
            if self.cfg.mode == LOCKSTEP:
                self._fly_decision()
            elif self._ticker is None:
                self._ticker = self.create_timer(self.batch.glider.t_sim / self.cfg.rtf, self._tick)

    def _controls(self) -> np.ndarray:
        """(phi rad, C_L) for the decision that starts now: the policy's timely answer, else the
        held command, else (after ``failsafe_timeout``) the fallback law."""
        now = float(self.batch.episodes.time[0])
        timely = self._answer is not None and self._answer[0] == self._asked_stamp
        if self._answer is not None:  # the newest valid command is the one held
            self.held, self.last_fresh = self._answer[1], self._answer[0] * 1e-9
        if not timely:
            self.deadline_misses += 1
        if timely or now - self.last_fresh <= self.cfg.failsafe_timeout:
            self._set_autopilot("policy", now)
            return self.held
        self._set_autopilot("failsafe", now)
        return self.fallback

    def _set_autopilot(self, who: str, now: float) -> None:
        if who == self.autopilot:
            return
        self.autopilot = who
        if who == "failsafe":
            self.failsafe_engagements += 1
            self.get_logger().warning(
                f"failsafe at t = {now:.3f} s: no fresh action for {now - self.last_fresh:.3f} s; "
                f"flying wings level at C_L* = {self.batch.glider.cl_best_glide:.3f}")
        else:
            self.get_logger().info(f"policy back in control at t = {now:.3f} s")
        self._publish_status()

    # ------------------------------------------------------------------ stepping
    def _begin(self) -> None:
        bank, lift_coefficient = self._controls()
        self.batch.set_physical_controls(np.array([bank]), np.array([lift_coefficient]))
        self.batch.begin_decision()

    def _physics_step(self) -> None:
        self.batch.physics_step()
        self.step += 1
        self._publish_step()

    def _finish(self) -> None:
        result = self.batch.finish_decision()
        self.decisions += 1
        if result["terminated"][0] or result["truncated"][0]:
            info = result["info"]
            self.outcome = str(info["outcome"][0])
            self._end(ENDED, f"{self.outcome}" + (f": {info['crash_reason'][0]}" if info["crash_reason"][0] else ""))
        else:
            self._ask()

    def _fly_decision(self) -> None:
        """Lockstep: the whole decision at once with the answer just received."""
        self._begin()
        for _ in range(self.k):
            self._physics_step()
        self._finish()

    def _tick(self) -> None:
        """Realtime: one physics step per timer tick."""
        if self.phase != FLYING:
            return
        if self.step % self.k == 0:
            self._begin()
        self._physics_step()
        if self.step % self.k == 0:
            self._finish()

    def _publish_step(self) -> None:
        """The step's five messages, each packed into the topic's one reused message and only for
        topics somebody listens to (no recorder: /clock and /ds/state are not built at all)."""
        b = self.batch.episodes
        t = float(b.time[0])
        sample = StateSample(b.state[:, 0], float(b.bank[0]), float(b.lift_coefficient[0]), t, self.step)
        w, m = self.batch.wind, self._messages
        for name, pack in (("/clock", lambda: pack_clock(t, m["/clock"])),
                           ("/ds/state", lambda: pack_odometry(sample, m["/ds/state"])),
                           ("/ds/wind", lambda: pack_vector(t, w.wx[0], w.wy[0], into=m["/ds/wind"])),
                           ("/ds/wind_gradient", lambda: pack_vector(t, w.dz_x[0], w.dz_y[0],
                                                                     into=m["/ds/wind_gradient"])),
                           ("/ds/state_vector", lambda: pack_state_vector(sample, m["/ds/state_vector"]))):
            pub = self.pubs[name]
            if pub.get_subscription_count():
                pub.publish(pack())

    # ------------------------------------------------------------------ ending
    def _abort(self, reason: str) -> None:
        self.get_logger().error(f"flight aborted: {reason}")
        self._end(ABORTED, reason)

    def _end(self, phase: str, reason: str) -> None:
        self.phase, self.reason = phase, reason
        if self._ticker is not None:
            self._ticker.cancel()
        self._watchdog.cancel()
        if phase == ENDED:
            self.get_logger().info(f"flight ended after {self.decisions} decisions: {reason}")
        self._publish_status()

    def answer_latency(self) -> dict[str, float]:
        """Median and p99 (ms) of state-out -> action-in over the flight's decisions."""
        if not self.answer_wall_s:
            return {"answer_ms_median": math.nan, "answer_ms_p99": math.nan}
        ms = np.asarray(self.answer_wall_s) * 1e3
        return {"answer_ms_median": float(np.median(ms)), "answer_ms_p99": float(np.percentile(ms, 99))}

    def _publish_status(self) -> None:
        level = {WAITING: DiagnosticStatus.OK, FLYING: DiagnosticStatus.OK, ENDED: DiagnosticStatus.OK,
                 ABORTED: DiagnosticStatus.ERROR}[self.phase]
        if self.autopilot == "failsafe" and self.phase == FLYING:
            level = DiagnosticStatus.WARN
        values = {"phase": self.phase, "mode": self.cfg.mode, "autopilot": self.autopilot,
                  "decisions": self.decisions, "steps": self.step, "deadline_misses": self.deadline_misses,
                  "rejected_actions": self.rejected, "failsafe_engagements": self.failsafe_engagements,
                  "reason": self.reason, "outcome": self.outcome, "time": 0.0 if self.batch is None else
                  float(self.batch.episodes.time[0]), **{k: f"{v:.4f}" for k, v in self.answer_latency().items()}}
        message = self.reason or f"{self.phase}, autopilot: {self.autopilot}"
        self.ledger.publish_status(level, message, values, final=self.phase in SIM_FINAL_PHASES)


def main(args: list[str] | None = None) -> int:
    """``ds-sim-node [--mode realtime --rtf 2.0 ...] [--discovery subnet] [--peers HOST,...]`` (or ``--ros-args -p ...``)"""
    return run_node(SimulatorNode, node_arguments(args, SimConfig), partial(fail, "ds-sim-node"))


if __name__ == "__main__":
    raise SystemExit(main())
