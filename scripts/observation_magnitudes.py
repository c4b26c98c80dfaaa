#!/usr/bin/env python3
"""Print the typical magnitude of each observation feature on a policy's flights: the check
behind the ``magnitude`` observation scaling (``ds_sim.observations.MAGNITUDE_SCALES``).

    python scripts/observation_magnitudes.py [--policy default] [--episodes 500] [--noise 0.1]

Flies the policy over missions of the paper's test distribution and prints, per feature of its
observation set, the root-mean-square and the standard deviation of the raw value (SI units)
over every decision, the scale each scaling divides it by, and what the paper's sigma = 0.1
noise on the normalised observation then is in SI units and as a share of the feature's RMS.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_sim.features import FEATURE_UNITS
from ds_sim.observations import observation_spec
from ds_sim.rollout import evaluate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="default")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--noise", type=float, default=0.1, help="noise std on the normalised observation")
    args = parser.parse_args(argv)
    handle = resolve_policy(args.policy)
    config = evaluation_config(handle)
    spec = observation_spec(config)
    seen: list[np.ndarray] = []

    def recording(obs: np.ndarray) -> np.ndarray:
        seen.append(np.asarray(obs, dtype=float) * np.asarray(spec.scales))  # back to SI units
        return handle.act(obs)

    result = evaluate(recording, config, args.episodes, seed=0)
    raw = np.concatenate(seen)
    other = "reference" if spec.scaling == "magnitude" else "magnitude"
    other_scales = observation_spec(replace(config, obs_scaling=other)).scales
    print(f"policy {args.policy} ({spec.scaling} scaling), {args.episodes} missions, {len(raw)} decisions, "
          f"success {result.episodes.is_('success').mean():.3f}")
    print(f"  {'feature':12s} {'unit':4s} {'RMS':>8s} {'std':>8s} {spec.scaling:>10s} {other:>10s}"
          f"   sigma={args.noise:g} is (SI, share of RMS) with each scaling")
    for j, name in enumerate(spec.features):
        rms, std = float(np.sqrt(np.mean(raw[:, j] ** 2))), float(raw[:, j].std())
        own, alt = spec.scales[j], other_scales[j]
        print(f"  {name:12s} {FEATURE_UNITS[name]:4s} {rms:8.3f} {std:8.3f} {own:10.3f} {alt:10.3f}"
              f"   {args.noise * own:7.3f} ({args.noise * own / rms:4.0%})  {args.noise * alt:7.3f}"
              f" ({args.noise * alt / rms:4.0%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
