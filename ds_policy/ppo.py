"""PPO with a clipped objective and GAE over the batched environment (read top to bottom).

One iteration (:func:`train_ppo`): T decisions in each of the B envs with the sampling policy,
generalised advantage estimates, then ``epochs`` passes of minibatch updates of actor and
critic. The run directory, evaluation, checkpoints and resume are :mod:`ds_policy.run`'s. Observations are
normalised by a running mean/std that is part of the exported policy; rewards are scaled by the
running std of the discounted return. Timeouts are treated as terminal (the -15 penalty makes
them part of the task).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ds_policy.config import PPOConfig, TrainConfig
from ds_policy.networks import DeterministicPolicy, GaussianActor, RunningNormalizer, mlp, resolve_device
from ds_policy.run import TrainingRun


def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_value: np.ndarray,
        gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns for arrays of shape (T, B); ``dones[t]`` = episode ended at step t
    (no bootstrap through it). ``last_value`` (B,) is V of the observation after step T-1."""
    steps = rewards.shape[0]
    advantages = np.zeros_like(rewards)
    running = np.zeros_like(last_value)
    for t in reversed(range(steps)):
        next_value = last_value if t == steps - 1 else values[t + 1]
        alive = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * alive - values[t]
        running = delta + gamma * lam * alive * running
        advantages[t] = running
    return advantages, advantages + values


class ReturnScaler:
    """Divides rewards by the running std of each env's discounted return."""

    def __init__(self, num_envs: int, gamma: float) -> None:
        self.gamma = gamma
        self.returns = np.zeros(num_envs)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        self.returns = self.returns * self.gamma + reward
        batch_mean, batch_var, n = self.returns.mean(), self.returns.var(), self.returns.size
        delta, total = batch_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total
        self.returns[done] = 0.0
        return reward / np.sqrt(self.var + 1e-8)


class PPOAgent:
    """Actor, critic, normaliser, optimiser and the update rule."""

    def __init__(self, obs_size: int, config: TrainConfig) -> None:
        self.cfg: PPOConfig = config.ppo
        net = config.network
        self.device = resolve_device(config.device)
        self.normalizer = RunningNormalizer(obs_size).to(self.device)
        self.actor = GaussianActor(obs_size, net).to(self.device)
        self.critic = mlp([obs_size, *net.critic_hidden, 1], net.activation).to(self.device)
        self.optimizer = torch.optim.Adam([*self.actor.parameters(), *self.critic.parameters()],
                                          lr=self.cfg.learning_rate, eps=1e-5)
        self.return_scaler = ReturnScaler(config.env.num_envs, self.cfg.gamma)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Normalised obs, sampled action, its log-prob and the value estimate for a raw obs batch."""
        raw = torch.from_numpy(obs).to(self.device)
        self.normalizer.update(raw)
        norm = self.normalizer(raw)
        dist = self.actor.distribution(norm)
        action = dist.sample()
        return norm, action, dist.log_prob(action).sum(-1), self.critic(norm).squeeze(-1)

    @torch.no_grad()
    def value(self, obs: np.ndarray) -> np.ndarray:
        return self.critic(self.normalizer(torch.from_numpy(obs).to(self.device))).squeeze(-1).cpu().numpy()

    def set_learning_rate(self, fraction_done: float) -> float:
        c = self.cfg
        lr = c.learning_rate + (c.final_learning_rate - c.learning_rate) * min(1.0, fraction_done)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        return lr

    def horizon(self, fraction_done: float) -> tuple[float, float]:
        """(gamma, GAE lambda) at this point of the run; the return scaler follows gamma."""
        c = self.cfg
        long = fraction_done >= c.long_horizon_from
        gamma, lam = (c.gamma_long, c.gae_lambda_long) if long else (c.gamma, c.gae_lambda)
        self.return_scaler.gamma = gamma
        return gamma, lam

    def update(self, batch: dict[str, torch.Tensor], generator: torch.Generator) -> dict[str, float]:
        """``epochs`` passes of clipped-surrogate minibatch updates over a flattened rollout."""
        c = self.cfg
        n = batch["obs"].shape[0]
        stats: dict[str, list[float]] = {"policy_loss": [], "value_loss": [], "entropy": [], "clip_frac": []}
        for _ in range(c.epochs):
            order = torch.randperm(n, generator=generator)
            for start in range(0, n, c.minibatch_size):
                idx = order[start:start + c.minibatch_size]
                obs, action = batch["obs"][idx], batch["actions"][idx]
                adv = batch["advantages"][idx]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                dist = self.actor.distribution(obs)
                log_prob = dist.log_prob(action).sum(-1)
                ratio = (log_prob - batch["log_probs"][idx]).exp()
                policy_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - c.clip_coef, 1 + c.clip_coef)).mean()
                value_loss = 0.5 * (self.critic(obs).squeeze(-1) - batch["returns"][idx]).pow(2).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = policy_loss + c.value_coef * value_loss - c.entropy_coef * entropy
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_([*self.actor.parameters(), *self.critic.parameters()], c.max_grad_norm)
                self.optimizer.step()
                stats["policy_loss"].append(policy_loss.item())
                stats["value_loss"].append(value_loss.item())
                stats["entropy"].append(entropy.item())
                stats["clip_frac"].append(((ratio - 1).abs() > c.clip_coef).float().mean().item())
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out["action_std"] = float(self.actor.log_std.detach().clamp(min=self.actor.log_std_min).exp().mean())
        return out

    def policy(self) -> DeterministicPolicy:
        """The deterministic export module (normaliser + clamped actor mean)."""
        return DeterministicPolicy(copy.deepcopy(self.normalizer).cpu(), copy.deepcopy(self.actor).cpu()).eval()

    def state_dict(self) -> dict[str, Any]:
        return {"normalizer": self.normalizer.state_dict(), "actor": self.actor.state_dict(),
                "critic": self.critic.state_dict(), "optimizer": self.optimizer.state_dict(),
                "return_scaler": vars(self.return_scaler).copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.normalizer.load_state_dict(state["normalizer"])
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        if "optimizer" in state:  # absent when fine-tuning from another run's networks
            self.optimizer.load_state_dict(state["optimizer"])
        scaler = dict(state["return_scaler"])
        if scaler["returns"].shape != self.return_scaler.returns.shape:
            scaler["returns"] = np.zeros_like(self.return_scaler.returns)
        vars(self.return_scaler).update(scaler)


def train_ppo(cfg: TrainConfig, run: TrainingRun, resume: dict[str, Any] | None,
              init_from: dict[str, Any] | None = None) -> Path:
    """The PPO loop; ``resume`` continues this run's checkpoint, ``init_from`` starts from another
    run's networks and normaliser (fresh optimiser, schedule, curriculum and counters)."""
    p = cfg.ppo
    env = run.env
    agent = PPOAgent(env.single_observation_space.shape[0], cfg)
    generator = torch.Generator().manual_seed(cfg.seed)
    iteration = 0
    run.begin(resume)
    if resume is not None:
        agent.load_state_dict(resume["agent"])
        generator.set_state(resume["generator"])
        iteration = resume["iteration"]
    elif init_from is not None:
        agent.load_state_dict({k: v for k, v in init_from["agent"].items() if k != "optimizer"})
        run.continue_stages(init_from)
    per_iter = cfg.env.num_envs * p.rollout_steps
    shape = (p.rollout_steps, cfg.env.num_envs)

    def algorithm_state() -> dict[str, Any]:
        return {"agent": agent.state_dict(), "generator": generator.get_state(), "iteration": iteration}

    while not run.done:
        run.pause_if_asked(algorithm_state)
        t0 = time.time()
        lr = agent.set_learning_rate(run.progress)
        gamma, lam = agent.horizon(run.progress)
        on = {"device": agent.device}
        buf_obs = torch.zeros((*shape, run.obs.shape[1]), **on)
        buf_act = torch.zeros((*shape, 2), **on)
        buf_logp, buf_val = torch.zeros(shape, **on), torch.zeros(shape, **on)
        rewards, dones = np.zeros(shape), np.zeros(shape)
        for t in range(p.rollout_steps):
            norm, action, logp, value = agent.act(run.obs)
            buf_obs[t], buf_act[t], buf_logp[t], buf_val[t] = norm, action, logp, value
            run.obs, reward, terminated, truncated, info = env.step(action.clamp(-1.0, 1.0).cpu().numpy())
            done = terminated | truncated
            rewards[t] = agent.return_scaler(reward, done) if p.normalize_returns else reward
            dones[t] = done
            run.record_step(reward, info)
        advantages, returns = gae(rewards, buf_val.cpu().numpy(), dones, agent.value(run.obs), gamma, lam)
        batch = {"obs": buf_obs.reshape(-1, run.obs.shape[1]), "actions": buf_act.reshape(-1, 2),
                 "log_probs": buf_logp.reshape(-1), "advantages": torch.from_numpy(advantages).float().reshape(-1).to(agent.device),
                 "returns": torch.from_numpy(returns).float().reshape(-1).to(agent.device)}
        stats = agent.update(batch, generator)
        iteration += 1
        run.advance(per_iter)
        speed = per_iter / (time.time() - t0)
        run.snapshot_if_due(agent.policy)
        eval_sr = run.evaluate_if_due(agent.policy)
        run.log_iteration(speed, eval_sr, {"lr": lr, "gamma": gamma, **stats}, f"std {stats['action_std']:.3f}")
        run.checkpoint_if_due(algorithm_state)
    return run.finish(agent.policy(), algorithm_state)
