"""A sweep's unfinished trials carried to another machine: their checkpoints kept beside the
published tables, and given back to a lost ``--out``.

A trial that takes longer than a working session (the paper track's 2e8-step E1 probe) lives in
``--out``, a folder outside the repository that a new machine does not have. :func:`stash`
copies every unfinished trial of ``out`` (a ``last.ckpt`` and no ``result.json`` of status ok)
into ``dest/unfinished/<study>/<config>/seed<k>/``: the files it needs to continue
(:data:`~ds_mission.analysis.trial_folder.RETURNED_FILES`, the whole ``log.csv`` among them, and its
snapshots; 1-3 MB for a PPO trial of the paper track, and no trial larger than
:data:`STASH_MAX_BYTES`: a SAC checkpoint holds its replay buffer), the checkpoint last, where it
is newer (by step) than the copy there; and it drops the copy of every trial that has finished
since.
:func:`unstash` writes the copies back into the trials' folders of ``out`` where a folder holds
no finished result and no checkpoint as far on; the sweep's own command then continues each
from its ``last.ckpt`` (``--resume``), having lost only the steps since the stashed checkpoint.

The sweep stashes with ``--publish`` (into that folder) every
:data:`~ds_mission.analysis.sweep.STASH_EVERY_S` seconds while trials run, after each trial that
ends and when it is interrupted; :func:`~ds_mission.analysis.restore.restore` (and so
``python -m ds_mission.restore`` and ``scripts/paper_track_studies.py``) unstashes.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any

import torch

from ds_mission.analysis.trial_folder import CHECKPOINT, RESULT_FILE, trial_files, write_atomically

FOLDER = "unfinished"  # under a --publish folder
STASH_MAX_BYTES = 20_000_000  # larger trials (a SAC checkpoint holds its replay buffer) are not stashed


def trial_folders(root: Path) -> list[Path]:
    """The trial folders (``<study>/<config>/seed<k>``) under ``root`` that hold a checkpoint."""
    return sorted(path.parent for path in root.glob(f"*/*/seed*/{CHECKPOINT}")) if root.is_dir() else []


def finished_folder(folder: Path) -> bool:
    """Whether a trial folder holds a ``result.json`` of status ok."""
    result = folder / RESULT_FILE
    return result.exists() and json.loads(result.read_text()).get("status") == "ok"


def checkpoint_step(data: bytes | None) -> int:
    """The environment step of a ``last.ckpt``'s bytes; -1 for none."""
    if data is None:
        return -1
    return int(torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)["step"])


def _checkpoint(folder: Path) -> bytes | None:
    path = folder / CHECKPOINT
    return path.read_bytes() if path.exists() else None


def _replace_files(folder: Path, files: dict[str, bytes]) -> None:
    """``folder`` holds ``files`` (its earlier snapshots dropped), the checkpoint written last."""
    for old in folder.glob("snapshot_*.pt"):
        old.unlink()
    for name, data in sorted(files.items(), key=lambda item: item[0] == CHECKPOINT):
        write_atomically(folder / name, data)


def stash(out: Path, dest: Path, progress: Any = print) -> list[str]:
    """Copy each unfinished trial of ``out`` that is further on than its copy into
    ``dest/unfinished``, and drop the copies of trials finished in ``out``; the trials copied
    (``study/config/seed<k>``). A trial whose files exceed :data:`STASH_MAX_BYTES` is named and
    left out."""
    copied = []
    for folder in trial_folders(out):
        name = folder.relative_to(out)
        target = dest / FOLDER / name
        if finished_folder(folder):
            shutil.rmtree(target, ignore_errors=True)
            continue
        if (size := sum(path.stat().st_size for path in folder.glob("*") if path.is_file())) > STASH_MAX_BYTES:
            progress(f"{name}: not stashed ({size / 1e6:.1f} MB, more than {STASH_MAX_BYTES / 1e6:g} MB)")
            continue
        files = trial_files(folder)  # read at once: the trainer replaces last.ckpt atomically
        if checkpoint_step(files.get(CHECKPOINT)) > checkpoint_step(_checkpoint(target)):
            _replace_files(target, files)
            copied.append(str(name))
    _drop_empty_folders(dest / FOLDER)
    return copied


def unstash(dest: Path, out: Path, progress: Any = print) -> int:
    """Give ``out`` back each trial stashed in ``dest/unfinished`` whose folder there is not
    finished and holds an earlier checkpoint or none; how many."""
    given = 0
    for source in trial_folders(dest / FOLDER):
        name = source.relative_to(dest / FOLDER)
        folder = out / name
        step = checkpoint_step(_checkpoint(source))
        if finished_folder(folder) or checkpoint_step(_checkpoint(folder)) >= step:
            continue
        _replace_files(folder, {path.name: path.read_bytes() for path in source.iterdir() if path.is_file()})
        progress(f"{name}: continues from its stashed checkpoint at step {step}")
        given += 1
    return given


def _drop_empty_folders(root: Path) -> None:
    """Remove the folders under ``root`` (and ``root``) that hold no file."""
    if not root.is_dir():
        return
    for folder in sorted((p for p in root.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()
    if not any(root.iterdir()):
        root.rmdir()
