"""The batched episode engine behind both Gymnasium environments.

One :class:`SoaringBatch` holds B independent episodes as plain arrays and advances all of them
one decision (k = 4 physics steps, the action held) per call. Each episode has its own random
generator, so episode i of a batch seeded with s is the episode a single environment seeded
with s + i would fly.

Episode end, checked after every physics step (the state then stays where it ended):
success when the bird is within 2 l_c of the target (horizontal distance), crash when z < z_min
or the state leaves the model's validity (u <= u_min, |theta| >= theta_limit, non-finite),
timeout after N decisions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ds_sim.config import EnvConfig, ScenarioRanges
from ds_sim.dynamics import (
    STATE_NAMES,
    AeroControls,
    Kinematics,
    energy,
    euler_step,
    harvest_rate,
    load_factor,
)
from ds_sim.kernel import advance_logistic
from ds_sim.observations import build_observation, observation_spec
from ds_sim.outcomes import (
    AIRSPEED,
    ALTITUDE,
    CRASH,
    CRASH_REASONS,
    NONFINITE,
    OUTCOMES,
    RUNNING,
    STEEP,
    SUCCESS,
    TIMEOUT,
)
from ds_sim.rewards import RewardFunction, RewardTerms
from ds_sim.scenario import DRAWS_PER_RESET, Scenario, apply_options, sample_scenarios, validate_options
from ds_sim.wind import LogisticShear, WindParams, make_wind_field


class SoaringBatch:
    """B glider episodes advanced together; see the module docstring for the episode rules."""

    def __init__(self, config: EnvConfig, num_envs: int, compiled: bool | None = None) -> None:
        """``compiled``: integrate with the numba kernel of :mod:`ds_sim.kernel` (only for the
        logistic layer; None, the default, uses it there) or with the numpy path."""
        config.validate()
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.config = config
        self.num_envs = n = num_envs
        self.glider = config.glider
        self.spec = observation_spec(config)
        self.wind_field = make_wind_field(config)
        kernel_fits = isinstance(self.wind_field, LogisticShear)
        if compiled and not kernel_fits:
            raise ValueError(f"the compiled kernel integrates the logistic layer only, not wind={config.wind!r}")
        self.compiled = kernel_fits if compiled is None else compiled
        self.reward_fn = RewardFunction(config)
        self.ranges: ScenarioRanges = config.scenario
        self.bank_limit = math.radians(self.glider.bank_limit_deg)
        self.cl_half_span = 0.5 * (self.glider.cl_max - self.glider.cl_min)
        self._radius2 = config.target_radius**2
        self._moving = config.moving_target is not None  # also set by a target_velocity reset option
        self._theta_limit = math.radians(config.theta_limit_deg)
        self.rngs = [np.random.default_rng() for _ in range(n)]
        self.state = np.zeros((6, n))
        self.wind_params = WindParams(np.zeros(n), np.ones(n), np.zeros(n), np.zeros(n))
        self.psi_t = np.zeros(n)
        self.target0 = np.zeros((2, n))
        self.target_velocity = np.zeros((2, n))
        self.time = np.zeros(n)
        self.decisions = np.zeros(n, dtype=np.int64)
        self.bank = np.zeros(n)
        self.lift_coefficient = np.zeros(n)
        self.episode = np.full(n, -1, dtype=np.int64)
        self.clipped_actions = np.zeros(n, dtype=np.int64)
        self.oversampled = np.zeros(n, dtype=bool)
        self.last_clipped = np.zeros(n, dtype=bool)
        self.wind = self.wind_field.sample(self.wind_params, *self.state[3:])
        self.kin = Kinematics.of(self.state, self.wind)

    # ------------------------------------------------------------------ set-up
    def seed(self, seeds: list[int | None]) -> None:
        """Give episode slot i the generator of seed ``seeds[i]`` (None: fresh entropy)."""
        self.use_generators([np.random.default_rng(s) for s in seeds])

    def use_generators(self, rngs: list[np.random.Generator]) -> None:
        """Give slot i the generator ``rngs[i]`` and restart the episode count."""
        self.rngs = list(rngs)
        self.episode[:] = -1

    def set_scenario(self, ranges: ScenarioRanges) -> None:
        """Curriculum hook: missions sampled from now on use ``ranges``."""
        ranges.validate()
        self.ranges = ranges

    def reset_slots(self, index: np.ndarray, options: dict[str, Any] | None = None) -> None:
        """Start new episodes in the slots ``index`` (options pin values, one slot only)."""
        index = np.asarray(index, dtype=np.int64)
        clean = validate_options(options)
        if clean and index.size != 1:
            raise ValueError("reset options pin one episode: give them to one slot at a time")
        draws = np.stack([self.rngs[i].random(DRAWS_PER_RESET) for i in index])
        scenario = sample_scenarios(self.config, draws, self.ranges)
        if clean:
            scenario = apply_options(self.config, scenario, draws, clean)
        self._install(index, scenario)

    def _install(self, index: np.ndarray, sc: Scenario) -> None:
        self.state[:, index] = sc.state
        self.wind_params.assign(index, sc.wind)
        self.psi_t[index] = sc.psi_t
        self.target0[0, index], self.target0[1, index] = sc.target_x, sc.target_y
        self.target_velocity[0, index], self.target_velocity[1, index] = sc.target_vx, sc.target_vy
        self._moving = self._moving or bool(np.any(sc.target_vx) or np.any(sc.target_vy))
        self.time[index] = 0.0
        self.decisions[index] = 0
        self.bank[index] = sc.bank
        self.lift_coefficient[index] = sc.lift_coefficient
        self.episode[index] += 1
        self.clipped_actions[index] = 0
        self.oversampled[index] = sc.oversampled
        fresh = self.wind_field.sample(sc.wind, sc.state[3], sc.state[4], sc.state[5])
        self.wind.assign(index, fresh)
        self.kin.assign(index, Kinematics.of(sc.state, fresh))

    # ------------------------------------------------------------------ queries
    def target(self, time: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Target position (m, Earth frame) at each episode's time (moving targets move)."""
        if not self._moving:
            return self.target0[0], self.target0[1]
        t = self.time if time is None else time
        return self.target0[0] + self.target_velocity[0] * t, self.target0[1] + self.target_velocity[1] * t

    def distance_to_target(self, state: np.ndarray, time: np.ndarray) -> np.ndarray:
        tx, ty = self.target(time)
        dx, dy = tx - state[3], ty - state[4]
        return np.sqrt(dx * dx + dy * dy)

    def observe(self, index: np.ndarray | None = None) -> np.ndarray:
        """Observations (B, size) float32 of the current state; with ``index``, of those slots."""
        sel = slice(None) if index is None else index
        state = self.state[:, sel]
        wind = self.wind if index is None else self.wind.take(index)
        kin = self.kin if index is None else self.kin.take(index)
        tx, ty = self.target()
        noise = None
        if self.config.obs_noise > 0:
            slots = range(self.num_envs) if index is None else index
            noise = self.config.obs_noise * np.stack([self.rngs[i].standard_normal(self.spec.size) for i in slots])
        obs = build_observation(self.spec, state, wind, tx[sel], ty[sel], noise, kin)
        np.copyto(obs, 0.0, where=np.isnan(obs))  # infinities were clipped to +-clip already
        return obs

    def describe(self, index: np.ndarray | None = None) -> dict[str, Any]:
        """Info entries of the current state (arrays over the slots)."""
        sel = slice(None) if index is None else index
        state = self.state[:, sel]
        wind = self.wind if index is None else self.wind.take(index)
        kin = self.kin if index is None else self.kin.take(index)
        tx, ty = self.target()
        dx, dy = tx[sel] - state[3], ty[sel] - state[4]
        distance = np.sqrt(dx * dx + dy * dy)
        cl = self.lift_coefficient[sel]
        return {
            "state": {name: state[i].copy() for i, name in enumerate(STATE_NAMES)},
            "wind": {"x": wind.wx.copy(), "y": wind.wy.copy(), "shear": wind.shear},
            "bank": self.bank[sel].copy(),
            "lift_coefficient": cl.copy(),
            "load_factor": load_factor(state, cl, self.glider),
            "energy": energy(state, self.glider),
            "harvest_rate": harvest_rate(kin, self.glider),
            "v_net": (kin.vx * dx + kin.vy * dy) / np.maximum(distance, 1e-9),
            "distance": distance,
            "target": {"x": tx[sel].copy(), "y": ty[sel].copy()},
            "time": self.time[sel].copy(),
            "decision": self.decisions[sel].copy(),
            "episode": self.episode[sel].copy(),
            "psi_t": self.psi_t[sel].copy(),
            "oversampled": self.oversampled[sel].copy(),
            "wind_params": {
                "w_ref": self.wind_params.w_ref[sel].copy(),
                "delta": self.wind_params.delta[sel].copy(),
                "z0": self.wind_params.z0[sel].copy(),
                "psi_w": self.wind_params.psi_w[sel].copy(),
            },
        }

    # ------------------------------------------------------------------ stepping
    def check_actions(self, action: np.ndarray) -> np.ndarray:
        """Validate a (B, 2) action batch: non-finite raises, out-of-range is clipped and counted."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {action.shape}")
        if not np.isfinite(action).all():
            i = int(np.flatnonzero(~np.isfinite(action).all(axis=1))[0])
            raise ValueError(
                f"non-finite action {action[i].tolist()} for env {i}, episode {int(self.episode[i])} "
                f"(decision {int(self.decisions[i])}); actions must be finite numbers in [-1, 1]"
            )
        if (np.abs(action) > 1.0).any():
            outside = (np.abs(action) > 1.0).any(axis=1)
            self.clipped_actions += outside
            action = np.clip(action, -1.0, 1.0)
        else:
            outside = np.zeros(self.num_envs, dtype=bool)
        self.last_clipped = outside
        return action

    def set_controls(self, action: np.ndarray) -> None:
        """Validate a (B, 2) action batch and hold its bank angle and lift coefficient
        (phi = 80 deg a[0], C_L = -0.2 + 0.85 (a[1] + 1))."""
        action = self.check_actions(action)
        g = self.glider
        self.set_physical_controls(self.bank_limit * action[:, 0], g.cl_min + self.cl_half_span * (action[:, 1] + 1.0))

    def set_physical_controls(self, bank: np.ndarray, lift_coefficient: np.ndarray) -> None:
        """Hold bank angle phi (rad) and lift coefficient C_L, arrays of shape (B,), for the next
        decision (what a step-level driver such as the ROS simulator node sends). Values are
        saturated at the glider's limits; non-finite values raise ``ValueError``."""
        g = self.glider
        bank = np.asarray(bank, dtype=np.float64).reshape(self.num_envs)
        lift_coefficient = np.asarray(lift_coefficient, dtype=np.float64).reshape(self.num_envs)
        if not (np.isfinite(bank).all() and np.isfinite(lift_coefficient).all()):
            raise ValueError(f"non-finite controls: bank {bank.tolist()}, C_L {lift_coefficient.tolist()}")
        self.bank = np.clip(bank, -self.bank_limit, self.bank_limit)
        self.lift_coefficient = np.clip(lift_coefficient, g.cl_min, g.cl_max)
        self._controls = AeroControls.from_controls(self.bank, self.lift_coefficient, g)

    def begin_decision(self) -> None:
        """Remember where the decision starts (for Delta e, Delta d) and clear the end flags."""
        self._energy0 = energy(self.state, self.glider)
        self._distance0 = self.distance_to_target(self.state, self.time)
        self._code = np.zeros(self.num_envs, dtype=np.int8)
        self._reason = np.zeros(self.num_envs, dtype=np.int8)
        if self.compiled:  # the kernel carries the trigonometry from step to step (ds_sim.kernel)
            k = self.kin
            self._trig = np.stack([k.cos_theta, k.sin_theta, k.cos_psi, k.sin_psi])

    def physics_step(self) -> np.ndarray:
        """One explicit Euler step of t_sim with the held controls for every running episode;
        episodes that ended earlier in this decision stay where they ended. Returns the mask of
        episodes that ended at this step."""
        running = self._code == RUNNING
        if self.compiled:
            self._advance_compiled(1)
        else:
            self._advance_numpy(running)
        return running & (self._code != RUNNING)

    def _advance_compiled(self, steps: int) -> None:
        self.run_kernel(steps)
        self.wind = self.wind_field.sample(self.wind_params, self.state[3], self.state[4], self.state[5])
        self.kin = Kinematics.of(self.state, self.wind)

    def run_kernel(self, steps: int) -> None:
        """``steps`` physics steps of the compiled kernel on the batch's arrays, in place (state,
        time, end codes, carried trigonometry); wind and kinematics are not brought up to date."""
        g, c, wind = self.glider, self._controls, self.wind_params
        advance_logistic(self.state, self.time, self._code, self._reason, self._trig,
                         c.lift_vertical, c.lift_side, c.drag,
                         wind.w_ref, wind.delta, wind.z0, wind.cos_psi_w, wind.sin_psi_w,
                         self.target0, self.target_velocity, g.gravity, g.t_sim, steps,
                         self.config.z_min, self.config.u_min, self._theta_limit, self._radius2)

    def _advance_numpy(self, running: np.ndarray) -> None:
        g = self.glider
        ended = ~running
        with np.errstate(all="ignore"):
            new_state = euler_step(self.state, self._controls, self.wind_field, self.wind_params,
                                   g.gravity, g.t_sim, self.wind, self.kin)
            new_state[:, ended] = self.state[:, ended]
            self.time = np.add(self.time, g.t_sim, out=self.time.copy(), where=running)
            self.state = new_state
            self.wind = self.wind_field.sample(self.wind_params, new_state[3], new_state[4], new_state[5])
            self.kin = Kinematics.of(new_state, self.wind)
            success, low, slow, steep = self.end_conditions()
        hit = running & (success | low | slow | steep)
        if hit.any():
            self._code[hit & success] = SUCCESS
            crashed = hit & ~success
            self._code[crashed] = CRASH
            self._reason[crashed & steep] = STEEP
            self._reason[crashed & slow] = AIRSPEED
            self._reason[crashed & low] = ALTITUDE

    def end_conditions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Masks (success, below z_min, airspeed <= u_min, |theta| >= limit) of the current state;
        NaN counts as a crash."""
        state = self.state
        tx, ty = self.target()
        dx, dy = tx - state[3], ty - state[4]
        success = dx * dx + dy * dy <= self._radius2
        low = ~(state[5] >= self.config.z_min)
        slow = ~(state[0] > self.config.u_min)
        steep = ~(np.abs(state[1]) < self._theta_limit)
        return success, low, slow, steep

    def finish_decision(self) -> dict[str, Any]:
        """Close the decision: timeouts, rewards and info. Returns ``reward``, ``terminated``,
        ``truncated`` and ``info`` (outcome names and crash reasons included)."""
        code, reason = self._code, self._reason
        if not np.isfinite(self.state).all():
            nonfinite = ~np.isfinite(self.state).all(axis=0)
            code[nonfinite] = CRASH
            reason[nonfinite] = NONFINITE
        self.decisions += 1
        timeout = (code == RUNNING) & (self.decisions >= self.config.max_decisions)
        code[timeout] = TIMEOUT
        info = self.describe()
        terms = RewardTerms(
            harvest_rate=info["harvest_rate"],
            v_net=info["v_net"],
            airspeed=self.state[0],
            energy_change=info["energy"] - self._energy0,
            progress=self._distance0 - info["distance"],
            load_factor=info["load_factor"],
        )
        with np.errstate(all="ignore"):
            reward = self.reward_fn.step(terms, code == SUCCESS, code == CRASH, timeout)
        reward = np.nan_to_num(reward, nan=self.config.weights.crash)
        info["action_clipped"] = self.last_clipped
        info["clipped_actions"] = self.clipped_actions.copy()
        info["outcome"] = _names(OUTCOMES, code)
        info["crash_reason"] = _names(CRASH_REASONS, reason)
        return {
            "reward": reward,
            "terminated": (code == SUCCESS) | (code == CRASH),
            "truncated": timeout,
            "info": info,
        }

    def step(self, action: np.ndarray) -> dict[str, Any]:
        """Advance every episode one decision: hold the action for k physics steps."""
        self.set_controls(action)
        self.begin_decision()
        if self.compiled:
            self._advance_compiled(self.glider.steps_per_decision)
        else:
            for _ in range(self.glider.steps_per_decision):
                self._advance_numpy(self._code == RUNNING)
        return self.finish_decision()



def _names(names: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """``names[codes]``, building strings only where the code is non-zero (most episodes run on,
    and indexing a string table for all of them costs more than a physics step)."""
    out = np.zeros(codes.shape, dtype=names.dtype)
    ended = np.flatnonzero(codes)
    out[ended] = names[codes[ended]]
    return out
