"""Deterministic success rate of a policy on fixed seeds, for checkpoint selection in training."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ds_sim.batch import SoaringBatch
from ds_sim.config import EnvConfig


def fly_once(policy: Callable[[np.ndarray], np.ndarray], config: EnvConfig, episodes: int, seed: int,
             batch_size: int = 1000) -> dict[str, np.ndarray]:
    """Fly ``episodes`` missions (slot i seeded with seed + i) once each to their end.

    Returns per-episode arrays: ``outcome`` (str), ``psi_t`` (deg), ``w_ref`` (m/s), ``delta`` (m),
    ``decisions``.
    """
    parts: list[dict[str, np.ndarray]] = []
    for start in range(0, episodes, batch_size):
        n = min(batch_size, episodes - start)
        batch = SoaringBatch(config, n)
        batch.seed([seed + start + i for i in range(n)])
        batch.reset_slots(np.arange(n))
        outcome = np.full(n, "", dtype=object)
        decisions = np.zeros(n, dtype=np.int64)
        running = np.ones(n, dtype=bool)
        psi_t = np.degrees(batch.psi_t.copy())
        w_ref, delta = batch.wind_params.w_ref.copy(), batch.wind_params.delta.copy()
        while running.any():
            result = batch.step(policy(batch.observe()))
            ended = running & (result["terminated"] | result["truncated"])
            outcome[ended] = result["info"]["outcome"][ended]
            decisions[ended] = batch.decisions[ended]
            running &= ~ended
            # ended slots fly on (their results are ignored) until every episode has ended
        parts.append({"outcome": outcome, "psi_t": psi_t, "w_ref": w_ref, "delta": delta, "decisions": decisions})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def success_rate(results: dict[str, np.ndarray]) -> float:
    return float(np.mean(results["outcome"] == "success"))

