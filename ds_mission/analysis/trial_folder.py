"""What a sweep trial's folder (``<out>/<study>/<config>/seed<k>``) holds, and how its files are
written: shared by the sweep, :mod:`~ds_mission.analysis.restore` and
:mod:`~ds_mission.analysis.unfinished`."""

from __future__ import annotations

from pathlib import Path

RESULT_FILE = "result.json"
CHECKPOINT = "last.ckpt"
RETURNED_FILES = ("config.json", "log.csv", "summary.json", CHECKPOINT)  # and the snapshots: what travels between nodes


def trial_dir(out: Path, study: str, config: str, seed: int) -> Path:
    """The run folder of one (configuration, seed) of a study under a sweep's ``out``."""
    return out / study / config.replace("/", "-") / f"seed{seed}"


def trial_files(folder: Path) -> dict[str, bytes]:
    """Name -> bytes of the trial files in ``folder`` that travel between nodes: those of
    :data:`RETURNED_FILES` that exist and the snapshots."""
    names = [*RETURNED_FILES, *sorted(p.name for p in folder.glob("snapshot_*.pt"))]
    return {name: (folder / name).read_bytes() for name in names if (folder / name).exists()}


def write_atomically(path: Path, data: bytes) -> None:
    """``path`` holds ``data`` or what it held before, never a part (a sweep killed while writing)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
