"""Mission node: picks (or reads) the mission, publishes it and the target, judges the flight.

The mission is an episode of the env: a seed, reset options that pin any of psi_t (target
direction relative to the wind), w_ref, delta, z0, psi_w, target distance, start state, target
and target velocity (everything left open is drawn from the seed, as the env draws it), and the
env configuration (moving target, observation noise, observation set, N ...). The parameters
``seed``, ``options`` and ``config`` give it, or ``mission_file`` (a JSON file with those keys).

Publishes ``/ds/mission`` (latched JSON the simulator and the observation builder start from),
``/ds/target`` (at the start; every decision for a moving target), ``/ds/mission_status``
(latched; progress every ``status_period`` decisions, every change of autopilot, the outcome;
each declares what the node published, final with the outcome: :mod:`ds_msgs_py.ledger`)
and the drawing of the flight (:mod:`ds_mission.viz`): ``/ds/path`` every ``path_every``
decisions, ``/ds/markers`` (target, shear layer, wind), ``/ds/energy`` every decision.
``/ds/energy`` and ``/ds/path`` hold their first messages until the stack's subscribers of them
(the recorder, the live view: ``roles``) have matched, as the lockstep nodes' outputs do: the
simulator's start gate cannot see this node's publishers, so on a busy machine the first
decisions' energy (or the first path) was published before the recorder had matched it, and lost.
The observation noise of the paper's generalization setup is asked for through the mission
(``config.obs_noise``): the observation builder injects it with the env's own random draws.
Success, crash and timeout are judged from ``/ds/state_vector`` by :class:`MissionJudge`, exactly
as the env judges; a flight the simulator aborts (silent policy) ends as a timeout with the
simulator's reason.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import json
import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus

from ds_mission.exit_codes import fail
from ds_mission.judge import MissionJudge, Verdict
from ds_mission.viz import FlightDrawing, energy_vector, mission_markers
from ds_msgs_py.ledger import Ledger
from ds_msgs_py.node_tools import RefusedInput, StackNode, declare_config, node_arguments, run_node, subscription
from ds_msgs_py.status import ABORTED, IN_FLIGHT, SIM_STATUS_KEYS, SIM_STATUS_NAME, unpack_status
from ds_msgs_py.topics import (
    CORE_ROLES,
    MISSION,
    MessageError,
    Mission,
    StateSample,
    pack_mission,
    pack_target,
    unpack_state_vector,
)
from ds_sim.config import EnvConfig, make_config

_LEVEL = {IN_FLIGHT: DiagnosticStatus.OK, "success": DiagnosticStatus.OK, "crash": DiagnosticStatus.ERROR,
          "timeout": DiagnosticStatus.WARN}


@dataclass(frozen=True)
class MissionConfig:
    """Parameters of the mission node (ROS parameters of the same names)."""

    seed: int = 0
    episode: int = 0
    options: str = "{}"  # JSON: the env's reset options (psi_t_deg, w_ref, delta, target_distance, state, ...)
    config: str = "{}"  # JSON: make_config keyword arguments (moving_target, obs_noise, max_decisions, ...)
    mission_file: str = ""  # JSON file with "seed", "options", "config"; overrides the three above
    status_period: int = 10  # decisions between progress statuses
    path_every: int = 8  # decisions between /ds/path messages (the drawing, ds_mission/viz.py)
    roles: tuple[str, ...] = CORE_ROLES  # nodes present in the stack (whose subscriptions the streams wait for)


@dataclass(frozen=True)
class MissionPlan:
    """The mission as asked for: seed, reset options and env-config keyword arguments."""

    seed: int
    options: dict[str, Any]
    config: dict[str, Any]

    @classmethod
    def from_node_config(cls, cfg: MissionConfig) -> "MissionPlan":
        try:
            if cfg.mission_file:
                data = json.loads(Path(cfg.mission_file).read_text())
                return cls(int(data.get("seed", 0)), dict(data.get("options", {})), dict(data.get("config", {})))
            return cls(cfg.seed, dict(json.loads(cfg.options)), dict(json.loads(cfg.config)))
        except (OSError, ValueError, TypeError, AttributeError) as exc:
            raise ValueError(f"unreadable mission ({cfg.mission_file or 'parameters'}): {exc}") from None


def plan_mission(cfg: MissionConfig) -> tuple[MissionPlan, EnvConfig, MissionJudge]:
    """The mission of ``cfg``, its env config and its referee; :class:`ValueError` with the reason
    for anything the env refuses (unknown or non-finite reset options, w_ref < 0, N < 1, ...).
    The launcher calls it before it starts any node."""
    plan = MissionPlan.from_node_config(cfg)
    try:
        env_config = make_config(**plan.config)
        return plan, env_config, MissionJudge(env_config, plan.seed, plan.options)
    except TypeError as exc:  # make_config's unknown keyword arguments
        raise ValueError(str(exc)) from None


class MissionNode(StackNode):
    """Publishes the mission and referees it; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("ds_mission", **node_kwargs)
        self.cfg = declare_config(self, MissionConfig)
        try:
            plan, env_config, self.judge = plan_mission(self.cfg)
        except ValueError as exc:
            raise RefusedInput(exc) from None
        self.mission = Mission(self.cfg.episode, plan.seed, plan.options, env_config.to_dict(),
                               self.judge.target, self.judge.target_velocity)
        self.moving = self.judge.target_velocity != (0.0, 0.0)
        self.ledger = Ledger(self, MISSION)
        self.pubs = {name: self.ledger.publisher(name) for name in ("/ds/mission", "/ds/target", "/ds/markers")}
        self.energy_pub = self.ledger.gated("/ds/energy", self.cfg.roles)
        self.path_pub = self.ledger.gated("/ds/path", self.cfg.roles)
        try:
            self.drawing = FlightDrawing(self.cfg.path_every)
        except ValueError as exc:
            raise RefusedInput(exc) from None
        self.verdict: Verdict | None = None
        b = self.judge.batch.episodes
        self.last = StateSample(self.judge.initial_state, float(b.bank[0]), float(b.lift_coefficient[0]), 0.0, 0)
        self.autopilot = "policy"
        subscription(self, "/ds/state_vector", self._on_state)
        subscription(self, "/ds/sim_status", self._on_sim_status)
        self.pubs["/ds/mission"].publish(pack_mission(self.mission))
        self.pubs["/ds/target"].publish(pack_target(0.0, *self.mission.target))
        self.pubs["/ds/markers"].publish(mission_markers(self.mission, self.judge, 0.0))
        tx, ty = self.mission.target
        self.get_logger().info(
            f"mission {self.cfg.episode}: seed {plan.seed}, "
            f"psi_t = {math.degrees(float(self.judge.batch.episodes.psi_t[0])):.1f} deg, "
            f"w_ref = {float(self.judge.batch.episodes.wind_params.w_ref[0]):.2f} m/s, target ({tx:.1f}, {ty:.1f}) m"
            + (f" moving at {self.mission.target_velocity} m/s" if self.moving else "")
            + (f", observation noise {env_config.obs_noise:g}" if env_config.obs_noise > 0 else ""))
        self._publish_status("mission published")

    def _on_state(self, msg) -> None:
        if self.verdict is not None:
            return
        try:
            sample = unpack_state_vector(msg, require_finite=False)
        except MessageError as exc:
            self.get_logger().error(str(exc))
            return
        self.last = sample
        verdict = self.judge.judge(sample)
        decision_step = sample.step % self.judge.k == 0
        if self.moving and decision_step:
            self.pubs["/ds/target"].publish(pack_target(sample.time, *self.judge.target_at(sample.time)))
        if decision_step or verdict is not None:
            self._draw(sample, verdict is not None)
        if verdict is not None:
            self._conclude(verdict)
        elif decision_step and (sample.step // self.judge.k) % self.cfg.status_period == 0:
            self._publish_status("flying")

    def _draw(self, sample: StateSample, ended: bool) -> None:
        """Energy every decision; the path (and a moving target's marker) when it is due."""
        self.energy_pub.publish(energy_vector(sample, self.judge))
        if self.drawing.add(sample, sample.step // self.judge.k, ended):
            self.path_pub.publish(self.drawing.path)
            if self.moving:
                self.pubs["/ds/markers"].publish(mission_markers(self.mission, self.judge, sample.time))

    def _on_sim_status(self, msg) -> None:
        try:
            status = unpack_status(msg, SIM_STATUS_NAME, SIM_STATUS_KEYS)
        except MessageError as exc:
            self.get_logger().error(str(exc))
            return
        if self.verdict is not None:
            return
        if status.values["phase"] == ABORTED:
            self._conclude(Verdict("timeout", status.values["reason"], self.last.time, self.last.step // self.judge.k))
        elif status.values["autopilot"] != self.autopilot:
            self.autopilot = status.values["autopilot"]
            self._publish_status(f"autopilot: {self.autopilot} ({status.message})")

    def _conclude(self, verdict: Verdict) -> None:
        self.verdict = verdict
        log = self.get_logger().info if verdict.outcome == "success" else self.get_logger().warning
        log(f"outcome: {verdict.outcome} at t = {verdict.time:.2f} s after {verdict.decisions} decisions"
            + (f" ({verdict.reason})" if verdict.reason else ""))
        self._publish_status(verdict.outcome)

    def _publish_status(self, message: str) -> None:
        outcome = self.verdict.outcome if self.verdict else IN_FLIGHT
        level = _LEVEL[outcome]
        if outcome == IN_FLIGHT and self.autopilot == "failsafe":
            level = DiagnosticStatus.WARN
        sample = self.last
        values = {
            "outcome": outcome,
            "episode": self.mission.episode,
            "time": f"{self.verdict.time if self.verdict else sample.time:.6f}",
            "decisions": self.verdict.decisions if self.verdict else sample.step // self.judge.k,
            "distance": f"{self.judge.distance(sample):.3f}",
            "energy_gained": f"{self.judge.energy_gained(sample):.3f}",
            "altitude": f"{float(sample.state[5]):.3f}",
            "autopilot": self.autopilot,
            "reason": self.verdict.reason if self.verdict else "",
        }
        self.ledger.publish_status(level, message, values, final=self.verdict is not None)


def main(args: list[str] | None = None) -> int:
    """``ds-mission-node --seed 3 --options '{"psi_t_deg": 90}'`` (or ``--ros-args -p seed:=3 ...``)"""
    return run_node(MissionNode, node_arguments(args, MissionConfig), partial(fail, "ds-mission-node"))


if __name__ == "__main__":
    raise SystemExit(main())
