"""Flying a policy over batched episodes: the environment's own Monte Carlo service.

Protocol: a batch of B episodes, slot i seeded with ``seed + i``, each flown once to its end
(success, crash or timeout) with autoreset off; the policy is queried only for the episodes
still flying (batched inference), finished slots are parked on a fresh mission and ignored.
Episode i of an evaluation with seed s is therefore fixed by (s + i, policy, config) and by
the batch it was simulated in; ``batch_size`` fixes the chunking, so a run is reproducible for
its seed whatever the number of workers.

A policy is a callable ``policy(obs) -> actions``: observations (k, n) float32 of the episodes
still flying to actions (k, 2) in [-1, 1]. A *privileged* controller (attribute
``privileged = True``, e.g. a planner that knows the wind model) is called as
``policy(obs, flight)`` with a :class:`FlightView` of the same episodes.

Recorded trajectories hold one row per decision point k = 0 .. N (the start, then the state
after each decision): time (s), state (u m/s, theta rad, psi rad, x y z m, Earth frame), wind
(wind_x, wind_y m/s Earth frame, shear 1/s), target position (m), v_net (ground speed towards
the target, m/s), distance (m), harvest_rate (W) and the action chosen at that point as bank
(rad) and lift_coefficient (NaN on the final row).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np

from ds_sim.batch import SoaringBatch
from ds_sim.config import EnvConfig
from ds_sim.wind import WindParams

Policy = Callable[..., np.ndarray]
Progress = Callable[[str], None]
POINT_FIELDS = ("time", "u", "theta", "psi", "x", "y", "z", "wind_x", "wind_y", "shear", "target_x",
                "target_y", "v_net", "distance", "harvest_rate", "bank", "lift_coefficient")


@dataclass(frozen=True)
class FlightView:
    """What a privileged controller sees of the episodes it is asked about, arrays over them:
    ``state`` (6, k) [u, theta, psi, x, y, z] (SI, radians, Earth frame), ``time`` (k,) s,
    ``target`` and ``target_velocity`` (2, k) m and m/s (Earth frame), ``wind_params`` (the
    episodes' wind parameters) and the ``config`` flown."""

    state: np.ndarray
    time: np.ndarray
    target: np.ndarray
    target_velocity: np.ndarray
    wind_params: WindParams
    config: EnvConfig

    @classmethod
    def of(cls, batch: SoaringBatch, index: np.ndarray) -> "FlightView":
        tx, ty = batch.target()
        ep = batch.episodes
        return cls(ep.state[:, index].copy(), ep.time[index].copy(), np.stack([tx[index], ty[index]]),
                   ep.target_velocity[:, index].copy(), ep.wind_params.take(index), batch.config)


def query(policy: Policy, batch: SoaringBatch, index: np.ndarray) -> np.ndarray:
    """The policy's actions (k, 2) for the episodes ``index`` of ``batch``."""
    obs = batch.observe(index)
    if getattr(policy, "privileged", False):
        return policy(obs, FlightView.of(batch, index))
    return policy(obs)


@dataclass
class Episodes:
    """Per-episode summary, arrays of shape (n,): the mission drawn (angles in degrees) and how
    it ended. ``target_heading_deg`` is a moving target's heading from the start-to-target
    bearing; ``target_distance`` is the initial distance of the target from the origin (m)."""

    seed: np.ndarray
    psi_t_deg: np.ndarray
    w_ref: np.ndarray
    delta: np.ndarray
    z0: np.ndarray
    psi_w_deg: np.ndarray
    target_distance: np.ndarray
    target_speed: np.ndarray
    target_heading_deg: np.ndarray
    outcome: np.ndarray
    crash_reason: np.ndarray
    decisions: np.ndarray
    duration: np.ndarray
    final_distance: np.ndarray
    clipped_actions: np.ndarray

    def __len__(self) -> int:
        return int(self.seed.size)

    def is_(self, outcome: str) -> np.ndarray:
        """Mask of the episodes that ended in ``outcome``."""
        return self.outcome == outcome

    def subset(self, mask: np.ndarray) -> "Episodes":
        return Episodes(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    @staticmethod
    def concat(parts: list["Episodes"]) -> "Episodes":
        return Episodes(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Episodes)})

    def to_dict(self) -> dict[str, list]:
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}


@dataclass
class Trajectories:
    """Rows of all flights back to back (float32): flight i is rows offsets[i]:offsets[i+1]."""

    offsets: np.ndarray
    data: dict[str, np.ndarray]

    def flight(self, i: int) -> dict[str, np.ndarray]:
        """Arrays of flight i (see the module docstring for the fields)."""
        lo, hi = self.offsets[i], self.offsets[i + 1]
        return {k: v[lo:hi] for k, v in self.data.items()}

    @staticmethod
    def concat(parts: list["Trajectories"]) -> "Trajectories":
        offsets = [np.zeros(1, dtype=np.int64)]
        shift = 0
        for p in parts:
            offsets.append(p.offsets[1:] + shift)
            shift += int(p.offsets[-1])
        data = {k: np.concatenate([p.data[k] for p in parts]) for k in POINT_FIELDS}
        return Trajectories(np.concatenate(offsets), data)


@dataclass
class Evaluation:
    """Episodes of one evaluation, their trajectories if recorded, and the config flown."""

    config: EnvConfig
    episodes: Episodes
    trajectories: Trajectories | None = None
    wall_time: float = 0.0

    def flight(self, i: int) -> dict[str, np.ndarray]:
        if self.trajectories is None:
            raise ValueError("this evaluation did not record trajectories (record=True)")
        return self.trajectories.flight(i)

    @staticmethod
    def concat(parts: list["Evaluation"]) -> "Evaluation":
        trajectories = None
        if all(p.trajectories is not None for p in parts):
            trajectories = Trajectories.concat([p.trajectories for p in parts])  # type: ignore[misc]
        return Evaluation(parts[0].config, Episodes.concat([p.episodes for p in parts]), trajectories,
                          sum(p.wall_time for p in parts))


def _points(info: dict[str, Any], index: np.ndarray) -> dict[str, np.ndarray]:
    state, wind, target = info["state"], info["wind"], info["target"]
    source = {"time": info["time"], "wind_x": wind["x"], "wind_y": wind["y"], "shear": wind["shear"],
              "target_x": target["x"], "target_y": target["y"], "v_net": info["v_net"],
              "distance": info["distance"], "harvest_rate": info["harvest_rate"], **state}
    return {k: np.asarray(v)[index].astype(np.float32) for k, v in source.items()}


def run_batch(
    policy: Policy,
    config: EnvConfig,
    seeds: list[int],
    reset_options: dict[str, Any] | None = None,
    record: bool = False,
    progress: Progress | None = None,
    progress_every: int = 500,
    observer: Callable[[np.ndarray, dict[str, Any]], None] | None = None,
) -> Evaluation:
    """Fly ``len(seeds)`` episodes together, each once to its end (see the module docstring).

    ``reset_options`` (the env's reset options, e.g. ``{"target_distance": 800.0}``) are applied
    to every slot. Returns the episode summaries and, with ``record``, the trajectories.
    ``observer(index, result)``, if given, sees every decision's ``SoaringBatch.step`` result
    with the slots ``index`` that flew it (e.g. to collect reward terms).
    """
    start = time.perf_counter()
    n = len(seeds)
    batch = SoaringBatch(config, n)
    batch.seed(list(seeds))
    if reset_options:
        for i in range(n):
            batch.reset_slots(np.array([i]), reset_options)
    else:
        batch.reset_slots(np.arange(n))
    info = batch.describe()
    wp = info["wind_params"]
    bearing = wp["psi_w"] + info["psi_t"]
    vx, vy = batch.episodes.target_velocity
    heading = np.degrees(np.arctan2(vy, vx) - bearing)
    episodes = Episodes(
        seed=np.asarray(seeds, dtype=np.int64),
        psi_t_deg=np.degrees(info["psi_t"]),
        w_ref=wp["w_ref"].copy(), delta=wp["delta"].copy(), z0=wp["z0"].copy(),
        psi_w_deg=np.degrees(wp["psi_w"]),
        target_distance=np.hypot(*batch.episodes.target0),
        target_speed=np.hypot(vx, vy),
        target_heading_deg=np.where(np.hypot(vx, vy) > 0, (heading + 180.0) % 360.0 - 180.0, 0.0),
        outcome=np.full(n, "", dtype="<U7"),
        crash_reason=np.full(n, "", dtype="<U40"),
        decisions=np.zeros(n, dtype=np.int64),
        duration=np.zeros(n),
        final_distance=np.zeros(n),
        clipped_actions=np.zeros(n, dtype=np.int64),
    )
    rows: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    active = np.ones(n, dtype=bool)
    step = 0
    while active.any():
        index = np.flatnonzero(active)
        actions = np.zeros((n, 2))
        actions[index] = query(policy, batch, index)
        result = batch.step(actions)
        if observer is not None:
            observer(index, result)
        if record:
            point = _points(info, index)
            point["bank"] = batch.episodes.bank[index].astype(np.float32)
            point["lift_coefficient"] = batch.episodes.lift_coefficient[index].astype(np.float32)
            rows.append((index, point))
        info = result["info"]
        ended = result["terminated"] | result["truncated"]
        done = index[ended[index]]
        if done.size:
            episodes.outcome[done] = info["outcome"][done]
            episodes.crash_reason[done] = info["crash_reason"][done]
            episodes.decisions[done] = info["decision"][done]
            episodes.duration[done] = info["time"][done]
            episodes.final_distance[done] = info["distance"][done]
            episodes.clipped_actions[done] = info["clipped_actions"][done]
            if record:
                point = _points(info, done)
                point["bank"] = np.full(done.size, np.nan, np.float32)
                point["lift_coefficient"] = np.full(done.size, np.nan, np.float32)
                rows.append((done, point))
            active[done] = False
            batch.reset_slots(done)  # park finished slots on a valid mission; they are ignored
        step += 1
        if progress is not None and step % progress_every == 0:
            progress(f"  decision {step}: {int(active.sum())}/{n} episodes still flying")
    trajectories = _stack(rows, n) if record else None
    return Evaluation(config, episodes, trajectories, time.perf_counter() - start)


def _stack(rows: list[tuple[np.ndarray, dict[str, np.ndarray]]], n: int) -> Trajectories:
    owner = np.concatenate([r[0] for r in rows])
    order = np.argsort(owner, kind="stable")  # rows were appended in time order
    data = {k: np.concatenate([r[1][k] for r in rows])[order] for k in POINT_FIELDS}
    offsets = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=n))]).astype(np.int64)
    return Trajectories(offsets, data)


def evaluate(
    policy: Policy,
    config: EnvConfig,
    episodes: int,
    seed: int = 0,
    batch_size: int = 1000,
    reset_options: dict[str, Any] | None = None,
    record: bool = False,
    progress: Progress | None = None,
) -> Evaluation:
    """``episodes`` episodes with seeds ``seed .. seed + episodes - 1`` in chunks of
    ``batch_size`` (sequentially, in this process)."""
    parts = []
    for lo in range(0, episodes, batch_size):
        hi = min(lo + batch_size, episodes)
        parts.append(run_batch(policy, config, list(range(seed + lo, seed + hi)), reset_options, record, progress))
        if progress is not None and episodes > batch_size:
            progress(f"  {hi}/{episodes} episodes")
    return Evaluation.concat(parts)
