"""A shipped policy's card: how it was trained and how it does, as Markdown and JSON.

    python -m ds_policy.policy_card ds_policy/policies/ppo.pt --report DIR --out ds_policy/policies/ppo \
        [--stages runs/default]

``DIR`` is the output of ``python -m ds_mission.evaluate --policy <file> --suite test --out DIR``;
``--robustness GDIR`` (an ``--suite generalization`` output) adds its robustness checks, and the
card ends with a comparison against the other shipped policies (their cards' JSON beside it).
The card quotes the policy's own metadata (training command, steps, wall time, the selection
evaluations during training); with ``--stages ROOT [--through STAGE]`` it lists the
stages of ``PPO_POLICY_STAGES`` with the steps and minutes of their ``ROOT/<stage>/log.csv``
(without it, the ``--init-from`` stages the metadata lists, after any ``--earlier-stage RUN_DIR
COMMAND``, where their logs exist; ``--stages-from CARD.json``: the stages an earlier card of the
same policy recorded, for a policy whose run logs are gone), and the test
report's headline numbers (success, crash
and timeout rates with Wilson intervals, success by psi_t and w_ref bins). It writes
``<out>.md`` and ``<out>.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
from pathlib import Path
from typing import Any

from ds_policy.config import OUTSIDE_PAPER_DISTRIBUTION, PAPER_TRACK_PROFILES, PPO_POLICY_STAGES, stage_command
from ds_policy.policy_file import read_metadata
from ds_sim.outcomes import OUTCOME_NAMES


def _pct(value: float) -> str:
    return f"{100 * value:.1f} %"


def _stage(command: str, run_dir: Path) -> dict[str, Any]:
    rows = list(csv.DictReader((run_dir / "log.csv").open()))
    return {"command": command, "steps": int(rows[-1]["step"]), "minutes_at_end": float(rows[-1]["minutes"])}


def stage_history(root: Path, through: str) -> list[dict[str, Any]]:
    """Command, final step and cumulative minutes of the default-policy stages under ``root``
    up to and including ``through``."""
    names = list(PPO_POLICY_STAGES)
    return [_stage("python -m ds_policy.train " + " ".join(stage_command(str(root), name)), root / name)
            for name in names[: names.index(through) + 1]]


def metadata_stages(meta: dict[str, Any], earlier: list[tuple[str, str]] = ()) -> list[dict[str, Any]] | None:
    """The stages a policy's metadata lists (``--init-from`` chains), after the ``earlier``
    (run directory, command) pairs of stages run before the metadata kept a list, with steps and
    minutes from each run directory's log.csv; None for a single stage or where a log is missing."""
    stages = [{"run_dir": run_dir, "command": command} for run_dir, command in earlier]
    stages += meta["training"].get("stages") or []
    if len(stages) < 2 or not all((Path(s["run_dir"]) / "log.csv").exists() for s in stages):
        return None
    return [_stage(s["command"], Path(s["run_dir"])) for s in stages]


def checks_table(checks: dict[str, Any]) -> list[str]:
    """Markdown rows of the generalization suite's robustness checks (its ``checks`` numbers)."""
    lines = ["| check | bar | n | success [Wilson 95 %] | crashes / timeouts | met |", "|---|---|---|---|---|---|"]
    for name, c in checks.items():
        met = {True: "yes", False: "**no**", None: "-"}[c["met"]]
        if "cells" in c:
            listed = ", ".join(f"({v:g} m/s, {h:g} deg): {k}/{t}" for v, h, k, t in c["cells"]) or "none"
            lines.append(f"| {name} | none | {c['of']} cells | | {listed} | {met} |")
            continue
        bar = "-" if c["target"] is None else f">= {100 * c['target']:.0f} %"
        lines.append(f"| {name} | {bar} | {c['trials']} | {_pct(c['success_rate'])} "
                     f"[{_pct(c['ci_low'])}, {_pct(c['ci_high'])}] | {c['crashes']} / {c['timeouts']} | {met} |")
    return lines


def comparison(policy_path: Path, numbers: dict[str, Any]) -> list[str]:
    """A table of this policy beside the other shipped policies whose card JSON lies next to it."""
    cards = {policy_path.stem: numbers}
    for other in sorted(policy_path.parent.glob("*.json")):
        if other.stem != policy_path.stem and (other.with_suffix(".pt")).exists():
            cards[other.stem] = json.loads(other.read_text())
    names = sorted({name for c in cards.values() for name in c.get("checks", {}) if "cells" not in c["checks"][name]})
    lines = ["| policy | algorithm | steps | minutes | Test SR | " + " | ".join(names) + " |",
             "|---|---|---|---|---|" + "---|" * len(names)]
    for stem, c in cards.items():
        checks = c.get("checks", {})
        cells = [_pct(checks[n]["success_rate"]) if n in checks else "not run" for n in names]
        lines.append(f"| `{stem}.pt` | {c['algorithm'].upper()} | {c['training_steps'] / 1e6:.1f} M | "
                     f"{c['training_wall_time_s'] / 60:.0f} | {_pct(c['test']['success']['rate'])} | "
                     + " | ".join(cells) + " |")
    return lines


def training_aids(env: dict[str, Any]) -> list[str]:
    """The training aids of a run's ``EnvSettings`` (as stored in the policy's metadata), in words."""
    aids = []
    if env.get("weak_wind_fraction", 0) > 0:
        aids.append(f"{env['weak_wind_fraction']:.0%} of the episodes with w_ref ~ U{list(env['weak_wind_range'])} m/s")
    if env.get("psi_t_edge_fraction", 0) > 0:
        aids.append(f"{env['psi_t_edge_fraction']:.0%} with psi_t from the ends of the curriculum's range")
    if env.get("far_target_fraction", 0) > 0:
        aids.append(f"{env['far_target_fraction']:.0%} of the static targets at d_t ~ U{list(env['far_target_range'])} m")
    late = f" from {env.get('aids_from', 0):.0%} of the run on" if env.get("aids_from", 0) > 0 else ""
    if env.get("moving_target_fraction", 0) > 0:
        aids.append(f"{env['moving_target_fraction']:.0%} of the targets moving at U{list(env['moving_target_speed'])} m/s"
                    f", headings U{list(env['moving_target_heading_deg'])} deg from the bearing{late}")
    if env.get("obs_noise", 0) > 0:
        aids.append(f"sigma = {env['obs_noise']:g} noise on the normalised observation{late}")
    return aids


def training_profile(command: str) -> str | None:
    """The ``--config`` profile of a recorded ``python -m ds_policy.train`` command (None without one)."""
    tokens = shlex.split(command)
    for flag, value in zip(tokens, tokens[1:] + [""]):
        if flag == "--config":
            return value
        if flag.startswith("--config="):
            return flag.split("=", 1)[1]
    return None


def track_line(env: dict[str, Any], aids: list[str], profile: str | None) -> str:
    """The card's line on the training distribution: the paper track (a profile of
    ``PAPER_TRACK_PROFILES``, nothing outside the paper's distribution; a re-weighting inside it
    named), another run on the paper's distribution only, or the product's training aids."""
    outside = any(env.get(k, 0) > 0 for k in OUTSIDE_PAPER_DISTRIBUTION)
    if env and not outside:
        track = "Paper track: trained" if profile in PAPER_TRACK_PROFILES else \
            f"Trained (profile `{profile or 'not recorded'}`, not the paper track's protocol)"
        return (f"{track} on the paper's distribution only (static targets at 512 m, clean observations, "
                "the unmodulated layer), so its distance, moving-target, noise and wind-modulation tests are out of "
                f"distribution, as in the paper; re-weighted inside that distribution: {'; '.join(aids) or 'none'}.")
    return (f"Training aids (the paper reports none; selection and test are clean, static, at 512 m): "
            f"{'; '.join(aids) if aids else 'none'}.")


def card(policy_path: Path, report: dict[str, Any], report_dir: str,
         stages: list[dict[str, Any]] | None = None, robustness: dict[str, Any] | None = None,
         robustness_dir: str = "") -> tuple[str, dict[str, Any]]:
    meta = read_metadata(policy_path)
    training = meta["training"]
    aids = training_aids(training.get("config", {}).get("env", {}))
    test = report["suites"]["test"]
    first = test["policies"][0]
    listed = training.get("stages") or []  # the command that started the (last) stage, not a resume
    stages = stages or [{"command": listed[-1]["command"] if listed else training["command"], "steps": training["steps"]}]
    resumed = [f"Paused and resumed on the way; last resumed with `{training['command']}`.", ""] \
        if "--resume" in training["command"] else []
    total_steps = sum(s["steps"] for s in stages)
    steps_at_export = sum(s["steps"] for s in stages[:-1]) + training["steps"]
    numbers = {
        "policy": str(policy_path), "algorithm": meta["algorithm"], "observation_set": meta["observation_set"],
        "reward": meta["reward"], "training_steps": steps_at_export, "training_steps_all_stages": total_steps, "training_wall_time_s": training["wall_time_s"],
        "stages": stages, "test": {k: first[k] for k in (*OUTCOME_NAMES, "crash_reasons")},
        "test_command": report["command"], "test_seed": report["seed"], "episodes": first["episodes"],
        "by_bin": test["by_bin"], "selection_evaluations": training.get("evaluations", []),
        "git_commit": meta.get("git_commit"),
    }
    lines = [
        f"# Policy card: `{policy_path.name}`",
        "",
        f"{meta['algorithm'].upper()}, observation set {meta['observation_set']}, reward {meta['reward']}; "
        f"the exported network is from {steps_at_export / 1e6:.1f} M environment steps and "
        f"{training['wall_time_s'] / 60:.0f} min (wall time) of training on this 2-core CPU machine "
        f"(step {training['steps'] / 1e6:.1f} M of the last of {len(stages)} stage(s), which ran "
        f"{total_steps / 1e6:.1f} M steps in all).",
        "",
        "## Training",
        "",
        *[f"{i + 1}. `{s['command']}` ({s['steps'] / 1e6:.1f} M steps)" for i, s in enumerate(stages)],
        "",
        *resumed,
        track_line(training.get("config", {}).get("env", {}), aids, training_profile(training["command"])),
        "",
        f"Git commit of the training code: `{meta.get('git_commit')}`.",
        "",
        "## Test (the paper's test distribution, fixed seeds)",
        "",
        f"Command: `{report['command']}` (seed {report['seed']}, {first['episodes']} episodes); full report in "
        f"`{report_dir}/report.md`.",
        "",
        "| outcome | rate | Wilson 95 % | count |",
        "|---|---|---|---|",
    ]
    for name in OUTCOME_NAMES:
        o = first[name]
        lines.append(f"| {name} | {_pct(o['rate'])} | [{_pct(o['ci_low'])}, {_pct(o['ci_high'])}] | {o['count']} |")
    lines += ["", "Paper (E1, Rwd.1, 2e8 steps on a GPU cluster): Test SR 97.3 % +- 0.8 %.", ""]
    for key, label in (("psi_t_deg", "psi_t (deg)"), ("w_ref", "w_ref (m/s)")):
        success = test["by_bin"][key]["success"]
        edges = success["edges"]
        lines += [f"Success by {label}:", "", "| bin | " + " | ".join(
            f"{edges[i]:g}-{edges[i + 1]:g}" for i in range(len(edges) - 1)) + " |",
            "|---|" + "---|" * (len(edges) - 1),
            "| SR | " + " | ".join("-" if r is None else f"{100 * r:.0f}" for r in success["rate"]) + " |",
            "| n | " + " | ".join(str(n) for n in success["trials"]) + " |", ""]
    if robustness is not None:
        general = robustness["suites"]["generalization"]
        numbers["checks"] = general["checks"]
        numbers["robustness_command"] = robustness["command"]
        noise = general["noise"]
        lines += ["## Robustness (out of distribution)", "",
                  f"Command: `{robustness['command']}`; full report in `{robustness_dir}/report.md`.", "",
                  *checks_table(general["checks"]), "",
                  "Success by observation noise sigma (on the normalised observation, `docs/physics.md`): "
                  + "; ".join(f"{x:g}: {_pct(r)}" for x, r in zip(noise["x_values"], noise["success_rate"]))
                  + f" ({int(noise['trials'][0])} missions each).", ""]
    lines += ["## Beside the other shipped policies", "", *comparison(policy_path, numbers), ""]
    return "\n".join(lines), numbers


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy", type=Path)
    parser.add_argument("--report", type=Path, required=True, help="a ds_mission.analysis.evaluate --suite test output folder")
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    parser.add_argument("--robustness", type=Path, default=None,
                        help="a ds_mission.evaluate --suite generalization output folder")
    parser.add_argument("--stages", type=Path, default=None, help="run root of the default-policy stages")
    parser.add_argument("--through", choices=list(PPO_POLICY_STAGES), default=list(PPO_POLICY_STAGES)[-1],
                        help="the stage the policy comes from")
    parser.add_argument("--stages-from", type=Path, default=None,
                        help="an earlier card (JSON) of this policy: reuse the stages it lists")
    parser.add_argument("--earlier-stage", nargs=2, action="append", default=[], metavar=("RUN_DIR", "COMMAND"),
                        help="a stage run before the policy's metadata listed stages (repeat, oldest first)")
    args = parser.parse_args(argv)
    report = json.loads((args.report / "report.json").read_text())
    if args.stages_from:
        stages = json.loads(args.stages_from.read_text())["stages"]
    elif args.stages:
        stages = stage_history(args.stages, args.through)
    else:
        stages = metadata_stages(read_metadata(args.policy), [tuple(pair) for pair in args.earlier_stage])
    robustness = json.loads((args.robustness / "report.json").read_text()) if args.robustness else None
    text, numbers = card(args.policy, report, str(args.report), stages, robustness, str(args.robustness or ""))
    args.out.with_suffix(".md").write_text(text)
    args.out.with_suffix(".json").write_text(json.dumps(numbers, indent=1))
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
