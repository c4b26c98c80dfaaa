"""What every training loop shares: the run directory, the training env and its curriculum, the
step counter, progress lines and ``log.csv``, periodic evaluation and export, checkpoints,
resume and stop requests. ``ds_policy.ppo`` and ``ds_policy.sac`` each hold only their
algorithm's loop on top of a :class:`TrainingRun`.

Run directory: ``config.json``, ``log.csv`` (one row per iteration or log window: steps, speed,
training success/crash/timeout over the last 2000 episodes, mean return and length of the
episodes that ended in the window, each reward term's mean per decision, curriculum range,
selection SR, the algorithm's losses), TensorBoard event files (``tb/``, the same scalars),
``last.ckpt`` (everything needed to continue exactly: the algorithm's state, the env's
``state_dict()``, the last observation, the curriculum, counters, the torch RNG), ``best.pt``
(the exported policy with the best deterministic success rate on the selection seeds),
``snapshot_<step>.pt`` (exported at the fixed fractions ``snapshot_fractions`` of the run, of
its steps or of its time budget ``budget_minutes`` on ``budget_clock``: the paper's Test SR averages such fixed
late checkpoints), ``final.pt`` and ``summary.json``.

Training SR (the paper's): the success rate of the training episodes that end in the last
``training_sr_fraction`` (a quarter) of the run (of ``total_steps``, or of the budget), counting only
episodes drawn from the uniform part of the training distribution (not the weak-wind or
psi_t-edge oversampling shares), with the curriculum's psi_t range of the moment.
"""

from __future__ import annotations

import csv
import json
import signal
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ds_policy.config import TrainConfig, test_env_config, training_aids, training_env_config
from ds_policy.curriculum import PsiTCurriculum
from ds_policy.policy_file import export_policy, policy_header
from ds_sim.observations import observation_spec
from ds_sim.outcomes import OUTCOME_NAMES
from ds_sim.rollout import evaluate
from ds_sim.vector_env import DynamicSoaringVectorEnv

AlgorithmState = Callable[[], dict[str, Any]]  # the algorithm's part of a checkpoint, built when written


class StopRequest:
    """Set by SIGINT (Ctrl-C) or SIGTERM; the training loop checkpoints at the next iteration
    boundary and exits, so a checkpoint always holds a consistent state. A second signal
    stops at once without a checkpoint."""

    def __init__(self) -> None:
        self.requested = False

    def install(self) -> None:
        """Handle SIGINT and SIGTERM (only possible in the main thread; elsewhere, e.g. in a
        worker thread, the process's own handling stays)."""
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("stop requested: finishing this iteration and writing a checkpoint (again to abort)", flush=True)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A ``last.ckpt`` of this trainer; a missing or unreadable file raises ``ValueError``."""
    if not path.exists():
        raise ValueError(f"no checkpoint at {path} (nothing to resume or start from)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many kinds for truncated or foreign files
        raise ValueError(f"{path} is not a readable training checkpoint: {exc}") from None
    if not isinstance(payload, dict) or "algorithm" not in payload or "agent" not in payload:
        raise ValueError(f"{path} is not a training checkpoint of ds_policy.train")
    return payload


# what a TrainingRun writes into its directory (glob patterns): a folder holding any of them holds a run
RUN_FILES = ("config.json", "log.csv", "tb", "last.ckpt", "last.ckpt.tmp", "best.pt", "snapshot_*.pt", "final.pt",
             "summary.json")


def run_files(run_dir: Path) -> list[Path]:
    """The files (and ``tb/``) of a training run in ``run_dir``; empty for a new or empty folder."""
    return [path for pattern in RUN_FILES for path in sorted(run_dir.glob(pattern))] if run_dir.is_dir() else []


class TrainingRun:
    """One run: see the module docstring for what it owns and writes."""

    def __init__(self, config: TrainConfig, run_dir: Path, command: str) -> None:
        self.cfg = config
        self.dir = run_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        self.command = command
        self.stages: list[dict[str, Any]] = [{"command": command, "run_dir": str(run_dir)}]
        self.test_config = test_env_config(config.env)
        self.spec = observation_spec(self.test_config)
        self.curriculum = PsiTCurriculum(config.curriculum)
        self.aids_on = config.env.aids_from <= 0  # observation noise and moving targets (config.EnvSettings)
        self.env = DynamicSoaringVectorEnv(config.env.num_envs,
                                           training_env_config(config.env, self.curriculum.range_deg, self.aids_on))
        self.obs = np.zeros((config.env.num_envs, self.spec.size), np.float32)
        self.step = 0
        self.next_eval, self.next_ckpt = config.eval_every_steps, config.checkpoint_every_steps
        self.log_path = self.dir / "log.csv"
        self.best_sr = -1.0
        self.best_step = 0
        self.evaluations: list[dict[str, float]] = []
        self.elapsed_before = self.cpu_before = 0.0
        self.started, self.cpu_started = time.time(), time.process_time()
        self.last_print = 0.0
        self.recent: deque[str] = deque(maxlen=2000)
        self.late = {"episodes": 0, "successes": 0}  # Training SR's episodes (see the module docstring)
        self.snapshots: list[str] = []  # file names, one per fraction of snapshot_fractions passed
        n = config.env.num_envs
        self._return, self._length = np.zeros(n), np.zeros(n, dtype=np.int64)
        self._window = {"returns": [], "lengths": [], "terms": {}, "decisions": 0}
        self.stop = StopRequest()
        self._tensorboard: Any = None

    # ------------------------------------------------------------------ start
    def begin(self, resume: dict[str, Any] | None) -> None:
        """A fresh run (reset the env with the run's seed) or, with a ``last.ckpt`` payload of this
        run directory, everything restored as it was."""
        (self.dir / "config.json").write_text(json.dumps(self.cfg.to_dict(), indent=1))
        if resume is None:
            self.obs, _ = self.env.reset(seed=self.cfg.seed * 100_000)
            return
        self.curriculum.load_state_dict(resume["curriculum"])
        self.env.load_state_dict(resume["env"])
        self.obs = resume["obs"]
        self.step, self.next_eval, self.next_ckpt = resume["step"], resume["next_eval"], resume["next_ckpt"]
        self.best_sr, self.best_step = resume["best_sr"], resume["best_step"]
        self.evaluations = resume["evaluations"]
        self.recent = deque(resume["recent"], maxlen=2000)
        self.late, self.snapshots = resume["late"], resume["snapshots"]
        self._return, self._length = resume["episode_return"], resume["episode_length"]
        self._drop_rows_after(self.step)
        self.continue_stages(resume)
        self._apply_aids_if_due()

    def continue_stages(self, source: dict[str, Any]) -> None:
        """Carry the stage list, wall time and torch RNG of ``source`` (this run's own checkpoint,
        or another run's for ``--init-from``, whose stage list this run's command extends)."""
        saved = source.get("stages", [])
        self.stages = saved if saved and saved[-1]["run_dir"] == str(self.dir) else [*saved, self.stages[-1]]
        self.elapsed_before = source["elapsed"]
        self.cpu_before = source.get("cpu_elapsed", source["elapsed"])
        self.started, self.cpu_started = time.time(), time.process_time()
        torch.set_rng_state(source["torch_rng"])

    # ------------------------------------------------------------------ during the run
    @property
    def elapsed(self) -> float:
        return self.elapsed_before + time.time() - self.started

    @property
    def cpu_elapsed(self) -> float:
        """CPU seconds of this process (all its threads) over the run, resumes included."""
        return self.cpu_before + time.process_time() - self.cpu_started

    @property
    def budget_used(self) -> float:
        """Seconds counted against ``budget_minutes``: wall time, or with ``budget_clock = "cpu"`` this
        process's CPU time (all its threads), which a pause (SIGSTOP) or another process's load
        does not consume: with one torch thread it equals wall time on an uncontended core."""
        return self.cpu_elapsed if self.cfg.budget_clock == "cpu" else self.elapsed

    @property
    def progress(self) -> float:
        """How much of the run is done, in [0, 1]: the share of ``total_steps``, or of
        ``budget_minutes`` (of ``budget_clock``) where that is further along."""
        by_steps = self.step / self.cfg.total_steps
        if self.cfg.budget_minutes > 0:
            return max(by_steps, self.budget_used / (60.0 * self.cfg.budget_minutes))
        return by_steps

    @property
    def done(self) -> bool:
        return self.progress >= 1.0

    def record_step(self, reward: np.ndarray, info: dict[str, Any]) -> None:
        """Account one vector step: returns, lengths and reward terms for the log, and the
        episodes that ended (SAME_STEP autoreset's final_info) for the progress window, the
        curriculum and Training SR."""
        self._return += reward
        self._length += 1
        window = self._window
        window["decisions"] += reward.size
        for name, values in info["reward_terms"].items():  # this step's, also in slots that just reset
            window["terms"][name] = window["terms"].get(name, 0.0) + float(np.nansum(values))
        if "_final_info" not in info:
            return
        mask = info["_final_info"]
        final = info["final_info"]
        outcomes = final["outcome"][mask]
        self.recent.extend(outcomes.tolist())
        self.curriculum.record(outcomes == "success", final["oversampled"][mask])
        window["returns"].extend(self._return[mask].tolist())
        window["lengths"].extend(self._length[mask].tolist())
        self._return[mask], self._length[mask] = 0.0, 0
        if self.progress >= 1.0 - self.cfg.training_sr_fraction:
            uniform = ~final["oversampled"][mask]
            self.late["episodes"] += int(uniform.sum())
            self.late["successes"] += int((outcomes[uniform] == "success").sum())

    @property
    def training_sr(self) -> float:
        """The paper's Training SR (NaN before the last quarter of the run)."""
        return self.late["successes"] / self.late["episodes"] if self.late["episodes"] else float("nan")

    def advance(self, steps: int) -> None:
        """Count ``steps`` environment decision steps and widen the curriculum when it is due."""
        self.step += steps
        if self.curriculum.maybe_widen(self.step):
            self.env.set_psi_t_range(*self.curriculum.range_deg)
        self._apply_aids_if_due()

    def _apply_aids_if_due(self) -> None:
        """Switch the training env's observation noise and moving targets on once the run has
        passed ``env.aids_from`` (also right after a resume, so a resumed run sees what the
        uninterrupted one saw)."""
        if not self.aids_on and self.progress >= self.cfg.env.aids_from:
            self.env.set_training_aids(*training_aids(self.cfg.env))
            self.aids_on = True

    def pause_if_asked(self, algorithm_state: AlgorithmState) -> None:
        """On a stop request (or at ``stop_at_steps``) write the checkpoint and leave with exit
        code 130 (continue with ``--resume``)."""
        planned = self.cfg.stop_at_steps > 0 and self.step >= self.cfg.stop_at_steps
        if self.stop.requested or planned:
            self.checkpoint(algorithm_state)
            print(f"paused at step {self.step}: checkpoint written to {self.dir / 'last.ckpt'}; "
                  "continue with --resume", flush=True)
            raise SystemExit(130)

    def evaluate_if_due(self, policy: Callable[[], torch.nn.Module]) -> float:
        """Selection SR of ``policy()`` when an evaluation is due, else NaN."""
        if self.step < self.next_eval:
            return float("nan")
        self.next_eval += self.cfg.eval_every_steps
        return self.evaluate_and_export(policy())

    def snapshot_if_due(self, policy: Callable[[], torch.nn.Module]) -> None:
        """Export ``snapshot_<step>.pt`` when the run passes the next of its ``snapshot_fractions``
        (of the steps, or of the wall-time budget)."""
        fractions = sorted(self.cfg.snapshot_fractions)
        passed = sum(1 for f in fractions if self.progress >= f - 1e-12)
        if passed <= len(self.snapshots):
            return
        path = self.dir / f"snapshot_{self.step}.pt"
        self.export(policy(), path, {"snapshot_fraction": fractions[passed - 1]})
        self.snapshots += [path.name] * (passed - len(self.snapshots))

    def checkpoint_if_due(self, algorithm_state: AlgorithmState) -> None:
        if self.step >= self.next_ckpt:
            self.checkpoint(algorithm_state)
            self.next_ckpt += self.cfg.checkpoint_every_steps

    def log_iteration(self, speed: float, eval_sr: float, extra: dict[str, float], note: str) -> None:
        """One CSV row (common columns + the algorithm's ``extra``) and a progress line."""
        recent = np.array(self.recent) if self.recent else np.array([""])
        w = self._window
        row = {"step": self.step, "minutes": round(self.elapsed / 60, 3), "steps_per_s": round(speed),
               **{f"train_{k}": float(np.mean(recent == k)) for k in OUTCOME_NAMES},
               "episode_return": float(np.mean(w["returns"])) if w["returns"] else float("nan"),
               "episode_length": float(np.mean(w["lengths"])) if w["lengths"] else float("nan"),
               **{f"reward_{k}": v / max(w["decisions"], 1) for k, v in sorted(w["terms"].items())},
               "training_sr": self.training_sr,
               "psi_t_low": self.curriculum.low, "psi_t_high": self.curriculum.high,
               "eval_success": eval_sr, **extra}
        self._window = {"returns": [], "lengths": [], "terms": {}, "decisions": 0}
        self._write_row(row)
        self._write_tensorboard(row)
        self._progress(speed, note, force=not np.isnan(eval_sr))

    def _write_tensorboard(self, row: dict[str, Any]) -> None:
        if not self.cfg.tensorboard:
            return
        if self._tensorboard is None:
            from torch.utils.tensorboard import SummaryWriter  # loads tensorboard only when asked

            self._tensorboard = SummaryWriter(str(self.dir / "tb"))
        for key, value in row.items():
            if key != "step" and isinstance(value, (int, float)) and not np.isnan(value):
                group = "eval" if key == "eval_success" else "train"
                self._tensorboard.add_scalar(f"{group}/{key}", value, self.step)
        self._tensorboard.flush()

    def _drop_rows_after(self, step: int) -> None:
        """Keep only the ``log.csv`` rows up to ``step`` (the checkpoint a resume starts from): the
        rows logged after it are logged again by the resumed run."""
        if not self.log_path.exists():
            return
        with self.log_path.open(newline="") as f:
            rows = list(csv.reader(f))
        column = rows[0].index("step") if rows else 0
        kept = rows[:1] + [row for row in rows[1:] if row and int(row[column]) <= step]
        if len(kept) == len(rows):
            return
        tmp = self.log_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            csv.writer(f).writerows(kept)
        tmp.replace(self.log_path)

    def _write_row(self, row: dict[str, Any]) -> None:
        new = not self.log_path.exists()
        with self.log_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)

    def _progress(self, steps_per_s: float, extra: str, force: bool) -> None:
        now = time.time()
        if not force and now - self.last_print < self.cfg.log_every_seconds:
            return
        self.last_print = now
        outcomes = np.array(self.recent) if self.recent else np.array(["none"])
        share = {k: float(np.mean(outcomes == k)) for k in OUTCOME_NAMES}
        remaining = (self.cfg.total_steps - self.step) / max(steps_per_s, 1e-9)
        lo, hi = self.curriculum.range_deg
        print(f"[{self.elapsed / 60:6.1f} min] step {self.step / 1e6:7.2f}M/{self.cfg.total_steps / 1e6:.0f}M "
              f"{steps_per_s / 1e3:5.1f}k/s  success {share['success']:.3f} crash {share['crash']:.3f} "
              f"timeout {share['timeout']:.3f}  psi_t [{lo:.0f}, {hi:.0f}]  best eval {self.best_sr:.3f}"
              f"  ETA {remaining / 60:.0f} min {extra}", flush=True)

    # ------------------------------------------------------------------ evaluation and files
    def evaluate_and_export(self, policy_module: torch.nn.Module) -> float:
        """Deterministic SR on the selection seeds; export ``best.pt`` when it improves."""
        policy_module.eval()

        def act(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return policy_module(torch.from_numpy(obs)).numpy()

        episodes = evaluate(act, self.test_config, self.cfg.eval_episodes, self.cfg.eval_seed).episodes
        sr = float(np.mean(episodes.is_("success")))
        crash = float(np.mean(episodes.is_("crash")))
        self.evaluations.append({"step": self.step, "success_rate": sr, "crash_rate": crash,
                                 "minutes": self.elapsed / 60})
        if sr > self.best_sr:
            self.best_sr, self.best_step = sr, self.step
            self.export(policy_module, self.dir / "best.pt", {"selection_success_rate": sr})
        return sr

    def export(self, module: torch.nn.Module, path: Path, evaluation: dict[str, Any]) -> None:
        export_policy(module, path, policy_header(
            self.cfg.algorithm, self.test_config,
            {"steps": self.step, "wall_time_s": round(self.elapsed, 1), "command": self.command, "stages": self.stages,
             "config": self.cfg.to_dict(), "evaluations": self.evaluations[-50:]},
            {"selection_seed": self.cfg.eval_seed, "episodes": self.cfg.eval_episodes, **evaluation}))

    def checkpoint(self, algorithm_state: AlgorithmState) -> None:
        """Write ``last.ckpt`` atomically: the algorithm's part and everything of this run."""
        payload = {**algorithm_state(), "algorithm": self.cfg.algorithm, "config": self.cfg.to_dict(),
                   "curriculum": self.curriculum.state_dict(), "env": self.env.state_dict(), "obs": self.obs,
                   "step": self.step, "next_eval": self.next_eval, "next_ckpt": self.next_ckpt,
                   "elapsed": self.elapsed, "cpu_elapsed": self.cpu_elapsed, "best_sr": self.best_sr,
                   "best_step": self.best_step,
                   "evaluations": self.evaluations, "recent": list(self.recent), "late": self.late,
                   "snapshots": self.snapshots, "episode_return": self._return, "episode_length": self._length,
                   "torch_rng": torch.get_rng_state(), "stages": self.stages}
        tmp = self.dir / "last.ckpt.tmp"
        torch.save(payload, tmp)
        tmp.replace(self.dir / "last.ckpt")

    def finish(self, policy_module: torch.nn.Module, algorithm_state: AlgorithmState) -> Path:
        """Final evaluation, checkpoint, ``final.pt`` and ``summary.json``; returns the best
        policy's path."""
        self.evaluate_and_export(policy_module)
        self.checkpoint(algorithm_state)
        self.export(policy_module, self.dir / "final.pt",
                    {"selection_success_rate": self.evaluations[-1]["success_rate"]})
        summary = {"steps": self.step, "minutes": round(self.elapsed / 60, 2),
                   "cpu_minutes": round(self.cpu_elapsed / 60, 2), "training_sr": self.training_sr,
                   "training_sr_episodes": self.late["episodes"], "best_selection_sr": self.best_sr,
                   "best_step": self.best_step, "snapshots": self.snapshots}
        (self.dir / "summary.json").write_text(json.dumps(summary, indent=1))
        if self._tensorboard is not None:
            self._tensorboard.close()
        return self.dir / "best.pt"
