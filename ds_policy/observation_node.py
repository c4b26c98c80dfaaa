"""Observation builder node: state, wind and target -> the policy's observation, every k steps.

Subscribes to ``/ds/state_vector``, ``/ds/wind``, ``/ds/wind_gradient`` (every physics step) and
``/ds/mission`` (target kinematics, k, observation noise); publishes ``/ds/observation`` for the
steps that start a decision (step % k == 0), stamped with that step's time, and
``/ds/observation_status``: how many it published, final once every step the simulator declared
in its final status has arrived (:mod:`ds_msgs_py.ledger`).

The vector is built by :func:`ds_sim.observations.build_observation` with the observation set
and scaling stored in the policy file's metadata (parameter ``policy``), which also maps
non-finite values, so it is bit-identical to the env's observation. Observation noise (the paper's generalization setup) is injected when the mission
asks for it (``config.obs_noise`` > 0): Gaussian noise of that std on the scaled vector, drawn
from :func:`ds_sim.scenario.noise_generator` of the mission's seed, i.e. the very numbers the
env would draw.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

from dataclasses import dataclass
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from ds_msgs_py.ledger import Ledger
from ds_msgs_py.node_tools import RefusedInput, StackNode, declare_config, node_arguments, run_node, subscription
from ds_msgs_py.topics import (
    CORE_ROLES,
    OBSERVATION,
    STATE_LABELS,
    Mission,
    MessageError,
    Observation,
    StateSample,
    pack_observation,
    stamp_ns,
    to_stamp,
    unpack_horizontal,
    unpack_mission,
    unpack_state_vector,
)
from ds_policy.checkpoints import resolve_policy_file
from ds_policy.policy_file import PolicyFileError, read_metadata, spec_from_metadata
from ds_sim.command_line import fail
from ds_sim.config import EnvConfig
from ds_sim.observations import ObservationSpec, build_observation
from ds_sim.scenario import noise_generator, target_position
from ds_sim.wind import WindSample

_PENDING_LIMIT = 64  # partial step readings kept while waiting for the rest (or the mission)


@dataclass(frozen=True)
class ObservationConfig:
    """Parameters of the observation builder (ROS parameters of the same names)."""

    policy: str = "default"  # policy file, shipped name or checkpoint whose metadata defines the observation
    roles: tuple[str, ...] = CORE_ROLES


class ObservationBuilder:
    """The observations of one mission, from the readings of the decision steps (no ROS here)."""

    def __init__(self, spec: ObservationSpec, mission: Mission) -> None:
        self.spec = spec
        self.mission = mission
        config = EnvConfig.from_dict(mission.config)
        self.k = config.glider.steps_per_decision
        self.noise_std = config.obs_noise
        self.rng = noise_generator(mission.seed)

    def build(self, sample: StateSample, wind: tuple[float, float], gradient: tuple[float, float]) -> Observation:
        """The observation at ``sample``'s step (scaled, noisy if asked, clipped, float32)."""
        tx, ty = target_position(self.mission.target, self.mission.target_velocity, sample.time)
        sensed = WindSample(np.array([wind[0]]), np.array([wind[1]]), np.array([gradient[0]]), np.array([gradient[1]]))
        noise = None
        if self.noise_std > 0:
            noise = self.noise_std * self.rng.standard_normal(self.spec.size)[None]
        with np.errstate(all="ignore"):
            obs = build_observation(self.spec, sample.state[:, None], sensed, np.array([tx]), np.array([ty]), noise)
        return Observation(to_stamp(sample.time), self.spec.name, self.spec.features, obs[0])


class ObservationNode(StackNode):
    """Joins the three per-step streams by stamp and publishes an observation per decision."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("ds_observation", **node_kwargs)
        self.cfg = declare_config(self, ObservationConfig)
        try:
            path = resolve_policy_file(self.cfg.policy)
            self.spec = spec_from_metadata(read_metadata(path))
        except PolicyFileError as exc:
            raise RefusedInput(exc) from None
        self.get_logger().info(f"observation {self.spec.name} ({self.spec.size} inputs) from {path}")
        self.ledger = Ledger(self, OBSERVATION, on_input=self._check_final)
        self.pub = self.ledger.gated("/ds/observation", self.cfg.roles)
        self.builder: ObservationBuilder | None = None
        self.readings: dict[int, dict[str, object]] = {}  # stamp ns -> the step's packed readings
        self.final = False  # every step the simulator declared has arrived: no observation will follow
        subscription(self, "/ds/mission", self._on_mission)
        for name, handler in (("/ds/state_vector", self._on_state), ("/ds/wind", self._on_wind),
                              ("/ds/wind_gradient", self._on_gradient)):
            self.ledger.subscription(name, handler)
        self._publish_status()

    def _check_final(self) -> None:
        if not self.final and self.ledger.inputs_complete():
            self.final = True
            self._publish_status()

    def _publish_status(self) -> None:
        """``/ds/observation_status``: what this node published (final after the flight's last step)."""
        built = self.pub.count
        self.ledger.publish_status(DiagnosticStatus.OK, f"{built} observations" + (", final" if self.final else ""),
                                   {}, final=self.final)

    def _on_mission(self, msg) -> None:
        if self.builder is None:
            try:
                self.builder = ObservationBuilder(self.spec, unpack_mission(msg))
            except (MessageError, ValueError) as exc:
                self.get_logger().error(f"unusable mission: {exc}")
                return
            for key in sorted(self.readings):
                self._try_build(key)

    def _store(self, key: int, kind: str, msg: object) -> None:
        """Keep a step's reading (still packed: only decision steps get unpacked)."""
        entry = self.readings.setdefault(key, {})
        entry[kind] = msg
        if len(entry) == 3:
            self._try_build(key)
        if len(self.readings) > _PENDING_LIMIT:
            del self.readings[min(self.readings)]

    def _on_state(self, msg) -> None:
        if len(msg.data) != len(STATE_LABELS):
            self.get_logger().error(f"/ds/state_vector: expected {len(STATE_LABELS)} values, got {len(msg.data)}")
            return
        if self.builder is not None and msg.data[9] % self.builder.k:
            return  # starts no decision (its wind readings go once a later decision is built)
        self._store(stamp_ns(to_stamp(msg.data[8])), "state", msg)

    def _on_wind(self, msg) -> None:
        self._store(stamp_ns(msg.header.stamp), "wind", msg)

    def _on_gradient(self, msg) -> None:
        self._store(stamp_ns(msg.header.stamp), "gradient", msg)

    def _try_build(self, key: int) -> None:
        entry = self.readings.get(key)
        if self.builder is None or entry is None or len(entry) < 3:
            return
        del self.readings[key]
        try:
            sample = unpack_state_vector(entry["state"], require_finite=False)
            wind = unpack_horizontal(entry["wind"], "/ds/wind")
            gradient = unpack_horizontal(entry["gradient"], "/ds/wind_gradient")
        except MessageError as exc:
            self.get_logger().error(f"no observation for t = {key * 1e-9:.3f} s: {exc}")
            return
        for older in [k for k in self.readings if k < key]:
            del self.readings[older]
        if sample.step % self.builder.k == 0:
            self.pub.publish(pack_observation(self.builder.build(sample, wind, gradient)))


def main(args: list[str] | None = None) -> int:
    """``ds-observation-node --policy PATH [--discovery subnet] [--peers HOST,...]`` (or ``--ros-args -p policy:=PATH``)"""
    return run_node(ObservationNode, node_arguments(args, ObservationConfig),
                    partial(fail, "ds-observation-node"))


if __name__ == "__main__":
    raise SystemExit(main())
