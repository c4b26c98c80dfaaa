"""Test set-up: loopback-only DDS and a ROS domain of this run's own (of each xdist worker's own)."""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# A domain per test run, 1-100. Under xdist (`-n N`) the workers of one run share their parent
# (the controller): worker w of N takes the w-th of N neighbouring domains after one drawn from
# the controller's pid, so two workers of a run never share one.
_worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").lstrip("gw") or "0")
_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_base = os.getppid() if "PYTEST_XDIST_WORKER" in os.environ else os.getpid()
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (_base * _workers + _worker) % 100))
