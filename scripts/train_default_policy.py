"""Train the shipped default policy: three PPO stages, each continuing the last one's networks.

    OMP_NUM_THREADS=1 python scripts/train_default_policy.py --root runs/default [--from-stage b]

Stage A (``ppo`` profile): curriculum from [80, 100] to [-20, 200] deg, weak-wind and edge
oversampling, entropy bonus 0.001, log-std floor -2.5, lr 3e-4 -> 3e-5.
Stage B (``ppo_finetune``): the full psi_t range from the start, 131k samples per iteration
(T = 128, minibatch 8192), lr 1e-4 -> 1e-5.
Stage C (``ppo_finetune`` with overrides): no entropy bonus, log-std floor -3,
lr 5e-5 -> 5e-6, oversampling shares 0.2 / 0.2.

Each stage writes ``<root>/<stage>/`` (log.csv, last.ckpt, best.pt, final.pt); a stage that is
interrupted resumes with ``--from-stage <stage> --resume``. The best policy of the last stage
is the candidate for ``ds_policy/policies/default.pt`` (judge it with
``python -m ds_mission.evaluate --policy <root>/c/best.pt --suite test``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

STAGES: dict[str, tuple[str, list[str]]] = {
    "a": ("ppo", []),
    "b": ("ppo_finetune", []),
    "c": ("ppo_finetune", ["total_steps=25000000", "ppo.entropy_coef=0", "network.log_std_min=-3",
                           "ppo.learning_rate=5e-5", "ppo.final_learning_rate=5e-6",
                           "env.weak_wind_fraction=0.2", "env.psi_t_edge_fraction=0.2"]),
}


def stage_command(root: Path, name: str, resume: bool) -> list[str]:
    profile, overrides = STAGES[name]
    command = [sys.executable, "-m", "ds_policy.train", "--config", profile, "--run-dir", str(root / name)]
    previous = list(STAGES)[list(STAGES).index(name) - 1] if name != "a" else None
    if resume:
        command.append("--resume")
    elif previous is not None:
        command += ["--init-from", str(root / previous / "last.ckpt")]
    return command + overrides


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("runs/default"))
    parser.add_argument("--from-stage", choices=list(STAGES), default="a")
    parser.add_argument("--resume", action="store_true", help="resume the first stage run from its last.ckpt")
    args = parser.parse_args()
    names = list(STAGES)[list(STAGES).index(args.from_stage):]
    for i, name in enumerate(names):
        command = stage_command(args.root, name, resume=args.resume and i == 0)
        print("stage", name, ":", " ".join(command), flush=True)
        code = subprocess.call(command)
        if code != 0:
            print(f"stage {name} stopped with exit code {code}; continue with --from-stage {name} --resume")
            return code
    print(f"done: candidate policy {args.root / names[-1] / 'best.pt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
