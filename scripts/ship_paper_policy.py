"""Ship the paper-track policy: the observation study's E1 from its median run, with its report and card.

    python scripts/ship_paper_policy.py --sweep runs/paper [--workers 1] [--force]

Reads ``<sweep>/obs/E1/seed*/result.json`` (trials of ``python -m ds_mission.sweep --study obs
--profile paper_track``), picks the median run by Test SR (the lower middle one for an even
count), copies its final snapshot to ``ds_policy/policies/paper.pt``, runs the full evaluation
(``python -m ds_mission.evaluate --policy paper --suite all``, the evaluator's default counts) into
``docs/results/paper`` and writes the card ``ds_policy/policies/paper.md`` / ``.json`` from it.
Every path is checked first: fewer than one finished E1 trial, a missing snapshot, or an
existing ``paper.pt`` or report without ``--force`` is a one-line error and exit 2, with nothing
written.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from ds_mission.analysis.evaluate import main as evaluate_main
from ds_mission.exit_codes import ArgumentParser, fail
from ds_sim.command_line import check_output_dir, positive_int
from ds_policy.policy_card import main as card_main
from ds_policy.policy_file import POLICY_DIR

REPO = Path(__file__).resolve().parents[1]
NAME = "paper"


def median_run(sweep: Path) -> dict[str, Any]:
    """The finished E1 trial of ``sweep`` whose Test SR is the (lower) median; ValueError without one."""
    results = [json.loads(p.read_text()) for p in sorted((sweep / "obs" / "E1").glob("seed*/result.json"))]
    finished = sorted((r for r in results if r.get("status") == "ok"), key=lambda r: (r["test_sr"], r["seed"]))
    if not finished:
        raise ValueError(f"no finished E1 trial under {sweep / 'obs' / 'E1'} (run the observation study first)")
    chosen = finished[(len(finished) - 1) // 2]
    if not chosen["policy_files"] or not Path(chosen["policy_files"][-1]).is_file():
        raise ValueError(f"seed {chosen['seed']}'s final snapshot is missing: {chosen['policy_files'][-1:]}")
    return {**chosen, "of_seeds": [r["seed"] for r in finished], "test_srs": [r["test_sr"] for r in finished]}


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="python scripts/ship_paper_policy.py", description=__doc__)
    parser.add_argument("--sweep", type=Path, required=True, help="the sweep's --out folder (holds obs/E1/seed*)")
    parser.add_argument("--workers", type=positive_int, default=1, help="Ray workers of the evaluation")
    parser.add_argument("--force", action="store_true", help="replace an existing paper.pt, its card and report")
    args = parser.parse_args(argv)
    target, report = POLICY_DIR / f"{NAME}.pt", REPO / "docs" / "results" / NAME
    try:
        chosen = median_run(args.sweep)
        existing = [p for p in (target, report) if p.exists()]
        if existing and not args.force:
            raise ValueError(f"{', '.join(map(str, existing))} exist: give --force to replace them")
        check_output_dir(report)
    except ValueError as exc:
        return fail("ship_paper_policy", exc)
    print(f"E1 seeds {chosen['of_seeds']} have Test SR {[round(v, 4) for v in chosen['test_srs']]}; "
          f"the median run is seed {chosen['seed']} ({chosen['test_sr']:.4f}): {chosen['policy_files'][-1]}", flush=True)
    shutil.copyfile(chosen["policy_files"][-1], target)
    shutil.rmtree(report, ignore_errors=True)
    # paths as the commands are typed from here (the report and the card quote them)
    shown_report, shown_card = os.path.relpath(report), os.path.relpath(POLICY_DIR / NAME)
    code = evaluate_main(["--policy", NAME, "--suite", "all", "--out", shown_report, "--workers", str(args.workers)])
    if code != 0:
        return code
    code = card_main([os.path.relpath(target), "--report", shown_report, "--robustness", shown_report,
                      "--out", shown_card])
    if code == 0:
        add_selection(POLICY_DIR / NAME, chosen)
    return code


def add_selection(card: Path, chosen: dict[str, Any]) -> None:
    """Say on the card (``card.md`` / ``card.json``) which E1 runs the policy was chosen from."""
    seeds = ", ".join(f"{seed}: {100 * sr:.1f} %" for seed, sr in zip(chosen["of_seeds"], chosen["test_srs"]))
    line = (f"The median of the finished E1 runs of the observation study by Test SR (seed: Test SR, 5 snapshots "
            f"x 1000 missions): {seeds}. Chosen: seed {chosen['seed']}, its final snapshot "
            f"(`python scripts/ship_paper_policy.py`).")
    md = card.with_suffix(".md")
    text = md.read_text().split("\n## Selection\n")[0].rstrip("\n")  # a card made again has one
    md.write_text(f"{text}\n\n## Selection\n\n{line}\n")
    data = json.loads(card.with_suffix(".json").read_text())
    data["selection"] = {"seed": chosen["seed"], "of_seeds": chosen["of_seeds"], "test_srs": chosen["test_srs"]}
    card.with_suffix(".json").write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    sys.exit(main())
