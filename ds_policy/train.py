"""Train a dynamic-soaring policy: ``python -m ds_policy.train --config NAME [name=value ...]``.

Writes into ``--run-dir`` (default ``runs/<config>``): ``config.json``, ``log.csv`` (one row per
iteration), ``last.ckpt`` (everything needed to continue exactly: networks, optimiser, env
state and random generators, curriculum, counters), ``best.pt`` (the exported policy with the
best deterministic success rate on the selection seeds) and ``final.pt``. ``--resume``
continues from ``last.ckpt``; Ctrl-C (or SIGTERM) writes ``last.ckpt`` before exiting.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ds_policy.config import PROFILES, EnvSettings, TrainConfig, apply_overrides, config_from_dict
from ds_policy.curriculum import PsiTCurriculum
from ds_policy.policy_file import export_policy
from ds_policy.ppo import PPOAgent, gae
from ds_policy.sac import train_sac
from ds_mission.evaluation import evaluate
from ds_sim.config import EnvConfig, make_config
from ds_sim.observations import observation_spec
from ds_sim.vector_env import DynamicSoaringVectorEnv


def training_env_config(settings: EnvSettings, psi_t_range: tuple[float, float]) -> EnvConfig:
    """The env the agent trains in (oversampling shares included)."""
    return make_config(
        observation_set=settings.observation_set,
        reward=settings.reward,
        z_min=settings.z_min,
        max_decisions=settings.max_decisions,
        psi_t_range_deg=psi_t_range,
        weak_wind_fraction=settings.weak_wind_fraction,
        weak_wind_range=settings.weak_wind_range,
        psi_t_edge_fraction=settings.psi_t_edge_fraction,
        psi_t_edge_width=settings.psi_t_edge_width,
    )


def test_env_config(settings: EnvSettings) -> EnvConfig:
    """The paper's test distribution for the trained observation set and reward."""
    return make_config(observation_set=settings.observation_set, reward=settings.reward,
                       z_min=settings.z_min, max_decisions=settings.max_decisions)


class StopRequest:
    """Set by SIGINT (Ctrl-C) or SIGTERM; the training loop checkpoints at the next iteration
    boundary and exits, so a checkpoint always holds a consistent state. A second signal
    stops at once without a checkpoint."""

    def __init__(self) -> None:
        self.requested = False

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("stop requested: finishing this iteration and writing a checkpoint (again to abort)", flush=True)

    def should_stop(self, cfg: TrainConfig, step: int) -> bool:
        """True when a signal came or the run reached ``stop_at_steps`` (a planned pause)."""
        return self.requested or (cfg.stop_at_steps > 0 and step >= cfg.stop_at_steps)


STOP = StopRequest()


def pause(run: "TrainingRun", step: int, checkpoint: Callable[[], None]) -> None:
    """Write the checkpoint and leave with exit code 130 (resume with --resume)."""
    checkpoint()
    print(f"paused at step {step}: checkpoint written to {run.dir / 'last.ckpt'}; continue with --resume", flush=True)
    raise SystemExit(130)


class TrainingRun:
    """Run directory, progress output, CSV log, evaluation, export and checkpoints."""

    def __init__(self, config: TrainConfig, run_dir: Path, command: str) -> None:
        self.cfg = config
        self.dir = run_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        self.command = command
        self.stages: list[dict[str, Any]] = [{"command": command, "run_dir": str(run_dir)}]
        self.test_config = test_env_config(config.env)
        self.spec = observation_spec(self.test_config)
        self.log_path = self.dir / "log.csv"
        self.best_sr = -1.0
        self.best_step = 0
        self.evaluations: list[dict[str, float]] = []
        self.elapsed_before = 0.0
        self.started = time.time()
        self.last_print = 0.0
        self.recent: deque[str] = deque(maxlen=2000)

    @property
    def elapsed(self) -> float:
        return self.elapsed_before + time.time() - self.started

    def write_config(self) -> None:
        (self.dir / "config.json").write_text(json.dumps(self.cfg.to_dict(), indent=1))

    def log(self, row: dict[str, Any]) -> None:
        new = not self.log_path.exists()
        with self.log_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)

    def progress(self, step: int, steps_per_s: float, curriculum: PsiTCurriculum, extra: str = "",
                 force: bool = False) -> None:
        now = time.time()
        if not force and now - self.last_print < self.cfg.log_every_seconds:
            return
        self.last_print = now
        outcomes = np.array(self.recent) if self.recent else np.array(["none"])
        share = {k: float(np.mean(outcomes == k)) for k in ("success", "crash", "timeout")}
        remaining = (self.cfg.total_steps - step) / max(steps_per_s, 1e-9)
        lo, hi = curriculum.range_deg
        print(f"[{self.elapsed / 60:6.1f} min] step {step / 1e6:7.2f}M/{self.cfg.total_steps / 1e6:.0f}M "
              f"{steps_per_s / 1e3:5.1f}k/s  success {share['success']:.3f} crash {share['crash']:.3f} "
              f"timeout {share['timeout']:.3f}  psi_t [{lo:.0f}, {hi:.0f}]  best eval {self.best_sr:.3f}"
              f"  ETA {remaining / 60:.0f} min {extra}", flush=True)

    def log_iteration(self, step: int, speed: float, curriculum: PsiTCurriculum, eval_sr: float,
                      extra: dict[str, float], note: str) -> None:
        """One CSV row (common columns + the algorithm's ``extra``) and a progress line."""
        recent = np.array(self.recent) if self.recent else np.array([""])
        self.log({"step": step, "minutes": round(self.elapsed / 60, 3), "steps_per_s": round(speed),
                  **{f"train_{k}": float(np.mean(recent == k)) for k in ("success", "crash", "timeout")},
                  "psi_t_low": curriculum.low, "psi_t_high": curriculum.high, "eval_success": eval_sr, **extra})
        self.progress(step, speed, curriculum, note, force=not np.isnan(eval_sr))

    def finish(self, policy_module: torch.nn.Module, step: int, checkpoint: Callable[[], None]) -> Path:
        """Final evaluation, checkpoint and ``final.pt``; returns the best policy's path."""
        self.evaluate_and_export(policy_module, step)
        checkpoint()
        self.export(policy_module, self.dir / "final.pt", step,
                    {"selection_success_rate": self.evaluations[-1]["success_rate"]})
        return self.dir / "best.pt"

    def evaluate_and_export(self, policy_module: torch.nn.Module, step: int) -> float:
        """Deterministic SR on the selection seeds; export ``best.pt`` when it improves."""
        policy_module.eval()

        def act(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return policy_module(torch.from_numpy(obs)).numpy()

        episodes = evaluate(act, self.test_config, self.cfg.eval_episodes, self.cfg.eval_seed).episodes
        sr = float(np.mean(episodes.is_("success")))
        crash = float(np.mean(episodes.is_("crash")))
        self.evaluations.append({"step": step, "success_rate": sr, "crash_rate": crash,
                                 "minutes": self.elapsed / 60})
        if sr > self.best_sr:
            self.best_sr, self.best_step = sr, step
            self.export(policy_module, self.dir / "best.pt", step, {"selection_success_rate": sr})
        return sr

    def export(self, module: torch.nn.Module, path: Path, step: int, evaluation: dict[str, Any]) -> None:
        export_policy(module, path, {
            "algorithm": self.cfg.algorithm,
            "observation_set": self.cfg.env.observation_set,
            "observation": self.spec.to_dict(),
            "reward": self.cfg.env.reward,
            "reward_weights": self.test_config.weights.__dict__,
            "env_config": self.test_config.to_dict(),
            "training": {"steps": step, "wall_time_s": round(self.elapsed, 1), "command": self.command,
                         "stages": self.stages,
                         "config": self.cfg.to_dict(), "evaluations": self.evaluations[-50:]},
            "evaluation": {"selection_seed": self.cfg.eval_seed, "episodes": self.cfg.eval_episodes, **evaluation},
        })

    def save_checkpoint(self, payload: dict[str, Any]) -> None:
        payload = {**payload, "config": self.cfg.to_dict(), "elapsed": self.elapsed, "best_sr": self.best_sr,
                   "best_step": self.best_step, "evaluations": self.evaluations, "recent": list(self.recent),
                   "torch_rng": torch.get_rng_state(), "stages": self.stages}
        tmp = self.dir / "last.ckpt.tmp"
        torch.save(payload, tmp)
        tmp.replace(self.dir / "last.ckpt")

    def restore(self, payload: dict[str, Any]) -> None:
        """Continue a run (``--resume``) or a previous stage (``--init-from``, whose stage list
        this run's command extends)."""
        saved = payload.get("stages", [])
        self.stages = saved if saved and saved[-1]["run_dir"] == str(self.dir) else [*saved, self.stages[-1]]
        self.elapsed_before = payload["elapsed"]
        self.started = time.time()
        self.best_sr, self.best_step = payload["best_sr"], payload["best_step"]
        self.evaluations = payload["evaluations"]
        self.recent = deque(payload["recent"], maxlen=2000)
        torch.set_rng_state(payload["torch_rng"])


def load_checkpoint(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint to resume at {path}")
    return torch.load(path, map_location="cpu", weights_only=False)


def record_endings(info: dict[str, Any], run: TrainingRun, curriculum: PsiTCurriculum) -> None:
    """Feed ended episodes (SAME_STEP autoreset's final_info) to the progress window and curriculum."""
    if "_final_info" not in info:
        return
    mask = info["_final_info"]
    final = info["final_info"]
    outcomes = final["outcome"][mask]
    run.recent.extend(outcomes.tolist())
    curriculum.record(outcomes == "success", final["oversampled"][mask])


def train_ppo(cfg: TrainConfig, run: TrainingRun, resume: dict[str, Any] | None) -> Path:
    p = cfg.ppo
    curriculum = PsiTCurriculum(cfg.curriculum)
    env = DynamicSoaringVectorEnv(cfg.env.num_envs, training_env_config(cfg.env, curriculum.range_deg))
    agent = PPOAgent(env.single_observation_space.shape[0], cfg)
    generator = torch.Generator().manual_seed(cfg.seed)
    if resume is None:
        obs, _ = env.reset(seed=cfg.seed * 100_000)
        step, iteration = 0, 0
        next_eval, next_ckpt = cfg.eval_every_steps, cfg.checkpoint_every_steps
    else:
        agent.load_state_dict(resume["agent"])
        curriculum.load_state_dict(resume["curriculum"])
        env.batch = resume["env_batch"]
        env._started = True
        obs = resume["obs"]
        generator.set_state(resume["generator"])
        step, iteration = resume["step"], resume["iteration"]
        next_eval, next_ckpt = resume["next_eval"], resume["next_ckpt"]
        run.restore(resume)
    per_iter = cfg.env.num_envs * p.rollout_steps
    shape = (p.rollout_steps, cfg.env.num_envs)

    def checkpoint() -> None:
        run.save_checkpoint({"algorithm": "ppo", "agent": agent.state_dict(), "curriculum": curriculum.state_dict(),
                             "env_batch": env.batch, "obs": obs, "generator": generator.get_state(),
                             "step": step, "iteration": iteration, "next_eval": next_eval, "next_ckpt": next_ckpt})

    while step < cfg.total_steps:
        if STOP.should_stop(cfg, step):
            pause(run, step, checkpoint)
        t0 = time.time()
        lr = agent.set_learning_rate(step / cfg.total_steps)
        buf_obs = torch.zeros((*shape, obs.shape[1]))
        buf_act = torch.zeros((*shape, 2))
        buf_logp, buf_val = torch.zeros(shape), torch.zeros(shape)
        rewards, dones = np.zeros(shape), np.zeros(shape)
        for t in range(p.rollout_steps):
            norm, action, logp, value = agent.act(obs)
            buf_obs[t], buf_act[t], buf_logp[t], buf_val[t] = norm, action, logp, value
            obs, reward, terminated, truncated, info = env.step(action.clamp(-1.0, 1.0).numpy())
            done = terminated | truncated
            rewards[t] = agent.return_scaler(reward, done) if p.normalize_returns else reward
            dones[t] = done
            record_endings(info, run, curriculum)
        advantages, returns = gae(rewards, buf_val.numpy(), dones, agent.value(obs), p.gamma, p.gae_lambda)
        batch = {"obs": buf_obs.reshape(-1, obs.shape[1]), "actions": buf_act.reshape(-1, 2),
                 "log_probs": buf_logp.reshape(-1), "advantages": torch.from_numpy(advantages).float().reshape(-1),
                 "returns": torch.from_numpy(returns).float().reshape(-1)}
        stats = agent.update(batch, generator)
        step += per_iter
        iteration += 1
        if curriculum.maybe_widen(step):
            env.set_psi_t_range(*curriculum.range_deg)
        speed = per_iter / (time.time() - t0)
        eval_sr = float("nan")
        if step >= next_eval:
            eval_sr = run.evaluate_and_export(agent.policy(), step)
            next_eval += cfg.eval_every_steps
        run.log_iteration(step, speed, curriculum, eval_sr, {"lr": lr, **stats}, f"std {stats['action_std']:.3f}")
        if step >= next_ckpt:
            checkpoint()
            next_ckpt += cfg.checkpoint_every_steps
    return run.finish(agent.policy(), step, checkpoint)


TRAINERS: dict[str, Callable[[TrainConfig, TrainingRun, dict[str, Any] | None], Path]] = {
    "ppo": train_ppo, "sac": train_sac}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m ds_policy.train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="ppo", choices=sorted(PROFILES), help="training profile")
    parser.add_argument("--run-dir", type=Path, default=None, help="output directory (default runs/<config>)")
    parser.add_argument("--resume", action="store_true", help="continue from <run-dir>/last.ckpt")
    parser.add_argument("--init-from", type=Path, default=None,
                        help="start a new run from the networks of another run's last.ckpt (fine-tuning)")
    parser.add_argument("overrides", nargs="*", help="settings as section.name=value, e.g. ppo.learning_rate=1e-4")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    run_dir = args.run_dir or Path("runs") / args.config
    resume = load_checkpoint(run_dir / "last.ckpt") if args.resume else None
    if resume is not None:
        config = apply_overrides(config_from_dict(resume["config"]), args.overrides)
    else:
        config = apply_overrides(PROFILES[args.config], args.overrides)
    if args.init_from is not None:
        source = load_checkpoint(args.init_from)
        if source["algorithm"] != config.algorithm:
            raise SystemExit(f"--init-from {args.init_from} is a {source['algorithm']} checkpoint, not {config.algorithm}")
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)  # before any network is built; a resume restores the saved state
    command = "python -m ds_policy.train " + " ".join(argv if argv is not None else sys.argv[1:])
    run = TrainingRun(config, run_dir, command)
    run.write_config()
    STOP.install()
    if args.init_from is not None and resume is None:
        resume = _fresh_from(source, config)
    print(f"training {config.algorithm} ({args.config}) into {run_dir}; {config.total_steps / 1e6:.0f}M steps",
          flush=True)
    best = TRAINERS[config.algorithm](config, run, resume)
    print(f"done: best policy {best} (selection SR {run.best_sr:.3f} at step {run.best_step})", flush=True)
    return 0


def _fresh_from(source: dict[str, Any], config: TrainConfig) -> dict[str, Any]:
    """A resume payload that keeps another run's networks and normaliser but restarts counters,
    optimiser schedule and curriculum under ``config``."""
    curriculum = PsiTCurriculum(config.curriculum)
    env_settings = config.env
    env = DynamicSoaringVectorEnv(env_settings.num_envs, training_env_config(env_settings, curriculum.range_deg))
    obs, _ = env.reset(seed=config.seed * 100_000)
    agent_state = dict(source["agent"])
    agent_state.pop("optimizer", None)
    return {**source, "agent": agent_state, "curriculum": curriculum.state_dict(), "env_batch": env.batch, "obs": obs,
            "generator": torch.Generator().manual_seed(config.seed).get_state(), "step": 0, "iteration": 0,
            "next_eval": config.eval_every_steps, "next_ckpt": config.checkpoint_every_steps,
            "elapsed": source["elapsed"], "best_sr": -1.0, "best_step": 0, "evaluations": [], "recent": []}


if __name__ == "__main__":
    sys.exit(main())
