#!/usr/bin/env python3
"""Hardware-in-the-loop regression check: replay a flight's observations into a policy node
flying another checkpoint and report how its actions differ from the recorded ones.

    python scripts/compare_policy.py runs/stack/<run>/bag --policy runs/e1/best.pt
    python scripts/compare_policy.py BAG --policy NEW.pt --tolerance-deg 2 --tolerance-cl 0.05 --json

The policy node is the stack's own (:class:`ds_policy.policy_node.PolicyNode`), fed over DDS one
observation at a time. Before any node starts, the policy must fit the bag's flight: the
observations the flying policy saw (set, features, scaling and scales, clip: the mission's env
config on ``/ds/mission``) and its action map (:func:`ds_policy.policy_file.check_fits`). A
damaged bag (a corrupted chunk, a garbage ``metadata.yaml``) is compared up to the damage, and a
line on stderr says where it stopped. Exits 0 when every action lies within the tolerances, 1
otherwise, 2 (one line on stderr) when the bag is missing, empty or holds no answered
observations, or the policy cannot be loaded or does not fit the flight (ds_mission/exit_codes.py).
"""

from __future__ import annotations

import json
import math
import sys

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)
import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ds_mission.bag import BagError, BagRecord, decode_intact, read_intact
from ds_mission.exit_codes import INTERRUPTED, ArgumentParser, fail
from ds_mission.replay import ObservationFeeder
from ds_msgs_py.node_tools import (RefusedInput, config_overrides, make_executor, ros_session, spin_until,
                                   stop_requested)
from ds_msgs_py.ros_env import chosen_domain_id
from ds_msgs_py.topics import SIM, stamp_ns, unpack_mission
from ds_policy.checkpoints import load_any
from ds_policy.policy_file import PolicyFileError, check_fits
from ds_policy.policy_node import PolicyConfig, PolicyNode
from ds_sim.actions import ActionMap
from ds_sim.config import make_config
from ds_sim.observations import observation_spec

TOPICS = ("/ds/observation", "/ds/action", "/ds/mission")


def compare(recorded: np.ndarray, replayed: np.ndarray, tol_deg: float, tol_cl: float) -> dict:
    """Differences (phi in degrees, C_L) between recorded and replayed actions (D, 2)."""
    answered = ~np.isnan(replayed).any(axis=1)
    d_phi = np.degrees(np.abs(replayed[answered, 0] - recorded[answered, 0]))
    d_cl = np.abs(replayed[answered, 1] - recorded[answered, 1])
    beyond = (d_phi > tol_deg) | (d_cl > tol_cl)
    stats = {}
    for name, d in (("phi_deg", d_phi), ("cl", d_cl)):
        stats[name] = {"max": float(d.max(initial=0.0)), "mean": float(d.mean()) if d.size else math.nan,
                       "p95": float(np.percentile(d, 95)) if d.size else math.nan}
    return {"decisions": int(len(recorded)), "answered": int(answered.sum()), "beyond_tolerance": int(beyond.sum()),
            "first_beyond": int(np.flatnonzero(beyond)[0]) if beyond.any() else None,
            "tolerance": {"phi_deg": tol_deg, "cl": tol_cl}, **stats}


def _decode(record: BagRecord):
    """An observation as rclpy's JointState (what the feeder publishes), a mission as its
    description, anything else as rosbags decodes it."""
    if record.topic == "/ds/observation":
        return deserialize_message(record.data, JointState)
    return unpack_mission(record.decode()) if record.topic == "/ds/mission" else record.decode()


def _check_fits_flight(policy: str, missions: list) -> None:
    """:class:`PolicyFileError` when ``policy`` cannot be loaded or was trained on other
    observations or another action map than the recorded flight's (its first ``/ds/mission``;
    a bag without one is checked by the feature names alone, after the node started)."""
    candidate = load_any(policy)
    if missions:
        config = make_config(**missions[0].config)
        check_fits(candidate.metadata, candidate.path.name, observation_spec(config),
                   ActionMap.from_glider(config.glider), "the bag's flight")


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(description=__doc__)
    p.add_argument("bag")
    p.add_argument("--policy", required=True, help="policy file, shipped name or training checkpoint")
    p.add_argument("--tolerance-deg", type=float, default=1.0, help="allowed bank difference, deg")
    p.add_argument("--tolerance-cl", type=float, default=0.02, help="allowed C_L difference")
    p.add_argument("--answer-timeout", type=float, default=5.0, help="s to wait for each answer")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    try:
        chosen_domain_id()  # before any work: rcl refuses a domain that is not a number, Fast DDS one above 232
    except ValueError as exc:
        return fail("compare_policy", exc)
    obs_msgs, recorded, missions = [], [], []
    try:
        messages, bag = decode_intact(read_intact(args.bag, TOPICS), _decode)
    except BagError as exc:
        return fail("compare_policy", exc)
    if bag.stopped and bag.records:
        print(f"compare_policy: {bag.note(args.bag)}", file=sys.stderr, flush=True)
    for record, msg in zip(bag.records, messages):
        if record.topic == "/ds/observation":
            obs_msgs.append(msg)
        elif record.topic == "/ds/action":
            recorded.append((stamp_ns(msg.header.stamp), msg.vector.x, msg.vector.y))
        else:
            missions.append(msg)
    try:
        _check_fits_flight(args.policy, missions)
    except ValueError as exc:  # PolicyFileError, or a mission config this code cannot read
        return fail("compare_policy", exc)
    by_stamp = {s: (x, y) for s, x, y in recorded}
    obs_msgs = [m for m in obs_msgs if stamp_ns(m.header.stamp) in by_stamp]
    if not obs_msgs:
        return fail("compare_policy", f"{args.bag} holds no answered observations"
                    + (f": {bag.stopped}" if bag.stopped and not bag.records else ""))
    reference = np.array([by_stamp[stamp_ns(m.header.stamp)] for m in obs_msgs])
    with ros_session():
        try:
            # the feeder listens on /ds/action where the simulator would
            policy = PolicyNode(parameter_overrides=config_overrides(PolicyConfig(policy=args.policy, roles=(SIM,))))
        except RefusedInput as exc:
            return fail("compare_policy", exc)
        if tuple(obs_msgs[0].name) != policy.spec.features:
            return fail("compare_policy", f"the bag's observations are {list(obs_msgs[0].name)}, "
                        f"the policy takes {list(policy.spec.features)}")
        feeder = ObservationFeeder(obs_msgs, args.answer_timeout)
        executor = make_executor()
        executor.add_node(policy)
        executor.add_node(feeder)
        spin_until(executor, feeder.finished, timeout_sec=0.01)
        if stop_requested():
            print(f"compare_policy: interrupted after {feeder.index} of {len(obs_msgs)} observations",
                  file=sys.stderr)
            return INTERRUPTED
        report = compare(reference, feeder.actions, args.tolerance_deg, args.tolerance_cl)
        for node in (feeder, policy):
            node.destroy_node()
    print(f"{report['answered']}/{report['decisions']} observations answered; bank difference max "
          f"{report['phi_deg']['max']:.3f} deg (mean {report['phi_deg']['mean']:.3f}), C_L difference max "
          f"{report['cl']['max']:.4f} (mean {report['cl']['mean']:.4f}); {report['beyond_tolerance']} beyond "
          f"+-{args.tolerance_deg:g} deg / +-{args.tolerance_cl:g}")
    if args.json:
        print(json.dumps(report))
    return 0 if report["beyond_tolerance"] == 0 and report["answered"] == report["decisions"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
