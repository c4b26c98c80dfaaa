#!/usr/bin/env python3
"""Hardware-in-the-loop regression check: replay a flight's observations into a policy node
flying another checkpoint and report how its actions differ from the recorded ones.

    python scripts/compare_policy.py runs/stack/<run>/bag --policy runs/e1/best.pt
    python scripts/compare_policy.py BAG --policy NEW.pt --tolerance-deg 2 --tolerance-cl 0.05 --json

The policy node is the stack's own (:class:`ds_policy.policy_node.PolicyNode`), fed over DDS one
observation at a time. Exits 0 when every action lies within the tolerances, 1 otherwise,
2 (one line on stderr) when the bag is missing, empty or holds no answered observations, or the
policy cannot be loaded or does not fit them (ds_mission/exit_codes.py).
"""

from __future__ import annotations

import json
import math
import sys

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)
import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ds_mission.bag import BagError, read_bag
from ds_mission.exit_codes import INTERRUPTED, ArgumentParser, fail
from ds_mission.replay import ObservationFeeder
from ds_msgs_py.node_tools import config_overrides, make_executor, ros_session, spin_until, stop_requested
from ds_msgs_py.topics import SIM, stamp_ns
from ds_policy.policy_node import PolicyConfig, PolicyNode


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


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(description=__doc__)
    p.add_argument("bag")
    p.add_argument("--policy", required=True, help="policy file, shipped name or training checkpoint")
    p.add_argument("--tolerance-deg", type=float, default=1.0, help="allowed bank difference, deg")
    p.add_argument("--tolerance-cl", type=float, default=0.02, help="allowed C_L difference")
    p.add_argument("--answer-timeout", type=float, default=5.0, help="s to wait for each answer")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    obs_msgs, recorded = [], []
    try:
        for record in read_bag(args.bag, ["/ds/observation", "/ds/action"]):
            if record.topic == "/ds/observation":
                obs_msgs.append(deserialize_message(record.data, JointState))
            else:
                msg = record.decode()
                recorded.append((stamp_ns(msg.header.stamp), msg.vector.x, msg.vector.y))
    except BagError as exc:
        return fail("compare_policy", exc)
    by_stamp = {s: (x, y) for s, x, y in recorded}
    obs_msgs = [m for m in obs_msgs if stamp_ns(m.header.stamp) in by_stamp]
    if not obs_msgs:
        return fail("compare_policy", f"{args.bag} holds no answered observations")
    reference = np.array([by_stamp[stamp_ns(m.header.stamp)] for m in obs_msgs])
    with ros_session():
        try:
            # the feeder listens on /ds/action where the simulator would
            policy = PolicyNode(parameter_overrides=config_overrides(PolicyConfig(policy=args.policy, roles=(SIM,))))
        except SystemExit as exc:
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
