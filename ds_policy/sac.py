"""Soft actor-critic (Haarnoja et al. 2018) over the batched environment (read top to bottom).

Twin Q critics with Polyak-averaged targets, a tanh-squashed Gaussian actor, automatic entropy
temperature. Every vector step adds B transitions to the replay buffer and, after the warm-up
of random actions, makes ``updates_per_env_step`` gradient updates. Observations are the env's
scaled observations (no running normalisation: the exported module carries an identity
normaliser). Timeouts are treated as terminal.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ds_policy.config import SACConfig, TrainConfig
from ds_policy.networks import DeterministicPolicy, QCritic, RunningNormalizer, SquashedGaussianActor, resolve_device
from ds_policy.run import TrainingRun


def sac_target(reward: torch.Tensor, done: torch.Tensor, q1_next: torch.Tensor, q2_next: torch.Tensor,
               next_log_prob: torch.Tensor, alpha: float | torch.Tensor, gamma: float) -> torch.Tensor:
    """Soft Bellman target r + gamma (1 - done) (min(Q1', Q2') - alpha log pi(a'|s'))."""
    return reward + gamma * (1.0 - done) * (torch.min(q1_next, q2_next) - alpha * next_log_prob)


class ReplayBuffer:
    """Circular float32 buffer of (obs, action, reward, next_obs, done)."""

    def __init__(self, capacity: int, obs_size: int) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_size), np.float32)
        self.next_obs = np.zeros((capacity, obs_size), np.float32)
        self.actions = np.zeros((capacity, 2), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.dones = np.zeros(capacity, np.float32)
        self.position = 0
        self.size = 0

    def add(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray, next_obs: np.ndarray,
            done: np.ndarray) -> None:
        n = obs.shape[0]
        idx = (self.position + np.arange(n)) % self.capacity
        self.obs[idx], self.actions[idx], self.rewards[idx] = obs, action, reward
        self.next_obs[idx], self.dones[idx] = next_obs, done
        self.position = int((self.position + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator,
               device: torch.device = torch.device("cpu")) -> dict[str, torch.Tensor]:
        """A uniform minibatch (indices from ``rng``) as float32 tensors on ``device``."""
        idx = rng.integers(0, self.size, batch_size)
        columns = {"obs": self.obs, "actions": self.actions, "rewards": self.rewards, "next_obs": self.next_obs,
                   "dones": self.dones}
        return {name: torch.from_numpy(column[idx]).to(device) for name, column in columns.items()}


class SACAgent:
    """Actor, twin critics and their targets, temperature, optimisers and the update rule."""

    def __init__(self, obs_size: int, config: TrainConfig) -> None:
        self.cfg: SACConfig = config.sac
        c, net = self.cfg, config.network
        self.device = resolve_device(config.device)
        self.actor = SquashedGaussianActor(obs_size, net).to(self.device)
        self.q1, self.q2 = QCritic(obs_size, net).to(self.device), QCritic(obs_size, net).to(self.device)
        self.q1_target, self.q2_target = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
        self.log_alpha = torch.tensor(float(np.log(c.initial_alpha)), requires_grad=True, device=self.device)
        # foreach: one kernel per operation over all tensors, not one per tensor (fewer Python calls)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.learning_rate, weight_decay=c.weight_decay,
                                          foreach=True)
        self.critic_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=c.learning_rate,
                                           weight_decay=c.weight_decay, foreach=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=c.learning_rate)
        self._online = [*self.q1.parameters(), *self.q2.parameters()]
        self._target = [*self.q1_target.parameters(), *self.q2_target.parameters()]
        self.gamma = c.gamma
        self.normalizer = RunningNormalizer(obs_size)  # identity: SAC sees the env's scaled observations

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    def set_horizon(self, fraction_done: float) -> float:
        """gamma at this point of the run: ``gamma``, then ``gamma_long`` from ``long_horizon_from``."""
        self.gamma = self.cfg.gamma_long if fraction_done >= self.cfg.long_horizon_from else self.cfg.gamma
        return self.gamma

    def set_learning_rate(self, fraction_done: float) -> float:
        """The actor's and critics' learning rate at this point of the run: ``learning_rate``,
        then linear to ``final_learning_rate`` from ``anneal_from`` to the end."""
        c = self.cfg
        share = 0.0 if c.anneal_from >= 1.0 else max(0.0, fraction_done - c.anneal_from) / (1.0 - c.anneal_from)
        lr = c.learning_rate + (c.final_learning_rate - c.learning_rate) * min(1.0, share)
        for opt in (self.actor_opt, self.critic_opt):
            for group in opt.param_groups:
                group["lr"] = lr
        return lr

    def _clip(self, params: Any) -> None:
        if self.cfg.max_grad_norm > 0:
            nn.utils.clip_grad_norm_(params, self.cfg.max_grad_norm)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.cfg
        alpha = self.alpha.detach()
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(batch["next_obs"])
            target = sac_target(batch["rewards"], batch["dones"], self.q1_target(batch["next_obs"], next_action),
                                self.q2_target(batch["next_obs"], next_action), next_log_prob, alpha, self.gamma)
        q1, q2 = self.q1(batch["obs"], batch["actions"]), self.q2(batch["obs"], batch["actions"])
        critic_loss = 0.5 * ((q1 - target).pow(2).mean() + (q2 - target).pow(2).mean())
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self._clip([*self.q1.parameters(), *self.q2.parameters()])
        self.critic_opt.step()

        action, log_prob = self.actor.sample(batch["obs"])
        q_pi = torch.min(self.q1(batch["obs"], action), self.q2(batch["obs"], action))
        actor_loss = (alpha * log_prob - q_pi).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self._clip(self.actor.parameters())
        self.actor_opt.step()

        alpha_loss = -(self.log_alpha * (log_prob.detach() + c.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():  # Polyak averaging: target <- target + tau (online - target)
            torch._foreach_lerp_(self._target, self._online, c.tau)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "alpha": alpha.item(),
                "entropy": -log_prob.mean().item()}

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.actor.sample(torch.from_numpy(obs).to(self.device))
        return action.cpu().numpy()

    def policy(self) -> DeterministicPolicy:
        return DeterministicPolicy(copy.deepcopy(self.normalizer), copy.deepcopy(self.actor).cpu()).eval()

    def state_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name).state_dict() for name in
                ("actor", "q1", "q2", "q1_target", "q2_target", "actor_opt", "critic_opt", "alpha_opt")} | {
            "log_alpha": self.log_alpha.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("actor", "q1", "q2", "q1_target", "q2_target"):
            getattr(self, name).load_state_dict(state[name])
        for name in ("actor_opt", "critic_opt", "alpha_opt"):
            if name in state:
                getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])


def train_sac(cfg: TrainConfig, run: TrainingRun, resume: dict[str, Any] | None,
              init_from: dict[str, Any] | None = None) -> Path:
    """The SAC loop; ``resume`` continues this run's checkpoint (replay buffer included),
    ``init_from`` starts from another run's networks and replay buffer (fresh optimisers,
    curriculum and counters)."""
    c = cfg.sac
    env = run.env
    obs_size = env.single_observation_space.shape[0]
    agent = SACAgent(obs_size, cfg)
    buffer = ReplayBuffer(c.buffer_size, obs_size)
    rng = np.random.default_rng(cfg.seed)
    updates, debt = 0, 0.0
    run.begin(resume)
    if resume is not None:
        agent.load_state_dict(resume["agent"])
        buffer, rng, updates, debt = resume["buffer"], resume["rng"], resume["updates"], resume["debt"]
    elif init_from is not None:
        agent.load_state_dict({k: v for k, v in init_from["agent"].items() if not k.endswith("_opt")})
        buffer = init_from["buffer"]
        run.continue_stages(init_from)

    def algorithm_state() -> dict[str, Any]:
        return {"agent": agent.state_dict(), "buffer": buffer, "rng": rng, "updates": updates, "debt": debt}

    stats: dict[str, float] = {}
    lr = c.learning_rate
    window_start, window_steps = time.time(), 0
    while not run.done:
        run.pause_if_asked(algorithm_state)
        if run.step < c.warmup_steps:
            action = rng.uniform(-1.0, 1.0, (env.num_envs, 2)).astype(np.float32)
        else:
            action = agent.act(run.obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        done = terminated | truncated
        real_next = next_obs.copy()
        if "_final_obs" in info:
            real_next[info["_final_obs"]] = info["final_obs"][info["_final_obs"]]
        buffer.add(run.obs, action, reward, real_next, done)
        run.record_step(reward, info)
        run.obs = next_obs
        window_steps += env.num_envs
        if run.step + env.num_envs >= c.warmup_steps:
            agent.set_horizon(run.progress)
            lr = agent.set_learning_rate(run.progress)
            debt += c.updates_per_env_step
            while debt >= 1.0:
                stats = agent.update(buffer.sample(c.batch_size, rng, agent.device))
                updates += 1
                debt -= 1.0
        run.advance(env.num_envs)
        run.snapshot_if_due(agent.policy)
        eval_sr = run.evaluate_if_due(agent.policy)
        now = time.time()
        if now - window_start >= cfg.log_every_seconds or not np.isnan(eval_sr):
            speed = window_steps / max(now - window_start, 1e-9)
            losses = {k: stats.get(k, float("nan")) for k in ("critic_loss", "actor_loss", "alpha", "entropy")}
            run.log_iteration(speed, eval_sr, {"updates": updates, "gamma": agent.gamma, "learning_rate": lr, **losses},
                              f"alpha {losses['alpha']:.3f}  gamma {agent.gamma:g}")
            window_start, window_steps = now, 0
        run.checkpoint_if_due(algorithm_state)
    return run.finish(agent.policy(), algorithm_state)
