#!/usr/bin/env python3
"""Swap the flying policy of a running stack: set the policy node's ``policy`` parameter.

    python scripts/swap_policy.py FILE [--node ds_policy] [--timeout 10]

FILE is a policy file, a shipped name (``default``, ``sac``) or a PPO training checkpoint
(``*.ckpt``). The policy node loads and checks it (metadata, observation set and scaling equal to
the flying one's, finite actions in [-1, 1] on a probe) and swaps it in between two decisions,
or refuses it and keeps flying the old one. Prints ``accepted`` or ``refused: <the node's
reason>``. Exit codes: 0 accepted, 1 refused, 2 no such node within ``--timeout`` seconds (or bad
arguments). The stack's ROS domain is ``ROS_DOMAIN_ID`` (``run_stack.py`` prints the one it
uses); DDS stays on loopback unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)
import rclpy

from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from ds_msgs_py.node_tools import make_executor

ACCEPTED, REFUSED, UNREACHABLE = 0, 1, 2


def swap(node_name: str, policy: str, timeout: float) -> tuple[int, str]:
    """(exit code, message) of asking ``node_name`` to fly ``policy``."""
    rclpy.init()
    try:
        client_node = rclpy.create_node("ds_swap_policy")
        executor = make_executor()
        executor.add_node(client_node)
        client = AsyncParameterClient(client_node, node_name)
        if not client.wait_for_services(timeout_sec=timeout):
            return UNREACHABLE, f"no node {node_name!r} with parameter services within {timeout:g} s"
        future = client.set_parameters([Parameter("policy", value=policy)])
        deadline = time.monotonic() + max(timeout, 60.0)  # loading and probing a file takes a moment
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        if not future.done():
            return UNREACHABLE, f"{node_name!r} did not answer within {max(timeout, 60.0):g} s"
        result = future.result().results[0]
        if result.successful:
            return ACCEPTED, f"accepted: {node_name} now flies {policy}"
        return REFUSED, f"refused: {result.reason}"
    finally:
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/swap_policy.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", help="policy file, shipped name or training checkpoint")
    parser.add_argument("--node", default="ds_policy", help="the policy node's name")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the node")
    args = parser.parse_args(argv)
    policy = args.policy if "/" not in args.policy and not args.policy.endswith((".pt", ".ckpt")) \
        else str(Path(args.policy).resolve())  # the node may run in another directory
    code, message = swap(args.node, policy, args.timeout)
    print(message, file=sys.stdout if code == ACCEPTED else sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
