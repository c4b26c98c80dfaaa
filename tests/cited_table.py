"""A published ablation folder that cites one policy file, for the tests of ``python -m
ds_mission.recheck`` (tests/test_recheck.py, tests/test_bad_input.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

CITED = "policies/obs/E1/seed1.pt"


def write_cited_table(folder: Path, policy: Path | None, reported: float, own_missions: int) -> Path:
    """``folder/ablations.json`` citing ``folder/policies/obs/E1/seed1.pt`` (a copy of ``policy``;
    none for None) as obs E1 seed 1 with Test SR ``reported`` on the tables' ``own_missions`` test
    missions; returns ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    if policy is not None:
        (folder / CITED).parent.mkdir(parents=True)
        shutil.copy(policy, folder / CITED)
    row = {"seeds": [1], "policy_files": [CITED], "policy_file_test_sr": [reported]}
    table = {"budget": {"obs": {"test_episodes_per_snapshot": own_missions}}, "studies": {"obs": {"E1": row}}}
    (folder / "ablations.json").write_text(json.dumps(table))
    return folder
