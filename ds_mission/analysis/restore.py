"""Give a sweep's lost ``--out`` back its finished trials from the published tables.

    python -m ds_mission.restore --published docs/results/ablations --out runs/paper

A sweep keeps its trials in ``--out``, a folder outside the repository that a new machine does
not have; ``--publish`` copies the tables into the repository, with each trial's final snapshot
policy and training log (:func:`~ds_mission.analysis.ablation_report.publish`). This command
writes back into ``--out``, for every finished trial of the published ``ablations.json`` whose
folder there holds no ``result.json``:

- ``result.json``: the trial as its sweep plans it (the study's own profile and overrides, the
  published budget, seed and thread count, so that the sweep's identity check holds), with the
  Test SR of each snapshot, the Training SR, steps and CPU minutes as published, and
  ``restored_from`` naming the folder;
- ``published.pt``: the published policy, its one snapshot file (the others are not published:
  the Test SR is not measured again);
- ``log.csv``: where it was published (the curves and the curriculum's range);
- ``extras.json``: the two-phase figures, curriculum range and paper-range Test SR of the table,
  keyed to the restored files (:func:`~ds_mission.analysis.trial_analysis.extras_key`).

and ``--out/ablations.json``, where there is none, as published with each row's files naming the
restored copies. The sweep's own command then skips those trials and keeps them in its tables.
It also gives back the unfinished trials that a sweep stashed in ``--published/unfinished``
(:mod:`ds_mission.analysis.unfinished`), each where its folder in ``--out`` is not as far on:
the sweep's command continues them from their checkpoints.
A trial that ``--out`` still holds is never touched; one without a published policy, and every
study that is not a built-in one, is left out and named. Refused, before anything is written
(exit 2, one line): a ``--published`` with neither ``ablations.json`` nor ``unfinished/``, an
``--out`` that cannot be written.
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ds_mission.analysis.ablation_report import published_file
from ds_mission.analysis.sweep import STUDIES, Trial, load_study
from ds_mission.analysis.trial_folder import RESULT_FILE, trial_dir, write_atomically
from ds_mission.analysis.trial_analysis import EXTRAS_FILE, extras_key
from ds_mission.analysis.unfinished import FOLDER as UNFINISHED, unstash
from ds_sim.command_line import ArgumentParser, check_output_dir, fail

TOOL = "python -m ds_mission.restore"
POLICY = "published.pt"  # a restored trial's one snapshot


def restored_trial(out: Path, study: str, config: str, seed: int,
                   budget: dict[str, Any]) -> Trial:
    """The trial the sweep plans for (``study``, ``config``, ``seed``) at the published ``budget``."""
    own_profile, overrides = load_study(study)[1][config]
    return Trial(study, config, seed, own_profile or budget["profile"], tuple(overrides),
                 float(budget.get("minutes_per_trial") or 0.0), budget["test_episodes_per_snapshot"],
                 str(trial_dir(out, study, config, seed)), "cuda" if budget.get("gpus_per_trial") else "cpu",
                 int(budget.get("steps_per_trial") or 0), int(budget.get("threads_per_trial", 1)))


def restore_trial(published: Path, trial: Trial, row: dict[str, Any], index: int) -> dict[str, Any]:
    """Write the files of ``trial`` (the ``index``-th seed of the published ``row``) into its
    folder; its result."""
    folder = Path(trial.run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(published / row["policy_files"][index], folder / POLICY)
    log = published_file(published, "logs", trial.study, trial.config, trial.seed)
    if log.exists():
        shutil.copyfile(log, folder / "log.csv")
    result = {**asdict(trial), "status": "ok", "error": "", "training_sr": row["training_sr"][index],
              "test_sr": row["test_sr"][index], "snapshot_test_sr": row["snapshot_test_sr"][index],
              "policy_files": [str(folder / POLICY)], "steps": row["steps"][index],
              "cpu_minutes": row["cpu_minutes"][index], "outputs": "restored", "restored_from": str(published)}
    extras = {"key": extras_key(result), "two_phase": row["two_phase"][index],
              "curriculum_range_deg": row["curriculum_range_deg"][index],
              "test_sr_paper_range": (row.get("test_sr_paper_range") or [None] * len(row["seeds"]))[index]}
    (folder / EXTRAS_FILE).write_text(json.dumps(extras, indent=1))
    write_atomically(folder / RESULT_FILE, json.dumps(result, indent=1).encode())  # last: the trial is done
    return result


def restore(published: Path, out: Path, progress: Any = print) -> int:
    """Restore every finished published trial that ``out`` lacks and every stashed unfinished one
    further on than its folder there (module docstring); how many."""
    out.mkdir(parents=True, exist_ok=True)
    restored = unstash(published, out, progress)
    if not (published / "ablations.json").exists():
        return restored
    data = json.loads((published / "ablations.json").read_text())
    for study, table in data["studies"].items():
        if study not in STUDIES:
            progress(f"{study}: not a built-in study, left out")
            continue
        for config, row in table.items():
            files: list[list[str]] = []
            for index, seed in enumerate(row["seeds"]):
                trial = restored_trial(out, study, config, seed, data["budget"][study])
                policy = row["policy_files"][index]
                if trial.result_path.exists():
                    progress(f"{study} {config} seed {seed}: {trial.result_path} exists, kept")
                    files.append(json.loads(trial.result_path.read_text())["policy_files"])
                elif row["status"][index] != "ok" or not (policy or "").startswith("policies/"):
                    progress(f"{study} {config} seed {seed}: no published policy ({policy}), left out")
                    files.append([])
                else:
                    files.append(restore_trial(published, trial, row, index)["policy_files"])
                    restored += 1
            row["policy_files"] = files
    if not (out / "ablations.json").exists():
        (out / "ablations.json").write_text(json.dumps(data, indent=1))
    return restored


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog=TOOL, description=__doc__.split("\n\n")[0])
    parser.add_argument("--published", type=Path, required=True, help="a --publish folder (docs/results/ablations)")
    parser.add_argument("--out", type=Path, required=True, help="the sweep's --out to give the trials back to")
    args = parser.parse_args(argv)
    try:
        if not ((args.published / "ablations.json").is_file() or (args.published / UNFINISHED).is_dir()):
            raise ValueError(f"--published {args.published}: no ablations.json and no {UNFINISHED}/ there")
        check_output_dir(args.out)
    except ValueError as exc:
        return fail(TOOL, exc)
    count = restore(args.published, args.out.absolute())
    print(f"{count} trials restored into {args.out}; the sweep's own command continues from there", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
