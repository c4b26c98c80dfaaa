"""What rendering costs: step time with ``render_mode=None`` and ``"rgb_array"``, and one frame.

    OMP_NUM_THREADS=1 python benchmarks/render_overhead.py [--steps 4000]

Prints, on one core: the time of ``import ds_sim``; the single env's step time (us) with no
render mode and with "rgb_array" (the trajectory recorded every step, no frame drawn); the
native vector env's step time at N = 1024 without and with "rgb_array" (slots 0-3 recorded);
and the time of one ``render()`` frame (ms), single env and the vector env's four.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

import ds_sim  # noqa: F401  (registers the env)


def step_time(env: gym.Env | gym.vector.VectorEnv, action: np.ndarray, steps: int) -> float:
    """Mean seconds per ``step`` over ``steps`` steps (episodes reset as they end)."""
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        result = env.step(action)
        if not isinstance(env, gym.vector.VectorEnv) and (result[2] or result[3]):
            env.reset()
    return (time.perf_counter() - start) / steps


def frame_time(env: gym.Env | gym.vector.VectorEnv, action: np.ndarray, repeats: int = 20) -> float:
    """Mean seconds per ``render()`` after 200 steps of flight."""
    env.reset(seed=0)
    for _ in range(200):
        result = env.step(action)
        if not isinstance(env, gym.vector.VectorEnv) and (result[2] or result[3]):
            env.reset()
    env.render()
    start = time.perf_counter()
    for _ in range(repeats):
        env.render()
    return (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000, help="steps timed per single-env figure")
    args = parser.parse_args()
    code = "import time; t = time.perf_counter(); import ds_sim; print(time.perf_counter() - t)"
    imports = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
               for _ in range(3)]
    print(f"import ds_sim: {1e3 * min(imports):.0f} ms (best of 3, fresh processes)")
    glide = np.array([0.0, 0.3], dtype=np.float32)
    batch_glide = np.tile(glide, (1024, 1))
    for mode in (None, "rgb_array"):
        single = step_time(gym.make("DynamicSoaring-v0", render_mode=mode), glide, args.steps)
        vector = step_time(gym.make_vec("DynamicSoaring-v0", num_envs=1024, vectorization_mode="vector_entry_point",
                                        render_mode=mode), batch_glide, args.steps // 10)
        print(f"render_mode={mode!r}: single env {1e6 * single:.1f} us/step, vector N=1024 {1e3 * vector:.3f} ms/step")
    single = frame_time(gym.make("DynamicSoaring-v0", render_mode="rgb_array"), glide)
    vector = frame_time(gym.make_vec("DynamicSoaring-v0", num_envs=1024, vectorization_mode="vector_entry_point",
                                     render_mode="rgb_array"), batch_glide, repeats=5)
    print(f"render(): single env {1e3 * single:.0f} ms/frame, vector env (4 frames) {1e3 * vector:.0f} ms")


if __name__ == "__main__":
    main()
