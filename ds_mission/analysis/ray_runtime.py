"""Ray for the analysis commands: started on loopback, held for one command, gone when it ends.

:func:`start_ray` starts (or joins) Ray; :func:`ray_session` holds it for one command (the sweep;
the evaluation and optimal-control commands through :func:`command_workers`): a local instance
in a temporary folder of its own, shut down and removed when the command ends, however it ends.
Ctrl-C and SIGTERM (:func:`sigterm_as_interrupt`) end the command with ``KeyboardInterrupt``, which
the commands report in one line with exit code 130.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile
import threading
from contextlib import contextmanager
from typing import Any, Iterator

# Ray waits a fixed 30 s for a new local node's raylet to register; on a machine whose cores are
# all busy (training beside a test run) that can pass: the start is tried again, this often.
LOCAL_START_ATTEMPTS = 3


def start_ray(workers: int, address: str | None = None, temp_dir: str | None = None) -> Any:
    """Ray, reused if running: with ``address``, the existing cluster there (joined as it is);
    without, a local instance of ``workers`` CPUs on the loopback address, no dashboard, its
    session files in ``temp_dir`` (default Ray's /tmp/ray), started again (up to
    :data:`LOCAL_START_ATTEMPTS` times) where its node timed out during startup. Tasks run with
    one OpenMP/MKL thread."""
    if address is None:
        # Ray resolves 127.0.0.1 to the host's outward address unless it runs as a single-machine
        # instance (its Windows/macOS default): keep every Ray socket on loopback. Read when
        # ray is imported, hence before the import.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    if not ray.is_initialized():
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        runtime_env = {"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}}
        if address is not None:
            ray.init(address=address, runtime_env=runtime_env, logging_level="ERROR")
        else:
            for attempt in range(1, LOCAL_START_ATTEMPTS + 1):
                try:
                    # address="local": a new instance of this process's own, never another sweep's
                    # cluster found through /tmp/ray (it would die with that sweep)
                    ray.init(address="local", include_dashboard=False, num_cpus=workers,
                             _node_ip_address="127.0.0.1", _temp_dir=temp_dir, runtime_env=runtime_env,
                             logging_level="ERROR")
                    break
                except Exception as exc:  # Ray raises a bare Exception for this one
                    if "timed out during startup" not in str(exc) or attempt == LOCAL_START_ATTEMPTS:
                        raise
                    ray.shutdown()  # what the failed start left running
    return ray


def _interrupted(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """For the ``with`` block, SIGTERM raises ``KeyboardInterrupt`` in the main thread, as Ctrl-C
    does, so that ``finally`` clauses run and the command can say so and exit 130 (outside the
    main thread nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _interrupted)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[Any]:
    """Ray for the ``with`` block. Already running in this process: reused and left running.
    Otherwise started by :func:`start_ray` (locally in a fresh ``/tmp/ds_ray_*`` folder: a short
    path, as Ray's Unix sockets need) and, when the block ends by any exception, Ctrl-C or
    SIGTERM (made a ``KeyboardInterrupt`` here, once ``ray.init`` has set its own handler), shut
    down: that ends every process of a local instance, and its folder is removed; a cluster
    joined with ``address`` is only left. A SIGKILL of this process ends a local instance's
    processes too (Ray ties them to their parent) and leaves only the folder."""
    running = sys.modules.get("ray")
    if running is not None and running.is_initialized():
        yield running
        return
    temp_dir = tempfile.mkdtemp(prefix="ds_ray_") if address is None else None
    try:
        try:
            ray = start_ray(workers, address, temp_dir)
        except Exception as exc:  # no cluster there, or it refused us (the token): one line for the command
            if address is None:
                raise
            raise ConnectionError(f"cannot join the Ray cluster at {address}: {type(exc).__name__}: {exc}") from exc
        with sigterm_as_interrupt():
            yield ray
    finally:
        if "ray" in sys.modules:  # imported by start_ray; shutdown is a no-op where ray.init failed early
            sys.modules["ray"].shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


@contextmanager
def command_workers(workers: int) -> Iterator[None]:
    """What a command computing on ``workers`` (:func:`run_cells`, the optimal-control chains)
    holds for its work: with ``workers > 1`` a local Ray instance (:func:`ray_session`), so that
    its processes end and its session folder is removed however the work ends; in any case
    SIGTERM raised as ``KeyboardInterrupt`` (:func:`sigterm_as_interrupt`)."""
    with ray_session(workers) if workers > 1 else sigterm_as_interrupt():
        yield
