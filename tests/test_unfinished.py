"""Unfinished trials carried to a new machine: stashed beside the published tables while they
run, given back to a lost --out, continued by the sweep from their checkpoint, and dropped once
they finish."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from ds_mission.analysis.restore import main as restore_main
from ds_mission.analysis.sweep import main as sweep_main
from ds_mission.analysis.unfinished import FOLDER, stash, unstash

TRIAL = ("obs", "E1", "seed1")


def _trial(root, step, finished=False, snapshots=(1,)):
    """A trial folder under ``root`` with a checkpoint at ``step``, a log and ``snapshots``."""
    folder = root.joinpath(*TRIAL)
    folder.mkdir(parents=True, exist_ok=True)
    torch.save({"step": step}, folder / "last.ckpt")
    (folder / "log.csv").write_text(f"step\n{step}\n")
    (folder / "config.json").write_text("{}")
    for old in folder.glob("snapshot_*.pt"):
        old.unlink()
    for k in snapshots:
        (folder / f"snapshot_{k}.pt").write_bytes(b"policy %d" % k)
    if finished:
        (folder / "result.json").write_text(json.dumps({"status": "ok"}))
    return folder


def _files(folder):
    return {path.name: path.read_bytes() for path in folder.iterdir()} if folder.exists() else {}


@pytest.mark.parametrize("stashed_step, running_step, copied", [
    (None, 100, True),  # nothing stashed yet
    (100, 100, False),  # the stash is as far on
    (100, 200, True),  # the run went on
    (300, 200, False),  # the stash is further on (another machine's): kept
])
def test_stash_copies_a_running_trial_only_when_it_is_further_on(tmp_path, stashed_step, running_step, copied):
    dest = tmp_path / "published"
    if stashed_step is not None:
        _trial(dest / FOLDER, stashed_step, snapshots=(1, 2))
    before = _files(dest.joinpath(FOLDER, *TRIAL))
    running = _trial(tmp_path / "out", running_step)
    assert stash(tmp_path / "out", dest) == (["obs/E1/seed1"] if copied else [])
    assert _files(dest.joinpath(FOLDER, *TRIAL)) == (_files(running) if copied else before)


@pytest.mark.parametrize("out_state, given", [
    ("missing", True),  # a new machine
    ("behind", True),  # an older checkpoint
    ("level", False),
    ("finished", False),  # finished there: never touched
])
def test_unstash_gives_back_only_what_the_folder_lacks(tmp_path, out_state, given):
    dest = tmp_path / "published"
    stashed = _trial(dest / FOLDER, 200)
    out = tmp_path / "out"
    if out_state != "missing":
        _trial(out, 100 if out_state == "behind" else 200, finished=out_state == "finished", snapshots=(7,))
    before = _files(out.joinpath(*TRIAL))
    assert unstash(dest, out, progress=lambda line: None) == int(given)
    after = _files(out.joinpath(*TRIAL))
    if given:
        assert after == _files(stashed)  # the older snapshots gone with the older checkpoint
    else:
        assert after == before


def test_a_finished_trial_leaves_no_stash(tmp_path):
    dest = tmp_path / "published"
    _trial(dest / FOLDER, 100)
    _trial(tmp_path / "out", 200, finished=True)
    assert stash(tmp_path / "out", dest) == [] and not (dest / FOLDER).exists()


@pytest.mark.slow
def test_a_stashed_trial_continues_on_a_new_machine_and_ends_as_one_run(tmp_path, capsys):
    """A sweep whose trial stops half-way (stop_at_steps) stashes its checkpoint in --publish;
    with --out lost, restore gives it back and the sweep's command continues it to its budget."""
    tiny = ["total_steps=8192", "eval_every_steps=100000000", "snapshot_fractions=(0.5,1.0)",
            "env.max_decisions=40", "checkpoint_every_steps=100000000"]
    study = tmp_path / "study.json"
    argv = ["--study", str(study), "--seeds", "1", "--budget-minutes", "5", "--profile", "tiny", "--episodes", "4",
            "--workers", "1", "--publish", str(tmp_path / "docs")]
    study.write_text(json.dumps([{"name": "E1", "overrides": [*tiny, "stop_at_steps=4096"]}]))
    assert sweep_main([*argv, "--out", str(tmp_path / "lost")]) == 1  # stopped: a failed trial, its files kept
    stashed = tmp_path / "docs" / FOLDER / "study" / "E1" / "seed1"
    assert torch.load(stashed / "last.ckpt", weights_only=False)["step"] == 4096
    assert "study/E1/seed1: its checkpoint stashed in" in capsys.readouterr().out

    out = tmp_path / "new"
    assert restore_main(["--published", str(tmp_path / "docs"), "--out", str(out)]) == 0
    study.write_text(json.dumps([{"name": "E1", "overrides": [*tiny, "stop_at_steps=0"]}]))  # resumed: no stop
    assert sweep_main([*argv, "--out", str(out)]) == 0
    assert torch.load(out / "study" / "E1" / "seed1" / "last.ckpt", weights_only=False)["step"] == 8192
    log = (out / "study" / "E1" / "seed1" / "log.csv").read_text()
    assert log.startswith("step,") and log.count("\nstep,") == 0  # one log, continued
    assert not (tmp_path / "docs" / FOLDER).exists()  # finished: its stash dropped
    table = json.loads((tmp_path / "docs" / "ablations.json").read_text())["studies"]["study"]["E1"]
    assert table["status"] == ["ok"] and table["steps"] == [8192]


def test_a_trial_too_large_to_commit_is_named_and_not_stashed(tmp_path, monkeypatch):
    from ds_mission.analysis import unfinished

    monkeypatch.setattr(unfinished, "STASH_MAX_BYTES", 100)  # a SAC checkpoint, with its replay buffer
    (_trial(tmp_path / "out", 100) / "last.ckpt").write_bytes(b"x" * 200)
    said = []
    assert stash(tmp_path / "out", tmp_path / "published", progress=said.append) == []
    assert said == ["obs/E1/seed1: not stashed (0.0 MB, more than 0.0001 MB)"] and not (tmp_path / "published").exists()


def test_a_stashed_checkpoint_is_not_ignored_by_git_so_it_can_be_committed():
    repo = Path(__file__).resolve().parents[1]
    if shutil.which("git") is None or not (repo / ".git").exists():
        pytest.skip("not a git checkout")

    def ignored(path: str) -> bool:
        return subprocess.run(["git", "-C", str(repo), "check-ignore", "-q", path], check=False).returncode == 0

    stashed = f"docs/results/ablations/paper_steps/{FOLDER}/{'/'.join(TRIAL)}/last.ckpt"
    assert not ignored(stashed), f"{stashed} is git-ignored: a new machine could not continue the trial"
    assert ignored("runs/paper/obs/E1/seed1/last.ckpt") and ignored("last.ckpt")  # other checkpoints stay out
