"""Keep DDS on loopback: call :func:`configure_ros_environment` before importing rclpy.

Fast DDS discovery multicasts on every interface by default. Every entry point, test and
script of this project sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (unless the user set it
deliberately) before rclpy is imported or initialised. ``ROS_LOCALHOST_ONLY`` is deprecated and
overrides the range, so it is never set here.
"""

from __future__ import annotations

import os
import random
import socket
import sys
import warnings

DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DOMAIN_ID = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 232  # the largest domain whose RTPS ports fit in 16 bits


def domain_in_use(domain: int) -> bool:
    """Whether a DDS participant on this host holds ``domain``'s first metatraffic unicast port
    (RTPS port mapping: 7400 + 250 domain + 10, bound by the domain's first participant)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("0.0.0.0", 7410 + 250 * domain))
        except OSError:
            return True
    return False


def run_domain_id() -> tuple[int, bool]:
    """The ROS domain of one run of the stack, and whether the user chose it: ``ROS_DOMAIN_ID``
    when set, else a random domain in 0..232 that no participant on this host uses, so that a run
    never hears another run's nodes (two runs that draw at the same instant may still meet: 1 in 233)."""
    if os.environ.get(DOMAIN_ID):
        return int(os.environ[DOMAIN_ID]), True
    draw = random.SystemRandom()
    candidates = draw.sample(range(MAX_DOMAIN_ID + 1), 64)
    return next((d for d in candidates if not domain_in_use(d)), candidates[0]), False


def configure_ros_environment() -> None:
    """Set the loopback discovery range and the ament prefix the pip wheels leave unset."""
    os.environ.setdefault(DISCOVERY_RANGE, "LOCALHOST")
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    if os.environ.get("ROS_LOCALHOST_ONLY"):
        warnings.warn(
            "ROS_LOCALHOST_ONLY is set: it is deprecated and overrides ROS_AUTOMATIC_DISCOVERY_RANGE",
            stacklevel=2,
        )


configure_ros_environment()
