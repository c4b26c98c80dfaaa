"""Bad input, one table for every command (docs/bad-input.md): each row is a command, the bad
input, the exit code it must give, and what must hold afterwards (nothing written or lost, or
the damaged part said and the intact part used). Commands run in-process through their
``main(argv)``; every refusal is one line on stderr naming the command, never a traceback."""

from __future__ import annotations

import csv
import json
import os
import shutil
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import compare_policy  # noqa: E402
from cited_table import write_cited_table  # noqa: E402
import fly_gym  # noqa: E402
import plot_bag  # noqa: E402
import record_video  # noqa: E402
import replay  # noqa: E402
import run_stack  # noqa: E402
import paper_track_studies  # noqa: E402
import ship_paper_policy  # noqa: E402
import swap_policy  # noqa: E402
from ds_mission.analysis import evaluate  # noqa: E402
from ds_mission.analysis import recheck, restore, study_summary, sweep  # noqa: E402
from ds_mission.analysis.optimal_control import cli as optimal_control  # noqa: E402
from ds_mission import foxglove_live, mission_node, recorder  # noqa: E402
from ds_mission.bag import BagWriter  # noqa: E402
from ds_msgs_py.topics import TOPICS  # noqa: E402
from ds_policy import observation_node, policy_node, train  # noqa: E402
from ds_policy.policy_file import POLICY_DIR, read_metadata  # noqa: E402
from ds_sim import sim_node  # noqa: E402

CANNOT_RUN, SUCCESS, FLIGHT_FAILED = 2, 0, 1


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and modification time (ns)."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def read_only(folder: Path) -> Path:
    """A folder nothing can be written in, even by root (chattr +i where chmod is not enough)."""
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o555)
    if os.geteuid() == 0 and subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        pytest.skip("running as root without chattr: no folder is read-only")
    return folder


def writable_again(folder: Path) -> None:
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    folder.chmod(0o755)


# --------------------------------------------------------------------------- bags for the rows
def write_bag(folder: Path, policy: str = "default") -> Path:
    """A finalised bag of a flight of ``policy``: its mission (/ds/mission with the policy's env
    config), 40 states, observations and the actions that answered them."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
    from geometry_msgs.msg import Vector3Stamped

    meta = read_metadata(policy)
    specs = [TOPICS[name] for name in ("/ds/mission", "/ds/state_vector", "/ds/observation", "/ds/action")]
    writer = BagWriter(folder / "bag", specs, chunk_bytes=2048)
    mission = {"episode": 0, "seed": 1, "options": {}, "config": meta["env_config"], "target": [0.0, 512.0],
               "target_velocity": [0.0, 0.0]}
    writer.write("/ds/mission", 1, serialize_message(String(data=json.dumps(mission))))
    for k in range(40):
        t_ns = 1_000_000 + k * 59_000_000
        sv = Float64MultiArray(data=[12.0, 0.0, 0.0, 0.0, float(k), 5.0, 0.0, 0.8, k * 0.059, float(4 * k)])
        sv.layout.dim = [MultiArrayDimension(label="u,theta,psi,x,y,z,phi,CL,t,step", size=10, stride=10)]
        writer.write("/ds/state_vector", t_ns, serialize_message(sv))
        obs = JointState(name=list(meta["observation"]["features"]), position=[0.1] * 8)
        obs.header.stamp.sec, obs.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        writer.write("/ds/observation", t_ns + 1, serialize_message(obs))
        action = Vector3Stamped()
        action.header.stamp = obs.header.stamp
        action.vector.x, action.vector.y = 0.1, 0.8
        writer.write("/ds/action", t_ns + 2, serialize_message(action))
    writer.close()
    return folder / "bag"


def corrupt_chunk(bag: Path) -> Path:
    """512 bytes of garbage in the middle of the MCAP file."""
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 512] = os.urandom(512)
    mcap.write_bytes(bytes(data))
    return bag


def garbage_metadata(bag: Path) -> Path:
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [this is not: yaml\n")
    return bag


def all_garbage(bag: Path) -> Path:
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(os.urandom(mcap.stat().st_size))
    return bag


# --------------------------------------------------------------------------- the table
@dataclass
class Row:
    """One bad input: ``argv(work)`` for ``main``, the code it must give; ``setup(work)`` makes
    what the row needs; ``written`` names what may appear under ``work`` (None: nothing may
    change); ``stderr`` must appear in the one line said; ``env`` is set for the call."""

    name: str
    main: Callable[[list[str]], int]
    argv: Callable[[Path], list[str]]
    code: int
    stderr: str
    setup: Callable[[Path], Any] = lambda work: None
    written: tuple[str, ...] | None = None
    env: dict[str, str] = field(default_factory=dict)
    slow: bool = False  # the quick tier (-m "not slow") leaves it out


def a_run(work: Path) -> None:
    """A finished training run's files (what must never be overwritten)."""
    run = work / "run"
    run.mkdir()
    for name in ("config.json", "log.csv", "last.ckpt", "best.pt"):
        (run / name).write_text(f"the 3.5 M-step run's {name}\n")


def ro_folder(work: Path) -> None:
    read_only(work / "ro")


def a_file(work: Path) -> None:
    (work / "file").write_text("a file, not a folder\n")


def damaged(kind: Callable[[Path], Path]) -> Callable[[Path], Path]:
    return lambda work: kind(write_bag(work))


def solved_results(settings: dict[str, Any] | None = None) -> Callable[[Path], None]:
    """``work/oc/results.json`` with empty solves made with ``settings`` (today's by default)."""
    from ds_mission.analysis.optimal_control.config import SolverSettings

    def setup(work: Path) -> None:
        (work / "oc").mkdir()
        solved = {"envelopes": [], "eta_epsilon": [], "min_wind": {"z0": 4.0, "curve": []},
                  "solver_settings": settings or SolverSettings().to_dict()}
        (work / "oc" / "results.json").write_text(json.dumps(solved))

    return setup


def a_stack_run(work: Path) -> None:
    (work / "stack" / "bag").mkdir(parents=True)


TINY_TRIAL = ["total_steps=4096", "eval_every_steps=100000000", "env.max_decisions=40"]
STUDY_OF = {"good": [{"name": "E1", "overrides": TINY_TRIAL}],
            "unknown_override": [{"name": "E1", "overrides": [*TINY_TRIAL, "ppo.nope=3"]}],
            "unknown_section": [{"name": "E1", "overrides": ["nosuch.field=1"]}]}


def a_study(work: Path) -> None:
    """Study files of one tiny configuration: good, with an unknown setting, an unknown section."""
    for name, study in STUDY_OF.items():
        (work / f"{name}.json").write_text(json.dumps(study))


def a_finished_trial(work: Path) -> None:
    """The good study with its one trial finished at 5 CPU-minutes in the sweep's ``--out``."""
    a_study(work)
    trial = work / "sweep" / "good" / "E1" / "seed1"
    trial.mkdir(parents=True)
    (trial / "result.json").write_text(json.dumps({"status": "ok", "profile": "tiny", "overrides": TINY_TRIAL,
                                                   "budget_minutes": 5.0, "budget_steps": 0}))


def a_finished_e1(work: Path) -> None:
    """The observation study's E1 seed 1 finished at 30 CPU-minutes (the budget before steps)."""
    trial = work / "sweep" / "obs" / "E1" / "seed1"
    trial.mkdir(parents=True)
    (trial / "result.json").write_text(json.dumps({"status": "ok", "profile": "paper_track", "budget_steps": 0,
                                                   "overrides": ["env.observation_set=E1"], "budget_minutes": 30.0}))


def a_published_table(work: Path) -> None:
    """``work/docs/ablations.json``: a published folder of no study."""
    (work / "docs").mkdir()
    (work / "docs" / "ablations.json").write_text(json.dumps({"budget": {}, "studies": {}}))


def a_cited_table(work: Path, policy: Path | None = POLICY_DIR / "fast.pt") -> None:
    """``work/docs/ablations.json`` citing a copy of ``policy`` (none for None) at Test SR 0.97 on
    the tables' 1000 own test missions."""
    write_cited_table(work / "docs", policy, 0.97, 1000)


def a_finished_recheck(work: Path) -> None:
    a_cited_table(work)
    (work / "r").mkdir()
    (work / "r" / "recheck.json").write_text("{}")


def a_recheck_of_other_missions(work: Path) -> None:
    a_cited_table(work)
    (work / "r").mkdir()
    (work / "r" / "recheck.json").write_text(json.dumps({"episodes": 2000, "seed": 3_000_000, "files": []}))


def sweep_argv(work: Path, study: str, *extra: str) -> list[str]:
    return ["--study", str(work / f"{study}.json"), "--profile", "tiny", "--budget-minutes", "1", *extra,
            "--out", str(work / "sweep")]


TRAIN = train.main
def train_argv(run_dir: Path, *rest: str) -> list[str]:
    return ["--config", "fast", "--run-dir", str(run_dir), *rest]
ROWS = [
    # train: numbers, the run directory
    Row("train total_steps=-5", TRAIN, lambda w: train_argv(w / "r", "total_steps=-5"),
        CANNOT_RUN, "total_steps must be > 0"),
    Row("train total_steps=0", TRAIN, lambda w: train_argv(w / "r", "total_steps=0"),
        CANNOT_RUN, "total_steps must be > 0"),
    Row("train ppo.learning_rate=nan", TRAIN,
        lambda w: train_argv(w / "r", "ppo.learning_rate=nan"), CANNOT_RUN, "must be finite"),
    Row("train budget_minutes=inf", TRAIN, lambda w: train_argv(w / "r", "budget_minutes=inf"),
        CANNOT_RUN, "budget_minutes must be finite"),
    Row("train --run-dir holding a run", TRAIN, lambda w: train_argv(w / "run"), CANNOT_RUN,
        "holds a run", a_run),
    Row("train --resume --force", TRAIN, lambda w: train_argv(w / "run", "--resume", "--force"),
        CANNOT_RUN, "give one of them", a_run),
    Row("train --run-dir a file", TRAIN, lambda w: train_argv(w / "file"), CANNOT_RUN,
        "is a file", a_file),
    Row("train --run-dir read-only", TRAIN, lambda w: train_argv(w / "ro" / "r"), CANNOT_RUN,
        "cannot be written", ro_folder),
    # evaluate: counts, seed, --out
    *[Row(f"evaluate {flag} {value}", evaluate.main,
          lambda w, flag=flag, value=value: ["--policy", "default", "--suite", "test", "--out", str(w / "o"), flag,
                                             value], CANNOT_RUN, expected)
      for flag, value, expected in (("--episodes", "0", ">= 1"), ("--episodes", "-3", ">= 1"),
                                    ("--batch-size", "0", ">= 1"), ("--seed", "-1", ">= 0"),
                                    ("--workers", "0", ">= 1"), ("--episodes", "nan", "an integer"))],
    Row("evaluate --out read-only", evaluate.main,
        lambda w: ["--policy", "default", "--suite", "test", "--episodes", "10", "--out", str(w / "ro" / "o")],
        CANNOT_RUN, "cannot be written", ro_folder),
    Row("evaluate --policy whose observation set changed", evaluate.main,  # the sin/cos E4, now E4_sincos
        lambda w: ["--policy", str(ROOT / "docs/results/ablations_5min/policies/obs/E4/seed1.pt"), "--suite", "test",
                   "--episodes", "10", "--out", str(w / "o")], CANNOT_RUN, "was trained on E4 (9 inputs"),
    Row("evaluate --out a file", evaluate.main,
        lambda w: ["--policy", "default", "--suite", "test", "--episodes", "10", "--out", str(w / "file")],
        CANNOT_RUN, "is a file", a_file),
    # optimal_control: intervals, outputs
    *[Row(f"optimal_control cycle --intervals {n}", optimal_control.run,
          lambda w, n=n: ["cycle", "--w-ref", "10", "--delta", "0.8", "--z0", "4", "--psi-t", "90", "--json",
                          str(w / "c.json"), "--intervals", n], CANNOT_RUN, "integer >= 4") for n in ("0", "2")],
    Row("optimal_control cycle --json read-only", optimal_control.run,
        lambda w: ["cycle", "--w-ref", "10", "--delta", "0.8", "--z0", "4", "--psi-t", "90", "--json",
                   str(w / "ro" / "c.json")], CANNOT_RUN, "cannot be written", ro_folder),
    Row("optimal_control compare --out read-only", optimal_control.run,
        lambda w: ["compare", "--out", str(w / "ro" / "cmp")], CANNOT_RUN, "cannot be written", ro_folder),
    Row("optimal_control compare --policy missing", optimal_control.run,
        lambda w: ["compare", "--policy", str(w / "nosuch.pt"), "--no-planner-flights", "--out", str(w / "cmp")],
        CANNOT_RUN, "no policy file"),
    Row("optimal_control results --reuse-solves without results.json", optimal_control.run,
        lambda w: ["results", "--reuse-solves", "--out", str(w / "oc")], CANNOT_RUN, "no "),
    Row("optimal_control results --reuse-solves of other solver settings", optimal_control.run,
        lambda w: ["results", "--reuse-solves", "--out", str(w / "oc")], CANNOT_RUN, "other solver settings",
        solved_results({"intervals": 12})),
    Row("optimal_control results --policy missing", optimal_control.run,
        lambda w: ["results", "--policy", str(w / "nosuch.pt"), "--out", str(w / "oc")], CANNOT_RUN, "no policy file"),
    Row("optimal_control results --policy-report not JSON", optimal_control.run,
        lambda w: ["results", "--policy-report", str(w / "file"), "--out", str(w / "oc")], CANNOT_RUN,
        "not readable JSON", a_file),
    Row("optimal_control envelope --step 0", optimal_control.run,
        lambda w: ["envelope", "--w-ref", "10", "--step", "0", "--out", str(w / "env")], CANNOT_RUN, "> 0"),
    Row("optimal_control cycle that finds no cycle", optimal_control.run,
        lambda w: ["cycle", "--w-ref", "0.5", "--delta", "0.8", "--z0", "4", "--psi-t", "90", "--json",
                   str(w / "c.json"), "--intervals", "4"], FLIGHT_FAILED, "", written=("c.json",), slow=True),
    # the launcher: everything before any node starts
    *[Row(f"run_stack ROS_DOMAIN_ID={domain}", run_stack.main, lambda w: ["--out", str(w / "stack")], CANNOT_RUN,
          "is not a ROS domain", env={"ROS_DOMAIN_ID": domain}) for domain in ("abc", "-1", "999")],
    Row("run_stack --live-port 70000", run_stack.main, lambda w: ["--live", "--live-port", "70000", "--out",
                                                                  str(w / "stack")], CANNOT_RUN, "1..65535"),
    Row("run_stack --live-port taken", run_stack.main, lambda w: ["--live", "--live-port", str(w.taken_port),
                                                                  "--out", str(w / "stack")], CANNOT_RUN,
        "cannot be bound"),
    Row("run_stack --swap-at 5:sac (does not fit fast.pt)", run_stack.main,
        lambda w: ["--swap-at", "5:sac", "--out", str(w / "stack")], CANNOT_RUN, "differs in: scaling"),
    Row("run_stack --out holding a run", run_stack.main, lambda w: ["--out", str(w / "stack")], CANNOT_RUN,
        "already holds a run", a_stack_run),
    Row("run_stack --out read-only", run_stack.main, lambda w: ["--out", str(w / "ro" / "stack")], CANNOT_RUN,
        "cannot be written", ro_folder),
    # swap_policy, record_video, fly_gym
    Row("swap_policy ROS_DOMAIN_ID=999", swap_policy.main, lambda w: ["sac"], CANNOT_RUN, "is not a ROS domain",
        env={"ROS_DOMAIN_ID": "999"}),
    Row("swap_policy --timeout nan", swap_policy.main, lambda w: ["sac", "--timeout", "nan"], CANNOT_RUN, "finite"),
    Row("record_video --out read-only", record_video.main, lambda w: ["--out", str(w / "ro" / "f.mp4")], CANNOT_RUN,
        "cannot be written", ro_folder),
    Row("fly_gym in gym.make(DynamicSoaring-v0) as it is", fly_gym.main, lambda w: ["--env-default"], CANNOT_RUN,
        "but the environment gives E1 (8 inputs, reference scaling"),
    # damaged bags: the intact part is used and the damage said, or one line and exit 2
    Row("plot_bag corrupted chunk", plot_bag.main, lambda w: [str(w / "bag"), "--out", str(w / "f.png")], SUCCESS,
        "is damaged: ", damaged(corrupt_chunk), written=("f.png",)),
    Row("plot_bag garbage metadata.yaml", plot_bag.main, lambda w: [str(w / "bag"), "--out", str(w / "f.png")],
        SUCCESS, "metadata.yaml or the MCAP index cannot be read", damaged(garbage_metadata), written=("f.png",)),
    Row("plot_bag nothing readable", plot_bag.main, lambda w: [str(w / "bag"), "--out", str(w / "f.png")],
        CANNOT_RUN, "holds no /ds/state_vector", damaged(all_garbage)),
    Row("plot_bag --out read-only", plot_bag.main, lambda w: [str(w / "bag"), "--out", str(w / "ro" / "f.png")],
        CANNOT_RUN, "cannot be written", lambda w: (write_bag(w), ro_folder(w))),
    Row("replay nothing readable", replay.main, lambda w: [str(w / "bag"), "--fast"], CANNOT_RUN, "holds no messages",
        damaged(all_garbage)),
    Row("replay garbage metadata.yaml", replay.main, lambda w: [str(w / "bag"), "--fast", "--delivery-timeout", "1"],
        SUCCESS, "metadata.yaml or the MCAP index cannot be read", damaged(garbage_metadata)),
    Row("compare_policy --policy sac on a flight of fast.pt", compare_policy.main,
        lambda w: [str(w / "bag"), "--policy", "sac"], CANNOT_RUN, "but the bag's flight gives", write_bag),
    Row("compare_policy nothing readable", compare_policy.main, lambda w: [str(w / "bag"), "--policy", "default"],
        CANNOT_RUN, "holds no answered observations", damaged(all_garbage)),
    Row("replay ROS_DOMAIN_ID=-1", replay.main, lambda w: [str(w / "bag"), "--fast"], CANNOT_RUN,
        "is not a ROS domain", write_bag, env={"ROS_DOMAIN_ID": "-1"}),
    Row("compare_policy ROS_DOMAIN_ID=999", compare_policy.main, lambda w: [str(w / "bag"), "--policy", "default"],
        CANNOT_RUN, "is not a ROS domain", write_bag, env={"ROS_DOMAIN_ID": "999"}),
    # python -m ds_mission.sweep: numbers, names and overrides of the study, output folders
    *[Row(f"sweep {' '.join(extra)}", sweep.main, lambda w, extra=extra: sweep_argv(w, "good", *extra), CANNOT_RUN,
          expected, a_study) for extra, expected in (
        (("--budget-minutes", "nan"), "must be finite"), (("--budget-minutes", "inf"), "must be finite"),
        (("--budget-minutes", "0"), "must be a finite number > 0"), (("--budget-steps", "0"), "must be an integer >= 1"),
        (("--workers", "0"), "--workers: must be an integer >= 1"), (("--seeds", "0"), "--seeds: must be an integer >= 1"),
        (("--episodes", "-3"), "--episodes: must be an integer >= 1"),
        (("--gpus-per-trial", "1.5"), "a fraction up to 1 or a whole number"),
        (("--gpus-per-trial", "nan"), "a fraction up to 1 or a whole number"),
        (("--only", "E7"), "--only ['E7']: not configurations"),
        (("--threads-per-trial", "3"), "is more than the 2 CPUs of --workers"),
        (("--threads-per-trial", "0"), "--threads-per-trial: must be an integer >= 1"))],
    Row("sweep no budget", sweep.main, lambda w: [a for a in sweep_argv(w, "good") if a not in ("--budget-minutes", "1")],
        CANNOT_RUN, "give a budget per trial", a_study),
    Row("sweep --out holds a trial of another budget", sweep.main, lambda w: sweep_argv(w, "good"), CANNOT_RUN,
        "holds a finished trial of profile tiny", a_finished_trial),
    Row("sweep study override unknown", sweep.main, lambda w: sweep_argv(w, "unknown_override"), CANNOT_RUN,
        "configuration 'E1': unknown setting 'ppo.nope'", a_study),
    Row("sweep study section unknown", sweep.main, lambda w: sweep_argv(w, "unknown_section"), CANNOT_RUN,
        "configuration 'E1': unknown section 'nosuch'", a_study),
    Row("sweep --out under a file", sweep.main, lambda w: [*sweep_argv(w, "good")[:-2], "--out", str(w / "file" / "s")],
        CANNOT_RUN, "is a file", lambda w: (a_study(w), a_file(w))),
    Row("sweep --publish under a file", sweep.main, lambda w: sweep_argv(w, "good", "--publish", str(w / "file" / "d")),
        CANNOT_RUN, "--publish", lambda w: (a_study(w), a_file(w))),
    Row("sweep --recheck without --publish", sweep.main, lambda w: sweep_argv(w, "good", "--recheck"), CANNOT_RUN,
        "give --publish DIR", a_study),
    # python -m ds_mission.restore: the published folder, the sweep's folder
    Row("restore --published without ablations.json", restore.main, lambda w: ["--published", str(w), "--out",
        str(w / "s")], CANNOT_RUN, "no ablations.json and no unfinished/ there"),
    Row("restore --out under a file", restore.main, lambda w: ["--published", str(w / "docs"), "--out",
        str(w / "file" / "s")], CANNOT_RUN, "is a file", lambda w: (a_file(w), a_published_table(w))),
    # python -m ds_mission.summary: the published folder, the study
    Row("summary --published without ablations.json", study_summary.main, lambda w: ["--published", str(w)],
        CANNOT_RUN, "no ablations.json there"),
    Row("summary a table that is not an ablation table", study_summary.main, lambda w: ["--published", str(w / "docs")],
        CANNOT_RUN, "is not an ablation table",
        lambda w: ((w / "docs").mkdir(), (w / "docs" / "ablations.json").write_text('{"studies": {"obs": {"E1": {}}}}'))),
    Row("summary a study the table does not hold", study_summary.main, lambda w: ["--published", str(w / "docs"),
        "--study", "reward"], CANNOT_RUN, "holds ['obs']", a_cited_table),
    # python -m ds_mission.recheck: the published folder, the missions, the output folder
    Row("recheck --published without ablations.json", recheck.main, lambda w: ["--published", str(w), "--out",
        str(w / "r")], CANNOT_RUN, "no ablations.json there"),
    Row("recheck a table that cites no file", recheck.main, lambda w: ["--published", str(w / "docs"), "--out",
        str(w / "r")], CANNOT_RUN, "cites no policy file", a_published_table),
    Row("recheck a cited file missing", recheck.main, lambda w: ["--published", str(w / "docs"), "--out",
        str(w / "r")], CANNOT_RUN, "cited policy files missing", lambda w: a_cited_table(w, policy=None)),
    Row("recheck a cited file whose observation set changed", recheck.main, lambda w: ["--published",  # old sin/cos E4
        str(w / "docs"), "--out", str(w / "r")], CANNOT_RUN, "was trained on E4 (9 inputs",
        lambda w: a_cited_table(w, policy=ROOT / "docs/results/ablations_5min/policies/obs/E4/seed1.pt")),
    Row("recheck a table that is not an ablation table", recheck.main, lambda w: ["--published", str(w / "docs"),
        "--out", str(w / "r")], CANNOT_RUN, "is not an ablation table",
        lambda w: ((w / "docs").mkdir(), (w / "docs" / "ablations.json").write_text('{"studies": {"obs": {"E1": {}}}}'))),
    Row("recheck --seed within the tables' own missions", recheck.main, lambda w: ["--published", str(w / "docs"),
        "--out", str(w / "r"), "--seed", "999"], CANNOT_RUN, "own test missions are seeds 0 .. 999", a_cited_table),
    Row("recheck --out holds a finished recheck", recheck.main, lambda w: ["--published", str(w / "docs"), "--out",
        str(w / "r")], CANNOT_RUN, "holds a finished recheck", a_finished_recheck),
    Row("recheck --update of a recheck.json that is not a recheck", recheck.main, lambda w: ["--published",
        str(w / "docs"), "--out", str(w / "r"), "--update"], CANNOT_RUN, "is not a recheck", a_finished_recheck),
    Row("recheck --update of a recheck on other missions", recheck.main, lambda w: ["--published", str(w / "docs"),
        "--out", str(w / "r"), "--update", "--episodes", "100"], CANNOT_RUN,
        "flew 2000 missions from seed 3000000; give --episodes 2000 --seed 3000000", a_recheck_of_other_missions),
    Row("recheck --update with --force", recheck.main, lambda w: ["--published", str(w / "docs"), "--out",
        str(w / "r"), "--update", "--force"], CANNOT_RUN, "not allowed with argument", a_cited_table),
    Row("recheck --out under a file", recheck.main, lambda w: ["--published", str(w / "docs"), "--out",
        str(w / "file" / "r")], CANNOT_RUN, "is a file", lambda w: (a_file(w), a_cited_table(w))),
    Row("recheck --tolerance -1", recheck.main, lambda w: ["--published", str(w / "docs"), "--out", str(w / "r"),
        "--tolerance", "-1"], CANNOT_RUN, "--tolerance", a_cited_table),
    # scripts/paper_track_studies.py: the folder, the step
    Row("paper_track_studies --out under a file", paper_track_studies.main, lambda w: ["--out", str(w / "file" / "p")],
        CANNOT_RUN, "is a file", a_file),
    Row("paper_track_studies --from unknown", paper_track_studies.main, lambda w: ["--out", str(w / "p"), "--from", "E9"],
        CANNOT_RUN, "invalid choice: 'E9'"),
    Row("paper_track_studies third seeds before obs", paper_track_studies.main,
        lambda w: ["--out", str(w / "p"), "--from", "obs_third_seeds"], CANNOT_RUN, "holds no obs study"),
    Row("paper_track_studies 2e8-step third seeds before their obs", paper_track_studies.main,
        lambda w: ["--out", str(w / "p"), "--from", "obs_paper_steps_third_seeds"], CANNOT_RUN,
        "paper_steps/ablations.json holds no obs study"),
    Row("paper_track_studies a finished trial of another budget", paper_track_studies.main,
        lambda w: ["--out", str(w / "sweep")], CANNOT_RUN, "holds a finished trial of profile", a_finished_e1),
    # scripts/ship_paper_policy.py: a sweep without finished E1 trials
    Row("ship_paper_policy no E1 trial", ship_paper_policy.main, lambda w: ["--sweep", str(w)], CANNOT_RUN,
        "no finished E1 trial"),
    # the nodes started by hand (docs/ros-stack.md): refused before they publish anything
    *[Row(f"{name} ROS_DOMAIN_ID={domain}", node.main, lambda w: [], CANNOT_RUN, f"{name}: ROS_DOMAIN_ID=",
          env={"ROS_DOMAIN_ID": domain}) for name, node, domain in (
        ("ds-sim-node", sim_node, "999"), ("ds-recorder", recorder, "abc"), ("ds-mission-node", mission_node, "-1"))],
    Row("ds-sim-node --rtf fast", sim_node.main, lambda w: ["--rtf", "fast"], CANNOT_RUN,
        "parameter rtf must be of type float"),
    *[Row(f"ds-sim-node {flag} {value!r}", sim_node.main, lambda w, f=flag, v=value: [f, v], CANNOT_RUN, said)
      for flag, value, said in (("--discovery", "everywhere", "--discovery must be one of"),
                                ("--peers", ",", "--peers needs HOST"))],
    Row("ds-sim-node --rtf -1", sim_node.main, lambda w: ["--rtf", "-1"], CANNOT_RUN, "rtf must be > 0"),
    Row("ds-sim-node -p that rcl cannot parse", sim_node.main, lambda w: ["--ros-args", "-p", "rtf:={a: 1}"],
        CANNOT_RUN, "ds-sim-node: rcl cannot start"),
    *[Row(f"{name} --policy missing", node.main, lambda w: ["--policy", str(w / "nope.pt")], CANNOT_RUN,
          f"{name}: policy file") for name, node in (("ds-policy-node", policy_node),
                                                    ("ds-observation-node", observation_node))],
    Row("ds-mission-node --options not JSON", mission_node.main, lambda w: ["--options", "{psi_t_deg"], CANNOT_RUN,
        "ds-mission-node: unreadable mission"),
    Row("ds-foxglove-live --port out of range", foxglove_live.main, lambda w: ["--port", "70000"], CANNOT_RUN,
        "ds-foxglove-live: port must be 0-65535 (0: any free port), got 70000"),
    Row("ds-foxglove-live --port taken", foxglove_live.main, lambda w: ["--port", str(w.taken_port)], CANNOT_RUN,
        "ds-foxglove-live: cannot serve on 127.0.0.1:"),
    Row("ds-recorder --out read-only", recorder.main, lambda w: ["--out", str(w / "ro" / "bag")], CANNOT_RUN,
        "ds-recorder: cannot create the bag", ro_folder),
    Row("ds-recorder --topics unknown", recorder.main, lambda w: ["--topics", "/ds/nope", "--out", str(w / "bag")],
        CANNOT_RUN, "ds-recorder: unknown topics ['/ds/nope']"),
]


class Work(type(Path())):  # a tmp folder that also holds a port a server listens on
    taken_port: int = 0


@pytest.fixture
def work(tmp_path):
    folder = Work(tmp_path / "work")
    folder.mkdir()
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    folder.taken_port = server.getsockname()[1]
    yield folder
    server.close()
    for ro in folder.rglob("ro"):
        writable_again(ro)


@pytest.mark.parametrize("row", [pytest.param(row, id=row.name, marks=[pytest.mark.slow] if row.slow else [])
                                 for row in ROWS])
def test_bad_input(row, work, capfd, monkeypatch):
    row.setup(work)
    for key, value in row.env.items():
        monkeypatch.setenv(key, value)
    before = tree(work)
    capfd.readouterr()
    try:
        code = row.main(row.argv(work))
    except SystemExit as stop:  # argparse's refusals
        code = stop.code
    out, err = capfd.readouterr()
    assert code == row.code, (out, err)
    assert "Traceback" not in err and "Traceback" not in out
    said = [line for line in err.splitlines() if line.strip() and not line.startswith("[")]  # no rclpy log lines
    if row.code == CANNOT_RUN:
        assert len(said) == 1 and row.stderr in said[0], err
    else:
        assert row.stderr in err, err
    after = tree(work)
    if row.written is None:
        assert after == before  # nothing written, nothing lost
    else:
        assert {k: v for k, v in after.items() if k not in row.written} == before
        assert all(name in after for name in row.written)


@pytest.mark.slow
def test_a_resumed_run_logs_each_step_once(tmp_path):
    """A run resumed from an older checkpoint (killed after it) logs the steps after it once:
    the rows the lost part of the run wrote are dropped."""
    run = tmp_path / "run"
    argv = ["--config", "tiny", "--run-dir", str(run), "log_every_seconds=1000", "total_steps=8192",
            "eval_every_steps=100000000", "checkpoint_every_steps=100000000"]
    assert _train([*argv, "stop_at_steps=4096"]) == 130
    shutil.copy(run / "last.ckpt", tmp_path / "at_4096.ckpt")
    assert _train(["--config", "tiny", "--run-dir", str(run), "--resume", "stop_at_steps=0"]) == 0
    shutil.copy(tmp_path / "at_4096.ckpt", run / "last.ckpt")  # killed after the checkpoint at 4096
    assert _train(["--config", "tiny", "--run-dir", str(run), "--resume", "stop_at_steps=0"]) == 0
    with (run / "log.csv").open() as f:
        steps = [int(row["step"]) for row in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] == 8192


@pytest.mark.slow
def test_force_starts_a_run_over(tmp_path):
    a_run(tmp_path)
    run = tmp_path / "run"
    assert _train(["--config", "tiny", "--run-dir", str(run), "--force", "log_every_seconds=1000",
                   "total_steps=2048", "eval_every_steps=100000000"]) == 0
    assert "3.5 M-step" not in (run / "log.csv").read_text() and (run / "final.pt").exists()


@pytest.mark.slow
def test_the_default_stack_out_is_unique_per_process():
    """Two launchers started in the same second never share a run directory (their pids differ)."""
    code = "import sys; sys.path.insert(0, 'scripts'); import run_stack; print(run_stack.default_out())"
    runs = [subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
            for _ in range(2)]
    outs = [p.communicate(timeout=120)[0].strip() for p in runs]
    assert outs[0] != outs[1] and all(o.startswith("runs/stack/") for o in outs)


def _train(argv: list[str]) -> int:
    try:
        return train.main(argv)
    except SystemExit as stop:
        return stop.code
