"""Real-time scheduling for the realtime mode's critical chain (simulator -> observation builder
-> policy -> simulator).

On a shared machine a woken node waits for a core behind whatever else runs: with two busy
loops on this 2-core machine, single hops of the chain waited 10-45 ms for the CPU, several
times the 14.75 ms deadline of a step at RTF 1 (docs/ros-stack.md, "Speed"). Under Linux's
``SCHED_FIFO`` a runnable node takes a core from any normal process at once. The launcher gives
that policy to the three nodes of the chain in realtime mode, where the system permits it (root,
``CAP_SYS_NICE``, or an ``rtprio`` limit in ``/etc/security/limits.conf``, as real-time ROS 2
hosts are set up); elsewhere it says so and the nodes run at normal priority. The kernel's
real-time throttling (``sched_rt_runtime_us``, 95 % by default) keeps the rest of the system
alive even if a node were to spin.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


def allowed(priority: int) -> bool:
    """Whether this process may run a thread under ``SCHED_FIFO`` at ``priority`` (tried on the
    calling thread and undone at once)."""
    if priority <= 0:
        return False
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError):
        return False
    os.sched_setscheduler(0, before[0], before[1])
    return True


def become_realtime(priority: int) -> None:
    """Put the calling thread under ``SCHED_FIFO`` at ``priority``; threads it starts afterwards
    (DDS's, the executor's) inherit it. For a child's ``preexec_fn``: failure is silent there
    (the launcher checked :func:`allowed` first)."""
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


@contextlib.contextmanager
def realtime_thread(priority: int) -> Iterator[None]:
    """The calling thread under ``SCHED_FIFO`` for the ``with`` block (the in-process stack: the
    threads rclpy starts inside inherit it and end with it), then back to its old policy."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    become_realtime(priority)
    try:
        yield
    finally:
        os.sched_setscheduler(0, before[0], before[1])
