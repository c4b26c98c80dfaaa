"""Test set-up: loopback-only DDS and a ROS domain of this run's own."""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# A domain per test run (and per xdist worker) so parallel runs never see each other.
_worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").lstrip("gw") or "0"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() + int(_worker)) % 100))
