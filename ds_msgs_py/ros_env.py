"""Keep DDS on loopback: call :func:`configure_ros_environment` before importing rclpy.

Fast DDS discovery multicasts on every interface by default. Every entry point, test and
script of this project sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (unless the user set it
deliberately) before rclpy is imported or initialised. ``ROS_LOCALHOST_ONLY`` is deprecated and
overrides the range, so it is never set here.
"""

from __future__ import annotations

import os
import sys
import warnings

DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"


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
