"""Training throughput per algorithm and profile on this machine.

    OMP_NUM_THREADS=1 python benchmarks/train_throughput.py [--profiles ppo sac paper] [--threads 1] [--compile]
    OMP_NUM_THREADS=1 python benchmarks/train_throughput.py --profiles paper_track --study arch   # each network size
    python benchmarks/train_throughput.py --log runs/ppo/log.csv     # minutes to 50/90/95/97/98 % SR
    python benchmarks/train_throughput.py --log A/log.csv B/log.csv --plot sr.png [--card P.json]  # SR against minutes

For PPO: environment decision steps/s while collecting a rollout, gradient updates/s (one update
= one minibatch step of actor and critic) and the resulting end-to-end steps/s of an iteration.
For SAC: gradient updates/s at the profile's batch size and the end-to-end steps/s implied by the
profile's update ratio. ``--compile``: PPO's actor and critic networks through ``torch.compile``
(inductor) for the update figure, to compare with the eager one. ``--study NAME``: each
configuration of that ablation study (``ds_policy.config.STUDIES``) on each profile, with its cost
relative to the profile's own. ``--log`` reads training logs (``log.csv``) and prints when the
deterministic selection SR first reached 50 %, 90 %, 95 %, 97 % and 98 %; ``--plot`` draws their
selection SR against minutes of training (PNG).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from ds_policy.config import PROFILES, STUDIES, TrainConfig, apply_overrides
from ds_policy.ppo import PPOAgent
from ds_policy.sac import ReplayBuffer, SACAgent
from ds_policy.config import training_env_config
from ds_sim.vector_env import DynamicSoaringVectorEnv


def _timed(fn, seconds: float) -> float:
    """Calls per second of ``fn`` over about ``seconds``."""
    fn()
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        count += 1
    return count / (time.perf_counter() - start)


def ppo_figures(cfg: TrainConfig, seconds: float, compiled: bool = False) -> dict[str, float]:
    env = DynamicSoaringVectorEnv(cfg.env.num_envs, training_env_config(cfg.env, (0.0, 180.0)))
    agent = PPOAgent(env.single_observation_space.shape[0], cfg)
    obs, _ = env.reset(seed=0)
    state = {"obs": obs}

    def collect() -> None:
        _, action, _, _ = agent.act(state["obs"])
        state["obs"], *_ = env.step(action.clamp(-1, 1).numpy())

    env_rate = _timed(collect, seconds) * cfg.env.num_envs
    n = cfg.ppo.minibatch_size
    batch = {"obs": torch.randn(n, obs.shape[1]), "actions": torch.randn(n, 2), "log_probs": torch.zeros(n),
             "advantages": torch.randn(n), "returns": torch.randn(n)}
    one_pass = PPOAgent(obs.shape[1], cfg)
    one_pass.cfg = type(cfg.ppo)(**{**cfg.ppo.__dict__, "epochs": 1})
    if compiled:  # the first timed call compiles (forward and backward graphs)
        one_pass.actor.mean, one_pass.critic = torch.compile(one_pass.actor.mean), torch.compile(one_pass.critic)
    generator = torch.Generator().manual_seed(0)
    update_rate = _timed(lambda: one_pass.update(batch, generator), seconds)
    samples = cfg.env.num_envs * cfg.ppo.rollout_steps
    updates = cfg.ppo.epochs * math.ceil(samples / n)
    iteration = samples / env_rate + updates / update_rate
    return {"env steps/s (collect)": env_rate, "updates/s": update_rate, "end-to-end steps/s": samples / iteration}


def sac_figures(cfg: TrainConfig, seconds: float) -> dict[str, float]:
    env = DynamicSoaringVectorEnv(cfg.env.num_envs, training_env_config(cfg.env, (0.0, 180.0)))
    size = env.single_observation_space.shape[0]
    agent = SACAgent(size, cfg)
    buffer = ReplayBuffer(max(cfg.sac.batch_size * 4, 10_000), size)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    while buffer.size < buffer.capacity:
        action = rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32)
        nxt, reward, term, trunc, _ = env.step(action)
        buffer.add(obs, action, reward, nxt, term | trunc)
        obs = nxt
    state = {"obs": obs}

    def collect() -> None:
        state["obs"], *_ = env.step(agent.act(state["obs"]))

    env_rate = _timed(collect, seconds) * cfg.env.num_envs
    update_rate = _timed(lambda: agent.update(buffer.sample(cfg.sac.batch_size, rng)), seconds)
    per_vector_step = 1.0 / (env_rate / cfg.env.num_envs) + cfg.sac.updates_per_env_step / update_rate
    return {"env steps/s (collect)": env_rate, "updates/s": update_rate,
            "end-to-end steps/s": cfg.env.num_envs / per_vector_step}


def evaluations(log_path: Path) -> list[dict[str, str]]:
    """The rows of a training log that carry a selection evaluation."""
    return [r for r in csv.DictReader(log_path.open()) if r.get("eval_success") not in ("", "nan", None)]


def milestones(log_path: Path) -> None:
    evaluated = evaluations(log_path)
    print(f"{log_path}: {len(evaluated)} evaluations")
    for level in (0.5, 0.9, 0.95, 0.97, 0.98):
        hit = next((r for r in evaluated if float(r["eval_success"]) >= level), None)
        if hit is None:
            best = max((float(r["eval_success"]) for r in evaluated), default=float("nan"))
            print(f"  {level:.0%}: not reached (best {best:.3f})")
        else:
            print(f"  {level:.0%}: {float(hit['minutes']):.1f} min, {int(float(hit['step'])) / 1e6:.1f} M steps")


def plot_curves(logs: list[Path], out: Path, cards: list[Path] = ()) -> None:
    """Selection SR against minutes of training, one line per log (named by its run directory)
    and per policy card (its ``selection_evaluations``: for a staged policy, its last stage's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for path in logs:
        rows = evaluations(path)
        ax.plot([float(r["minutes"]) for r in rows], [100 * float(r["eval_success"]) for r in rows], marker=".",
                label=path.parent.name)
    for path in cards:
        rows = json.loads(path.read_text())["selection_evaluations"]
        ax.plot([r["minutes"] for r in rows], [100 * r["success_rate"] for r in rows], marker=".",
                label=f"{path.stem}.pt (card)")
    for level in (95, 97, 98):
        ax.axhline(level, color="0.8", lw=0.8, zorder=0)
    ax.set_xlabel("minutes of training (wall time)")
    ax.set_ylabel("selection SR (%, 1000 missions)")
    ax.set_ylim(0, 100)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profiles", nargs="*", default=["ppo", "ppo_finetune", "sac", "paper"])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--compile", action="store_true", help="PPO's networks through torch.compile")
    parser.add_argument("--study", choices=sorted(STUDIES), default=None,
                        help="also each configuration of this ablation study, on each profile")
    parser.add_argument("--log", type=Path, nargs="*", default=[], help="training logs to read milestones from")
    parser.add_argument("--plot", type=Path, default=None, help="with --log: draw SR against minutes into this PNG")
    parser.add_argument("--card", type=Path, nargs="*", default=[],
                        help="with --plot: policy cards (JSON) whose selection evaluations to draw too")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for path in args.log:
        milestones(path)
    if args.plot is not None and args.log:
        plot_curves(args.log, args.plot, args.card)
    if args.log:
        return
    print(f"torch threads: {args.threads}")
    for name in args.profiles:
        base = None
        for label, overrides in [(name, [])] + [(f"{name} {config}", over) for config, over in STUDIES.get(args.study, {}).items()]:
            cfg = apply_overrides(PROFILES[name], list(overrides))
            figures = ppo_figures(cfg, args.seconds, args.compile) if cfg.algorithm == "ppo" else sac_figures(cfg, args.seconds)
            text = ", ".join(f"{k} {v:,.0f}" if v >= 10 else f"{k} {v:.2f}" for k, v in figures.items())
            print(f"{label:13s} ({cfg.algorithm}, {cfg.env.num_envs} envs, hidden {cfg.network.actor_hidden}/"
                  f"{cfg.network.critic_hidden}): {text}")
            hours_per_million = 1e6 / figures["end-to-end steps/s"] / 3600
            base = base or hours_per_million
            print(f"{'':13s} -> {hours_per_million:.3f} h per million environment steps (paper, RTX A4000: 0.3-0.6 h)"
                  + (f"; {hours_per_million / base:.1f}x the profile's own" if overrides else ""))


if __name__ == "__main__":
    main()
