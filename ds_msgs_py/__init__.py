"""ds_msgs_py: topics, QoS and typed conversions on common_interfaces for the autopilot stack.

Importing this package sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (see :mod:`ds_msgs_py.ros_env`).
"""

from ds_msgs_py.ros_env import configure_ros_environment

configure_ros_environment()
