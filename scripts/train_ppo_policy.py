"""Train the shipped PPO policy (``ppo.pt``, the default before the SAC one): five PPO stages,
each continuing the last one's networks. The shipped default (SAC) is one command,
``python -m ds_policy.train --config default``.

    OMP_NUM_THREADS=1 python scripts/train_ppo_policy.py --root runs/default [--from-stage b]

Stage A (``ppo`` profile): curriculum from [80, 100] to [-20, 200] deg, weak-wind and edge
oversampling, entropy bonus 0.001, log-std floor -2.5, lr 3e-4 -> 3e-5.
Stage B (``ppo_finetune``): the full psi_t range from the start, 131k samples per iteration
(T = 128, minibatch 8192), lr 1e-4 -> 1e-5.
Stage C (``ppo_finetune`` with overrides): no entropy bonus, log-std floor -3,
lr 5e-5 -> 5e-6, oversampling shares 0.2 / 0.2.
Stage D: the weak spot after C (downwind targets in weak wind): weak-wind share 0.4, psi_t-edge
share 0.5, lr 3e-5 -> 3e-6.
Stage E (from D's last checkpoint): gamma 0.995 -> 0.999 and GAE lambda 0.95 -> 0.98 (a
horizon of ~1000 decisions instead of ~200: successful flights take ~550), lr 1e-4 -> 1e-5,
shares 0.4 / 0.5, 80 M steps.

Each stage writes ``<root>/<stage>/`` (log.csv, last.ckpt, best.pt, final.pt); a stage that is
interrupted resumes with ``--from-stage <stage> --resume``. The best policy of the last stage
is the candidate for ``ds_policy/policies/ppo.pt`` (judge it with
``python -m ds_mission.evaluate --policy <root>/e/best.pt --suite test``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from ds_policy.config import PPO_POLICY_STAGES, stage_command

def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("runs/default"))
    parser.add_argument("--from-stage", choices=list(PPO_POLICY_STAGES), default="a")
    parser.add_argument("--resume", action="store_true", help="resume the first stage run from its last.ckpt")
    args = parser.parse_args()
    names = list(PPO_POLICY_STAGES)[list(PPO_POLICY_STAGES).index(args.from_stage):]
    for i, name in enumerate(names):
        command = [sys.executable, "-m", "ds_policy.train",
                   *stage_command(str(args.root), name, resume=args.resume and i == 0)]
        print("stage", name, ":", " ".join(command), flush=True)
        code = subprocess.call(command)
        if code != 0:
            print(f"stage {name} stopped with exit code {code}; continue with --from-stage {name} --resume")
            return code
    print(f"done: candidate policy {args.root / names[-1] / 'best.pt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
