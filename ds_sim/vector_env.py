"""Native batched Gymnasium environment: all episodes advance in one numpy call.

``gymnasium.make_vec("DynamicSoaring-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns this class. Spaces, reward and episode rules are those of
:class:`ds_sim.env.DynamicSoaringEnv`. Autoreset mode SAME_STEP: when episode i ends, ``obs[i]``
is already the first observation of its next episode, ``info["final_obs"][i]`` is the last
observation of the one that ended and ``info["final_info"]`` holds that step's info (masks
``info["_final_obs"]`` and ``info["_final_info"]``; as in Gymnasium's own vector envs, entries of
slots that did not end are zero or empty); ``info`` itself describes the slots' current state,
so for a reset slot its new episode.

``reset(seed=s)`` seeds slot i with ``s + i``: slot i then flies exactly the episodes of
``DynamicSoaringEnv`` reset with seed ``s + i`` and stepped with the same actions.

Rendering: with ``render_mode`` "rgb_array", ``render()`` returns a tuple of frames (Gymnasium's
vector convention), one per recorded slot: the current episodes of slots 0 .. K-1,
``render_envs=K`` (4 by default, at most ``num_envs``). Gymnasium's vector ``RecordVideo`` tiles
them into one frame when K == ``num_envs``; "human" shows them tiled (:func:`ds_sim.render.tile`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ds_sim.batch import SoaringBatch
from ds_sim.config import EnvConfig, MovingTarget, ScenarioRanges, make_config
from ds_sim.env import action_space, observation_space
from ds_sim.render import RENDER_FPS, RENDER_MODES, FlightRenderer, check_render_mode, tile


class DynamicSoaringVectorEnv(VectorEnv):
    """B dynamic-soaring episodes in one batched simulator (see module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(self, num_envs: int = 1, config: EnvConfig | None = None, render_mode: str | None = None,
                 render_envs: int = 4, **overrides: Any) -> None:
        check_render_mode(render_mode)
        self.config = make_config(config, **overrides)
        self.num_envs = num_envs
        self.batch = SoaringBatch(self.config, num_envs)
        self.single_observation_space = observation_space(self.batch.spec)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.config.glider.t_decision}
        self.render_mode = render_mode
        self._renderer = (None if render_mode is None
                          else FlightRenderer(self.config, min(render_envs, num_envs)))
        self._started = False

    @property
    def observation_spec(self):
        return self.batch.spec

    def set_scenario(self, ranges: ScenarioRanges) -> None:
        """Curriculum hook: episodes that start from now on sample from ``ranges``."""
        self.batch.set_scenario(ranges)

    def set_training_aids(self, obs_noise: float, moving_target: MovingTarget | None) -> None:
        """Training hook: observation noise (std on the normalised observation) from the next
        step on, and the moving-target share of the episodes that start from now on."""
        self.batch.set_training_aids(obs_noise, moving_target)

    def set_psi_t_range(self, low_deg: float, high_deg: float) -> None:
        """Curriculum hook: target directions of new episodes ~ U[low, high] deg."""
        self.set_scenario(replace(self.batch.ranges, psi_t_range_deg=(float(low_deg), float(high_deg))))

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode in every slot. ``options`` may hold ``{"env": i, ...}`` to pin
        slot i's mission with the single env's reset options; other slots are sampled."""
        super().reset(seed=seed)
        if seed is not None or not self._started:
            if isinstance(seed, (list, tuple)):
                seeds = list(seed)
            else:
                seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
            self.batch.seed(seeds)
        pinned = dict(options or {})
        slot = pinned.pop("env", None)
        everything = np.arange(self.num_envs)
        if pinned:
            if slot is None:
                raise ValueError("vector reset options must name the slot they pin: options={'env': i, ...}")
            others = everything[everything != slot]
            if others.size:
                self.batch.reset_slots(others)
            self.batch.reset_slots(np.array([slot]), pinned)
        else:
            self.batch.reset_slots(everything)
        self._started = True
        if self._renderer is not None:
            self._renderer.restart(self.batch)
            if self.render_mode == "human":
                self.render()
        return self.batch.observe(), self.batch.describe()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly where the env stands (between steps): the
        batch's episode arrays, generators and scenario ranges, as plain data."""
        if not self._started:
            raise RuntimeError("call reset() before state_dict(): there is nothing to save yet")
        return {"num_envs": self.num_envs, "config": self.config.to_dict(), "batch": self.batch.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`; the env must be built with the same config and size
        (the next ``step`` then gives exactly what it would have given)."""
        if state["num_envs"] != self.num_envs or state["config"] != self.config.to_dict():
            raise ValueError("the saved env state belongs to an env of another config or size")
        self.batch.load_state_dict(state["batch"])
        self._started = True
        if self._renderer is not None:
            self._renderer.restart(self.batch)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        result = self.batch.step(actions)
        obs = self.batch.observe()
        terminated, truncated = result["terminated"], result["truncated"]
        info = result["info"]
        done = np.flatnonzero(terminated | truncated)
        if done.size:
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[done] = True
            final_info = _gather_tree(info, done, self.num_envs)
            final_obs = np.zeros_like(obs)
            final_obs[done] = obs[done]
            self.batch.reset_slots(done)
            obs[done] = self.batch.observe(done)
            _overwrite(info, self.batch.describe(done), done)
            info["outcome"][done] = ""
            info["crash_reason"][done] = ""
            info["action_clipped"][done] = False
            info["is_success"][done] = False
            info["final_obs"], info["_final_obs"] = final_obs, mask
            info["final_info"], info["_final_info"] = final_info, mask
        if self._renderer is not None:
            self._renderer.record(self.batch, done)
            if self.render_mode == "human":
                self.render()
        return obs, result["reward"], terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """"rgb_array": one (H, W, 3) uint8 frame per recorded slot (see module docstring);
        "human": the frames tiled in one window, returns None; no render mode: None."""
        if self._renderer is None:
            gym.logger.warn("render() called without a render mode: make the env with render_mode='rgb_array'")
            return None
        if not self._started:
            raise RuntimeError("call reset() before render(): there is no flight to draw yet")
        frames = self._renderer.frames()
        if self.render_mode == "human":
            self._renderer.show(tile(frames))
            return None
        return frames

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()


def _gather_tree(tree: dict[str, Any], index: np.ndarray, size: int) -> dict[str, Any]:
    """The entries of ``tree`` at ``index`` in fresh zero-filled arrays of length ``size``
    (copying only the ended slots: full copies of every info array cost more than the physics)."""
    gathered = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            gathered[key] = _gather_tree(value, index, size)
        else:
            gathered[key] = np.zeros(size, dtype=value.dtype)
            gathered[key][index] = value[index]
    return gathered


def _overwrite(tree: dict[str, Any], sub: dict[str, Any], index: np.ndarray) -> None:
    for key, value in sub.items():
        if isinstance(value, dict):
            _overwrite(tree[key], value, index)
        else:
            tree[key][index] = value
