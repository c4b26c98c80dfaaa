"""Interrupting a command that computes on its own local Ray, and what it may leave behind."""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Callable


def ray_folder_of(pid: int) -> Path:
    """The ``/tmp/ds_ray_*`` folder of the local Ray started by process ``pid`` (ray_runtime.ray_session):
    the newest one whose session names that pid (a killed command of an earlier run that had the
    same pid leaves its folder behind)."""
    sessions = [Path(s) for s in glob.glob(f"/tmp/ds_ray_*/session_*_{pid}")]
    assert sessions, f"no Ray session of process {pid}"
    return max(sessions, key=lambda s: s.stat().st_ctime).parent


def sigterm_when_working(proc: subprocess.Popen, working: Callable[[], None]) -> Path:
    """Once ``working()`` returns (the command works on its Ray), SIGTERM ``proc``; check that it
    ends with exit code 130 and one line on stderr saying it was interrupted, and return its Ray
    folder. A process still running at the end is killed with its group (``start_new_session``)."""
    try:
        working()
        folder = ray_folder_of(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and len(err.strip().splitlines()) == 1 and "interrupted" in err, err
    return folder


def _cmdline(proc_dir: Path) -> bytes:
    try:
        return (proc_dir / "cmdline").read_bytes()
    except OSError:
        return b""


def assert_ray_gone(folder: Path, within_s: float = 30.0) -> None:
    """``folder`` is removed and, within ``within_s``, no process's command line names it."""
    assert not folder.exists(), f"{folder} left"
    deadline = time.monotonic() + within_s
    while (left := [p for p in Path("/proc").glob("[0-9]*") if str(folder).encode() in _cmdline(p)]):
        assert time.monotonic() < deadline, f"Ray processes of {folder} left: {left}"
        time.sleep(0.5)
