"""``DynamicSoaring-v0``: reach a target 512 m away by dynamic soaring in a shear layer.

A 3-DOF point-mass albatross (m = 8.5 kg, S = 0.65 m^2, C_D = 0.033 + 0.019 C_L^2) glides in a
logistic wind shear layer w(z) = w_ref / (1 + exp(-(z - z0)/delta)). Every decision the policy
sets bank angle and lift coefficient, held for k = 4 explicit-Euler steps of t_sim = t_c/100
(~14.75 ms): one decision = ~59 ms.

Action space: ``Box(-1, 1, (2,), float32)``; phi = 80 deg * a[0], C_L = -0.2 + 0.85 (a[1] + 1).
Out-of-range actions are clipped (counted in ``info["clipped_actions"]``); NaN or inf raise
``ValueError``.

Observation space: ``Box(-10, 10, (n,), float32)``, the set named by ``observation_set``
(paper Table 1; E1 by default: dx_e, dy_e, z, u_x_e, u_z, w_x_e, w_y_e, sigma), each divided by
its scale (``env.observation_spec``) and clipped; see :mod:`ds_sim.observations` for frames.

Reward: Rwd.1 by default, xi_edot edot/(e_norm sigma_norm) + xi_v v_net/u, minus the load-factor
penalty above n = 3; +20 on success, -20 on a crash, -15 on timeout, replacing the step reward
(:mod:`ds_sim.rewards`).

Start: w_ref ~ U[6, 20] m/s, delta ~ U[0.55, 1.17] m, z0 ~ U[3, 6] delta, psi_t ~ U[0, 180] deg,
start uniform in a disc of radius 2 l_c, u0 = max(v_c, w_ref) U[0.9, 1.1], theta0 ~ U[-10, 10] deg,
psi0 = psi_w + 90 +- 30 deg, z ~ U[z0, z0 + 2 delta] (:mod:`ds_sim.scenario`). ``reset`` options
pin any of these (``psi_t_deg``, ``w_ref``, ``delta``, ``z0``, ``psi_w_deg``, ``target_distance``,
``state``, ``target``, ``target_velocity``).

End: terminated on success (within 2 l_c of the target) or crash (z < z_min = 0.5 m, or
u <= 1 m/s, |theta| >= 85 deg, non-finite state; ``info["crash_reason"]`` says which);
truncated after N = 2000 decisions (``info["outcome"] == "timeout"``).

Info (every step; units SI, radians, Earth frame): ``state`` {u, theta, psi, x, y, z}, ``wind``
{x, y, shear}, ``bank``, ``lift_coefficient``, ``load_factor``, ``energy`` (J), ``harvest_rate``
(W), ``v_net`` (m/s towards the target), ``distance`` (m), ``target`` {x, y}, ``time`` (s),
``decision``, ``episode_index`` (episodes started in this env since seeding, from 0), ``psi_t``,
``oversampled``, ``wind_params`` {w_ref, delta, z0, psi_w}, ``action_clipped``,
``clipped_actions``, ``outcome`` ("" while running, "success", "crash", "timeout"),
``crash_reason`` and ``is_success`` (True on the step that reaches the target: what Stable
Baselines3's Monitor and logger read as the success rate). The keys Gymnasium's wrappers and SB3
add (``episode`` {r, l, t}, ``TimeLimit.truncated``, ``terminal_observation``) are left to them.

Rendering (``render_mode``, as Gymnasium's classic-control envs): "rgb_array" gives the flight so
far as an (H, W, 3) uint8 frame, "human" shows it in a matplotlib window at ``render_fps`` (one
frame per decision); see :mod:`ds_sim.render`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ds_sim.batch import SoaringBatch
from ds_sim.config import EnvConfig, ScenarioRanges, make_config
from ds_sim.observations import ObservationSpec
from ds_sim.render import RENDER_FPS, RENDER_MODES, FlightRenderer, check_render_mode


def observation_space(spec: ObservationSpec) -> spaces.Box:
    return spaces.Box(-spec.clip, spec.clip, (spec.size,), np.float32)


def action_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, (2,), np.float32)


def _scalar_tree(tree: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out[key] = _scalar_tree(value)
        else:
            out[key] = value[0].item()
    return out


class DynamicSoaringEnv(gym.Env):
    """One dynamic-soaring episode at a time (see the module docstring for the full spec)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any) -> None:
        check_render_mode(render_mode)
        self.config = make_config(config, **overrides)
        self.batch = SoaringBatch(self.config, 1)
        self.observation_space = observation_space(self.batch.spec)
        self.action_space = action_space()
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.config.glider.t_decision}
        self.render_mode = render_mode
        self._renderer = None if render_mode is None else FlightRenderer(self.config, 1)
        self._needs_reset = True

    @property
    def observation_spec(self) -> ObservationSpec:
        return self.batch.spec

    def set_scenario(self, ranges: ScenarioRanges) -> None:
        """Curriculum hook: episodes that start from now on sample from ``ranges``."""
        self.batch.set_scenario(ranges)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None or self.batch.rngs[0] is not self.np_random:
            self.batch.use_generators([self.np_random])
        self.batch.reset_slots(np.array([0]), options)
        self._needs_reset = False
        if self._renderer is not None:
            self._renderer.restart(self.batch)
            if self.render_mode == "human":
                self.render()
        return self.batch.observe()[0], _scalar_tree(self.batch.describe())

    def step(self, action: np.ndarray):
        if self._needs_reset:
            raise RuntimeError("the episode has ended (or never started): call reset() first")
        result = self.batch.step(np.asarray(action, dtype=np.float64).reshape(1, -1))
        obs = self.batch.observe()[0]
        terminated = bool(result["terminated"][0])
        truncated = bool(result["truncated"][0])
        self._needs_reset = terminated or truncated
        if self._renderer is not None:
            self._renderer.record(self.batch)
            if self.render_mode == "human":
                self.render()
        return obs, float(result["reward"][0]), terminated, truncated, _scalar_tree(result["info"])

    def render(self) -> np.ndarray | None:
        """The flight so far as an (H, W, 3) uint8 frame ("rgb_array"), or shown in the window
        ("human", returns None); with no render mode, None and a warning as in Gymnasium."""
        if self._renderer is None:
            gym.logger.warn("render() called without a render mode: make the env with render_mode='rgb_array'")
            return None
        if self._needs_reset and not self._renderer.traces:
            raise RuntimeError("call reset() before render(): there is no flight to draw yet")
        (frame,) = self._renderer.frames()
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        super().close()

