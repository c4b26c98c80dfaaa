"""Policy node: answers each ``/ds/observation`` with ``/ds/action`` (phi rad, C_L).

The ROS parameter ``policy`` names the actor: an exported TorchScript policy file
(:mod:`ds_policy.policy_file`), the name of a shipped one (``default``), or a PPO training
checkpoint (``*.ckpt`` of ``ds_policy.train``), which is exported to a policy file on load.
Setting the parameter at run time loads and checks the new file (metadata, observation set,
size and scaling equal to the flying one's, finite actions in [-1, 1] on a probe) and swaps it in
between two decisions (the executor runs one callback at a time); a bad file is refused with a
log line and a failed parameter result, and the old policy keeps flying.

The action stamp is the observation's. ``/ds/policy_latency`` carries the inference time and
the observation-receipt-to-publish time of every answer; ``/ds/policy_status`` the loaded file,
swaps and refusals (``answered_until``: the sim time of the last observation answered before
the event, so after a swap the new file flies the decisions after it). A non-finite network output is never sent: it is logged and counted, and
the simulator treats the decision as unanswered (hold, then failsafe).
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult

from ds_msgs_py.ledger import Ledger
from ds_msgs_py.node_tools import RefusedInput, StackNode, declare_config, node_arguments, run_node
from ds_msgs_py.status import ANSWERED_ALL, LOADED, NONFINITE_OUTPUT, SWAP_REFUSED, SWAPPED
from ds_msgs_py.topics import (
    CORE_ROLES,
    POLICY,
    MessageError,
    pack_action,
    pack_vector,
    stamp_seconds,
    unpack_observation,
)
from ds_policy.checkpoints import load_any
from ds_policy.policy_file import LoadedPolicy, PolicyFileError, check_fits, spec_from_metadata
from ds_sim.actions import ActionMap
from ds_sim.command_line import fail

@dataclass(frozen=True)
class PolicyConfig:
    """Parameters of the policy node (``policy`` may be set again at run time)."""

    policy: str = "default"
    threads: int = 1  # torch intra-op threads (batch-1 inference gains nothing from more)
    roles: tuple[str, ...] = CORE_ROLES


def warmed_up(policy: LoadedPolicy) -> LoadedPolicy:
    """``policy`` after three batch-1 calls on a zero observation: TorchScript's profiling executor
    specialises and optimises the graph on its first calls (tens of ms each), which must not
    happen on a flight's first decisions."""
    zeros = np.zeros((1, policy.observation_size), np.float32)
    for _ in range(3):
        policy(zeros)
    return policy


class PolicyNode(StackNode):
    """TorchScript actor on ``/ds/observation`` -> ``/ds/action``; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("ds_policy", parameter_services=True, **node_kwargs)
        self.cfg = declare_config(self, PolicyConfig)
        torch.set_num_threads(self.cfg.threads)
        try:
            self.policy = warmed_up(load_any(self.cfg.policy))
        except PolicyFileError as exc:
            raise RefusedInput(exc) from None
        self.spec = spec_from_metadata(self.policy.metadata)
        self.action_map = ActionMap.from_metadata(self.policy.metadata)
        self.swaps = 0
        self.answered_until = -1.0  # s sim time of the last observation answered
        self.refusals = 0
        self.nonfinite = 0
        self.last_refusal = ""
        self.final = False  # every observation the builder declared final is answered
        self.ledger = Ledger(self, POLICY, on_input=self._check_final)
        self.action_pub = self.ledger.gated("/ds/action", self.cfg.roles)
        self.latency_pub = self.ledger.gated("/ds/policy_latency", self.cfg.roles)
        self.ledger.subscription("/ds/observation", self._on_observation)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"flying {self.policy.path} ({self.policy.observation_set}, "
                               f"{self.policy.metadata.get('algorithm')})")
        self._publish_status(LOADED)

    # ------------------------------------------------------------------ answering
    def _on_observation(self, msg) -> None:
        received = time.perf_counter()
        try:
            obs = unpack_observation(msg, self.spec.features, self.spec.clip)
        except MessageError as exc:
            self.get_logger().error(f"observation refused: {exc}")
            return
        self.answered_until = stamp_seconds(obs.stamp)  # s sim time; a swap flies the decisions after it
        t0 = time.perf_counter()
        action = self.policy(obs.values[None])[0]
        inference = time.perf_counter() - t0
        if not np.all(np.isfinite(action)):
            self.nonfinite += 1
            self.get_logger().error(f"non-finite action {action.tolist()} for t = {stamp_seconds(obs.stamp):.3f} s: "
                                    "not sent (the simulator holds, then falls back)")
            self._publish_status(NONFINITE_OUTPUT)
            return
        self.action_pub.publish(pack_action(obs.stamp, *self.action_map.to_controls(action)))
        total = time.perf_counter() - received
        self.latency_pub.publish(pack_vector(stamp_seconds(obs.stamp), inference, total, frame=""))

    # ------------------------------------------------------------------ swapping
    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name != "policy":
                return SetParametersResult(successful=False, reason=f"{param.name} is fixed at start-up")
            try:
                candidate = load_any(str(param.value))
                self._check_compatible(candidate)
                warmed_up(candidate)  # only a candidate that will fly
            except PolicyFileError as exc:
                self.refusals += 1
                self.last_refusal = str(exc)
                self.get_logger().error(f"policy swap refused, still flying {self.policy.path.name}: {exc}")
                self._publish_status(SWAP_REFUSED, Path(str(param.value)).name)
                return SetParametersResult(successful=False, reason=str(exc))
            self.policy = candidate
            self.swaps += 1
            self.get_logger().info(f"policy swapped to {candidate.path}")
            self._publish_status(SWAPPED)
        return SetParametersResult(successful=True)

    def _check_final(self) -> None:
        if not self.final and self.ledger.inputs_complete():
            self.final = True
            self._publish_status(ANSWERED_ALL)

    def _check_compatible(self, candidate: LoadedPolicy) -> None:
        """The observation builder and the simulator cannot change in flight: a candidate must see
        the flying policy's observations and map its actions the same way."""
        check_fits(candidate.metadata, candidate.path.name, self.spec, self.action_map,
                   f"the flying policy {self.policy.path.name}")

    def _publish_status(self, event: str, subject: str = "") -> None:
        """``/ds/policy_status``: ``event`` and the file it concerns (``subject``; the flying one
        by default, the refused one for a refused swap)."""
        level = DiagnosticStatus.ERROR if event in (SWAP_REFUSED, NONFINITE_OUTPUT) else DiagnosticStatus.OK
        values = {"event": event, "policy": str(self.policy.path), "observation_set": self.policy.observation_set,
                  "swaps": self.swaps, "refusals": self.refusals, "nonfinite_outputs": self.nonfinite,
                  "last_refusal": self.last_refusal, "answered_until": f"{self.answered_until:.6f}"}
        self.ledger.publish_status(level, f"{event}: {subject or self.policy.path.name}", values, final=self.final)


def main(args: list[str] | None = None) -> int:
    """``ds-policy-node --policy PATH [--discovery subnet] [--peers HOST,...]`` (or ``--ros-args -p policy:=PATH``;
    set ``policy`` again to swap in flight: ``scripts/swap_policy.py``)."""
    return run_node(PolicyNode, node_arguments(args, PolicyConfig), partial(fail, "ds-policy-node"))


if __name__ == "__main__":
    raise SystemExit(main())
