"""What a command's local Ray leaves behind: its session folder and the processes that name it."""

from __future__ import annotations

import glob
import time
from pathlib import Path


def ray_folder_of(pid: int) -> Path:
    """The ``/tmp/ds_ray_*`` folder of the local Ray started by process ``pid`` (ray_runtime.ray_session)."""
    (session,) = glob.glob(f"/tmp/ds_ray_*/session_*_{pid}")
    return Path(session).parent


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
