"""Simulator throughput: decision steps per second on one core.

    OMP_NUM_THREADS=1 python benchmarks/sim_throughput.py [--seconds 3] [--sections]

Measures the native batched env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
at N = 1, 64, 1024, 8192, each in a fresh process (after smaller batches in the same process the
N = 8192 figure drops by up to 20 %: the allocator's state, not the simulator), with a fixed gentle action (episodes end and auto-reset as in training),
the single env (one 2000-decision episode), the engine (``SoaringBatch.step`` + observations +
resets, no Gymnasium bookkeeping) with the compiled kernel and with the numpy path, and the cost of
the arithmetic alone at N = 8192: the compiled kernel's k physics steps, and the trigonometric
and elementwise numpy calls of the numpy path, each timed in isolation.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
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


def engine_rate(n: int, seconds: float, compiled: bool) -> float:
    batch = SoaringBatch(make_config(), n, compiled=compiled)
    batch.seed(list(range(n)))
    batch.reset_slots(np.arange(n))
    actions = gentle_actions(n)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        result = batch.step(actions)
        batch.observe()
        done = np.flatnonzero(result["terminated"] | result["truncated"])
        if done.size:
            batch.reset_slots(done)
            batch.observe(done)
        steps += 1
    return n * steps / (time.perf_counter() - start)


def sections(n: int, seconds: float) -> tuple[float, dict[str, float]]:
    """Seconds per decision step of the vector env at B = n, and of the engine's parts in it."""
    env = gym.make_vec("DynamicSoaring-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    batch, spent = env.unwrapped.batch, {}
    for name in ("_advance_compiled", "finish_decision", "describe", "reset_slots", "observe", "set_controls",
                 "begin_decision"):
        def timed(*args, _f=getattr(batch, name), _name=name, **kwargs):
            start = time.perf_counter()
            out = _f(*args, **kwargs)
            spent[_name] = spent.get(_name, 0.0) + time.perf_counter() - start
            return out
        setattr(batch, name, timed)
    actions = gentle_actions(n)
    for _ in range(20):
        env.step(actions)
    spent.clear()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(actions)
        steps += 1
    return (time.perf_counter() - start) / steps, {k: v / steps for k, v in spent.items()}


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
    state, wind = batch.episodes.state, batch.wind
    k = cfg.glider.steps_per_decision

    def timed(fn) -> float:
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        return (time.perf_counter() - start) / repeats

    batch.set_physical_controls(np.zeros(n), np.full(n, 0.9))
    batch.begin_decision()
    start_state, start_time, start_trig = batch.episodes.state.copy(), batch.episodes.time.copy(), batch._trig.copy()

    def compiled_decision() -> None:  # the kernel alone, from the same start every time
        batch.episodes.state[:], batch.episodes.time[:], batch._trig[:], batch._code[:] = start_state, start_time, start_trig, 0
        batch.run_kernel(k)

    kernel = timed(compiled_decision)
    trig = k * timed(lambda: (np.cos(state[1]), np.sin(state[1]), np.cos(state[2]), np.sin(state[2])))
    wind_eval = k * timed(lambda: batch.wind_field.sample(batch.episodes.wind_params, state[3], state[4], state[5]))
    kinematics = k * timed(lambda: Kinematics.of(state, wind))
    derivative = k * timed(lambda: state + cfg.glider.t_sim * state_derivative(state, controls, wind, 9.81))
    return {"compiled kernel: k Euler steps + end checks": kernel,
            "numpy: trig (4 per step)": trig, "numpy: wind sample": wind_eval,
            "numpy: kinematics (incl. trig)": kinematics,
            "numpy: derivative + Euler update (incl. kinematics)": derivative}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=3.0, help="measuring time per batch size")
    parser.add_argument("--one-size", type=int, default=0, help=argparse.SUPPRESS)  # the per-N child process
    parser.add_argument("--sections", action="store_true", help="where the time goes at N = 8192, and stop")
    args = parser.parse_args()
    if args.sections:
        total, parts = sections(8192, args.seconds)
        print(f"N = 8192: {total * 1e3:.2f} ms per decision step ({8192 / total / 1e6:.2f} M decision steps/s); "
              "of which (describe inside finish_decision):")
        for name, value in sorted(parts.items(), key=lambda item: -item[1]):
            print(f"  {name:20s} {value * 1e3:6.3f} ms")
        return
    if args.one_size:
        print(vector_rate(args.one_size, args.seconds))
        return
    print("batched env, each N in a fresh process (decision steps/s, physics steps/s = 4x):")
    for n in (1, 64, 1024, 8192):
        rate = float(subprocess.run([sys.executable, __file__, "--seconds", str(args.seconds), "--one-size", str(n)],
                                    check=True, capture_output=True, text=True).stdout.split()[-1])
        print(f"  N = {n:5d}: {rate / 1e6:8.3f} M decision steps/s  ({4 * rate / 1e6:7.2f} M physics steps/s)")
    for compiled in (True, False):
        rate = engine_rate(8192, args.seconds, compiled)
        print(f"engine, {'compiled kernel' if compiled else 'numpy path     '}, N = 8192: {rate / 1e6:8.3f} M decision steps/s")
    seconds, steps = single_episode_seconds()
    print(f"single env: one {steps}-decision episode in {seconds:.3f} s ({steps / seconds:.0f} decision steps/s)")
    floor = arithmetic_floor()
    print("arithmetic floor at N = 8192, seconds per decision (4 physics steps):")
    for name, value in floor.items():
        print(f"  {name:45s} {value * 1e3:7.3f} ms  -> at most {8192 / value / 1e6:6.2f} M decision steps/s")


if __name__ == "__main__":
    main()
