"""One study of a published ablation folder as one short table, the README's: per configuration its
seeds, its Test SR over seeds beside the paper's, the share of successful flights with a t*, the
psi_t range its curriculum reached, and each cited policy file's Test SR as reported and on the
unseen missions of the folder's recheck (:mod:`ds_mission.analysis.recheck`).

    python -m ds_mission.summary --published docs/results/ablations/paper_steps [--study obs ...]

Prints Markdown to stdout and writes nothing. Success rates in percent: Test SR is each seed's
5-snapshot mean, then mean +- std (ddof 1) over seeds; the t* share is over each trial's final
snapshot's successful flights. A cited file the recheck has not flown, or flew at another
reported value (a recheck older than the table), reads "not rechecked".

Refused (exit 2, one line): a ``--published`` without ``ablations.json`` or whose table is not an
ablation table, a ``--study`` that table does not hold.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from ds_mission.analysis.ablation_report import PAPER, percent_mean_std
from ds_mission.analysis.recheck import FOLDER as RECHECK_FOLDER
from ds_mission.analysis.recheck import RESULT as RECHECK_RESULT
from ds_mission.analysis.recheck import TABLE, RowKey, measured_rates, read_table
from ds_mission.analysis.trial_analysis import PAPER_PSI_T_RANGES
from ds_sim.command_line import SUCCESS, ArgumentParser, fail

TOOL = "python -m ds_mission.summary"
FEW_FLIGHTS = 50  # a t* share over fewer successful flights than this says over how many
# what a configuration's name does not say, in the summary's first column
LABELS = {"E4": "polar", "E4_sincos": "not the paper's", "G1": "geocentric", "E0": "no wind", "E0'": "no airspeed",
          "rwd1": "progress and energy", "rwd2": "progress only", "rwd3": "energy only", "rwd4": "state changes"}


Rechecked = tuple[dict[RowKey, float], int | None]


def rechecked_rates(published: Path) -> Rechecked:
    """From ``published/recheck/recheck.json``: (study, configuration, seed, reported Test SR) ->
    the rate on unseen missions, and how many missions each file flew; ({}, None) without one."""
    path = published / RECHECK_FOLDER / RECHECK_RESULT
    if not path.is_file():
        return {}, None
    found = json.loads(path.read_text())
    return measured_rates(found), int(found["episodes"])


def success_rate_words(name: str, row: dict[str, Any]) -> str:
    """Test SR over seeds, with the Test SR over the paper's psi_t range where the paper trained
    this configuration on a narrower one."""
    words = percent_mean_std(row["test_sr"])
    if name in PAPER_PSI_T_RANGES and any(v is not None for v in row.get("test_sr_paper_range", [])):
        lo, hi = PAPER_PSI_T_RANGES[name]
        words += f" ({percent_mean_std(row['test_sr_paper_range'])} over the paper's {lo:.0f}-{hi:.0f} deg)"
    return words


def t_star_words(row: dict[str, Any]) -> str:
    """The t* share over seeds, and over how many flights where they are few."""
    words = percent_mean_std(row.get("t_star_share", []))
    flights = sum((phase or {}).get("successful_flights", 0) for phase in row.get("two_phase", []))
    if words != "-" and flights < FEW_FLIGHTS:
        words += f" (of {flights} flight{'' if flights == 1 else 's'})"
    return words


def summary_lines(data: dict[str, Any], studies: list[str], recheck: Rechecked) -> list[str]:
    """The Markdown table of ``studies`` in the published table ``data`` (the rows of each study
    after the first named ``study: configuration``), each cited file beside ``recheck``
    (:func:`rechecked_rates`)."""
    rechecked, episodes = recheck
    lines = ["| configuration | seeds | Test SR over seeds (%) | the paper (%) | successful flights with a t* (%) | "
             f"psi_t reached (deg) | cited files, per seed: reported / {episodes or 'no'} unseen missions (%) |",
             "|---|---|---|---|---|---|---|"]
    rows = [(study, name, row) for study in studies for name, row in data["studies"][study].items()]
    for study, name, row in rows:
        label = f"{name} ({LABELS[name]})" if name in LABELS else name
        label = label if study == studies[0] else f"{study}: {label}"
        reached = ", ".join(sorted({f"[{lo:.0f}, {hi:.0f}]" for lo, hi in filter(None, row.get("curriculum_range_deg", []))}))
        files = []
        for seed, reported in zip(row["seeds"], row.get("policy_file_test_sr", [])):
            if reported is None:
                continue
            found = rechecked.get((study, name, int(seed), float(reported)))
            files.append(f"{100 * reported:.1f} / " + ("not rechecked" if found is None else f"{100 * found:.1f}"))
        training, test = PAPER.get(study, {}).get(name, ("-", "-"))
        paper = f"- (Training SR {training})" if test == "-" and training != "-" else test  # E0': it never learns
        lines.append(f"| {label} | {len(row['seeds'])} | {success_rate_words(name, row)} | {paper} | "
                     f"{t_star_words(row)} | {reached or '-'} | "
                     f"{', '.join(files) or '-'} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog=TOOL, description=__doc__.split("\n\n")[0])
    parser.add_argument("--published", type=Path, required=True, help="a published ablation folder")
    parser.add_argument("--study", action="append", dest="studies", default=None,
                        help="a study of its table to summarise (again for more, in one table; default obs)")
    args = parser.parse_args(argv)
    try:
        data = read_table(args.published)
        try:
            studies = data["studies"]
            asked = args.studies or ["obs"]
            for study in asked:
                if study not in studies:
                    raise LookupError(f"--study {study!r}: {args.published / TABLE} holds {sorted(studies)}")
            lines = summary_lines(data, asked, rechecked_rates(args.published))
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"--published {args.published}: {TABLE} (or its recheck) is not an ablation table "
                             f"({exc!r})") from None
    except (LookupError, ValueError) as exc:
        return fail(TOOL, exc)
    print("\n".join(lines))
    return SUCCESS


if __name__ == "__main__":
    sys.exit(main())
