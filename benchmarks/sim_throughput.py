"""Simulator throughput: decision steps per second on one core.

    OMP_NUM_THREADS=1 python benchmarks/sim_throughput.py [--seconds 3]

Measures the native batched env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
at N = 1, 64, 1024, 8192 with a fixed gentle action (episodes end and auto-reset as in training),
the single env (one 2000-decision episode), and the cost of the arithmetic alone: the
trigonometric and elementwise numpy calls one physics step needs, timed in isolation at N = 8192.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ds_sim  # noqa: F401  (registers the env)
from ds_sim.batch import SoaringBatch
from ds_sim.config import make_config
from ds_sim.dynamics import AeroControls, Kinematics, state_derivative


def gentle_actions(n: int) -> np.ndarray:
    actions = np.zeros((n, 2))
    actions[:, 1] = 0.3
    return actions


def vector_rate(n: int, seconds: float) -> float:
    env = gym.make_vec("DynamicSoaring-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    actions = gentle_actions(n)
    for _ in range(5):
        env.step(actions)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(actions)
        steps += 1
    return n * steps / (time.perf_counter() - start)


def single_episode_seconds() -> tuple[float, int]:
    env = gym.make("DynamicSoaring-v0", max_decisions=2000)
    env.reset(seed=0, options={"state": {"z": 3000.0}, "target": {"x": 1e6, "y": 0.0}, "w_ref": 0.0})
    action = np.array([0.0, 0.55], dtype=np.float32)
    start, steps = time.perf_counter(), 0
    while True:
        _, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if terminated or truncated:
            return time.perf_counter() - start, steps


def arithmetic_floor(n: int = 8192, repeats: int = 200) -> dict[str, float]:
    """Seconds per decision (k physics steps) for B = n spent in the unavoidable numpy work."""
    cfg = make_config()
    batch = SoaringBatch(cfg, n)
    batch.seed(list(range(n)))
    batch.reset_slots(np.arange(n))
    controls = AeroControls.from_controls(np.zeros(n), np.full(n, 0.9), cfg.glider)
    state, wind = batch.state, batch.wind
    k = cfg.glider.steps_per_decision

    def timed(fn) -> float:
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        return k * (time.perf_counter() - start) / repeats

    trig = timed(lambda: (np.cos(state[1]), np.sin(state[1]), np.cos(state[2]), np.sin(state[2])))
    wind_eval = timed(lambda: batch.wind_field.sample(batch.wind_params, state[3], state[4], state[5]))
    kinematics = timed(lambda: Kinematics.of(state, wind))
    derivative = timed(lambda: state + cfg.glider.t_sim * state_derivative(state, controls, wind, 9.81))
    return {"trig (4 per step)": trig, "wind sample": wind_eval, "kinematics (incl. trig)": kinematics,
            "derivative + Euler update (incl. kinematics)": derivative}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=3.0, help="measuring time per batch size")
    args = parser.parse_args()
    print("batched env (decision steps/s, physics steps/s = 4x):")
    for n in (1, 64, 1024, 8192):
        rate = vector_rate(n, args.seconds)
        print(f"  N = {n:5d}: {rate / 1e6:8.3f} M decision steps/s  ({4 * rate / 1e6:7.2f} M physics steps/s)")
    seconds, steps = single_episode_seconds()
    print(f"single env: one {steps}-decision episode in {seconds:.3f} s ({steps / seconds:.0f} decision steps/s)")
    floor = arithmetic_floor()
    print("arithmetic floor at N = 8192, seconds per decision (4 physics steps):")
    for name, value in floor.items():
        print(f"  {name:45s} {value * 1e3:7.3f} ms  -> at most {8192 / value / 1e6:6.2f} M decision steps/s")


if __name__ == "__main__":
    main()
