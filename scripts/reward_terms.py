#!/usr/bin/env python3
"""Print each reward term's size on a policy's flights (the check behind the reward weights).

    python scripts/reward_terms.py [--policy default] [--episodes 500] [--xi-edot X] [--xi-v Y]

Flies the policy over missions of the paper's test distribution and prints, per term of Rwd.1
with the given weights (the project's defaults otherwise), its mean, mean |.| and std per
decision, and the ratio of the harvest term to the progress term.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from ds_mission.analysis.evaluation import evaluation_config, resolve_policy
from ds_mission.analysis.reward_terms import reward_term_magnitudes
from ds_sim.config import RewardWeights


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="default")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--xi-edot", type=float, default=RewardWeights.xi_edot)
    parser.add_argument("--xi-v", type=float, default=RewardWeights.xi_v)
    args = parser.parse_args(argv)
    handle = resolve_policy(args.policy)
    config = evaluation_config(handle)
    config = replace(config, weights=replace(config.weights, xi_edot=args.xi_edot, xi_v=args.xi_v))
    terms = reward_term_magnitudes(handle.act, config, args.episodes)
    print(f"policy {args.policy}, {args.episodes} missions, xi_edot {args.xi_edot}, xi_v {args.xi_v}")
    for name, stats in terms.items():
        print(f"  {name:12s} mean {stats['mean']:+.5f}  mean |.| {stats['mean_abs']:.5f}  std {stats['std']:.5f}")
    ratio = terms["harvest"]["mean_abs"] / terms["progress"]["mean_abs"]
    print(f"  harvest / progress (mean |.|): {ratio:.4f} (1 / {1 / ratio:.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
