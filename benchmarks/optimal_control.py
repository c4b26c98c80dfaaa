"""Solve times of the optimal-control side (a benchmark, run by hand; see docs/performance.md).

    OMP_NUM_THREADS=1 python benchmarks/optimal_control.py [--repeats 5]

Prints, on one core (IPOPT with MUMPS, single-threaded):

- cold cycle: a fresh process's first cycle (w_ref 10 m/s, delta 0.8 m, z0 4 m, psi_t 90 deg):
  building the NLP (CasADi SX graph, IPOPT set-up) and the solve from the initial guess; then
  the cold solve alone at other psi_t (its continuation from 90 deg included);
- warm envelope point: a solve at psi_t warm-started from the converged cycle 10 deg away, over
  a whole envelope sweep (median, max);
- minimum wind: one layer from a cold start (travelling and loiter cycles, two periods each).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from ds_mission.analysis.optimal_control.config import SolverSettings  # noqa: E402
from ds_mission.analysis.optimal_control.cycles import WindCase, solve_cycle, solve_min_wind  # noqa: E402
from ds_mission.analysis.optimal_control.problem import cached_nlp  # noqa: E402
from ds_sim.config import EnvConfig  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    settings, config = SolverSettings(), EnvConfig()
    wind = WindCase(10.0, 0.8, 4.0)

    started = time.perf_counter()
    cached_nlp(config, settings, 0)
    built = time.perf_counter() - started
    first = solve_cycle(wind, 90.0, settings, config)
    total = time.perf_counter() - started
    print(f"cold cycle, fresh process: {total:.2f} s (NLP build {built:.2f} s, solve {first.solve_time_s:.2f} s, "
          f"{first.status}, {first.iterations} iterations, N = {settings.intervals} intervals, "
          f"degree {settings.degree})")
    cold = []
    for psi in (0.0, 45.0, 135.0, 180.0)[: max(1, args.repeats)]:
        t0 = time.perf_counter()
        cycle = solve_cycle(wind, psi, settings, config)
        cold.append(time.perf_counter() - t0)
        print(f"  cold cycle psi_t {psi:5.1f} deg: {cold[-1]:.2f} s ({cycle.status})")

    warm_times, warm = [], first
    for psi in [100.0 + 10.0 * i for i in range(9)]:
        cycle = solve_cycle(wind, psi, settings, config, warm)
        warm_times.append(cycle.solve_time_s)
        warm = cycle if cycle.ok else warm
    print(f"warm envelope point (psi_t 100 .. 180 deg, 10 deg steps): median {statistics.median(warm_times):.3f} s, "
          f"max {max(warm_times):.3f} s over {len(warm_times)} points")

    t0 = time.perf_counter()
    result = solve_min_wind(0.8, 4.0, settings, config)
    print(f"minimum wind, delta 0.8 m, z0 4 m (4 cold solves): {time.perf_counter() - t0:.2f} s, "
          f"w_ref_min {result.w_ref_min:.3f} m/s ({result.status})")


if __name__ == "__main__":
    main()
