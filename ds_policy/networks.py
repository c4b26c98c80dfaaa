"""Neural networks: MLPs, the observation normaliser, the actors and critics, the export module.

All networks are float32 over the float64 simulator. Actions live in [-1, 1]^2 (the env's
action space); observations are the env's scaled observations. Training may put the networks on
a CUDA device (:func:`resolve_device`); exported modules are always CPU copies.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ds_policy.config import NetworkConfig

LOG_STD_MAX = 1.0


def resolve_device(name: str) -> torch.device:
    """``"auto"`` (CUDA when available, else the CPU), ``"cpu"`` or ``"cuda"`` (``"cuda:N"``) as a
    torch device; CUDA asked for where there is none raises ``ValueError``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r} asked for, but this torch ({torch.__version__}) sees no CUDA device")
        return torch.device(name)
    raise ValueError(f"device must be auto, cpu or cuda[:N], got {name!r}")


def mlp(sizes: list[int], activation: str, out_gain: float = 1.0) -> nn.Sequential:
    """Linear layers with ``activation`` between them (orthogonal init, last layer gain ``out_gain``)."""
    act = {"tanh": nn.Tanh, "leaky_relu": lambda: nn.LeakyReLU(0.01)}[activation]
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        linear = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(linear.weight, out_gain if last else math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if not last:
            layers.append(act())
    return nn.Sequential(*layers)


class RunningNormalizer(nn.Module):
    """Running mean and variance of the observations (Chan's parallel update), float64 buffers.

    ``forward`` returns clamp((x - mean) / sqrt(var + eps), -clip, clip) in float32.
    """

    def __init__(self, size: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))
        self.clip = clip
        self.eps = eps

    @torch.jit.ignore
    def update(self, batch: torch.Tensor) -> None:
        x = batch.detach().double()
        mean, var, count = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta = mean - self.mean
        total = self.count + count
        self.mean += delta * count / total
        self.var = (self.var * self.count + var * count + delta**2 * self.count * count / total) / total
        self.count = total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = (x.double() - self.mean) / torch.sqrt(self.var + self.eps)
        return torch.clamp(z, -self.clip, self.clip).float()


class GaussianActor(nn.Module):
    """PPO actor: mean = MLP(obs), state-independent log std floored at ``log_std_min``."""

    def __init__(self, obs_size: int, net: NetworkConfig) -> None:
        super().__init__()
        self.mean = mlp([obs_size, *net.actor_hidden, 2], net.activation, out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((2,), net.log_std_init))
        self.log_std_min = net.log_std_min

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        log_std = torch.clamp(self.log_std, self.log_std_min, LOG_STD_MAX)
        mean = self.mean(obs)
        return torch.distributions.Normal(mean, log_std.exp().expand_as(mean))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.clamp(self.mean(obs), -1.0, 1.0)


class SquashedGaussianActor(nn.Module):
    """SAC actor: a = tanh(u), u ~ N(mu(obs), sigma(obs)); log-prob with the tanh Jacobian."""

    def __init__(self, obs_size: int, net: NetworkConfig) -> None:
        super().__init__()
        self.body = mlp([obs_size, *net.actor_hidden, 4], net.activation, out_gain=0.01)

    def _head(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.body(obs)
        mean, log_std = out[:, :2], out[:, 2:]
        return mean, torch.clamp(log_std, -5.0, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised action and its log-probability (sum over the 2 dimensions)."""
        mean, log_std = self._head(obs)
        pre = mean + log_std.exp() * torch.randn_like(mean)
        return torch.tanh(pre), squashed_log_prob(pre, mean, log_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.body(obs)[:, :2])


def squashed_log_prob(pre: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log pi(tanh(pre)) for pre ~ N(mean, exp(log_std)): Gaussian log-density minus
    sum log(1 - tanh(pre)^2), the latter in the stable form 2 (log 2 - pre - softplus(-2 pre))."""
    gaussian = (-0.5 * ((pre - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    jacobian = (2.0 * (math.log(2.0) - pre - nn.functional.softplus(-2.0 * pre))).sum(-1)
    return gaussian - jacobian


class QCritic(nn.Module):
    """Q(obs, action) MLP."""

    def __init__(self, obs_size: int, net: NetworkConfig) -> None:
        super().__init__()
        self.q = mlp([obs_size + 2, *net.critic_hidden, 1], net.activation)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.q(torch.cat([obs, action], dim=-1)).squeeze(-1)


class DeterministicPolicy(nn.Module):
    """The exported module: env observation -> normaliser -> actor's deterministic action."""

    def __init__(self, normalizer: RunningNormalizer, actor: nn.Module) -> None:
        super().__init__()
        self.normalizer = normalizer
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.clamp(self.actor(self.normalizer(obs)), -1.0, 1.0)
