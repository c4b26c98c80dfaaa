"""Train a dynamic-soaring policy: ``python -m ds_policy.train --config NAME [name=value ...]``.

Writes into ``--run-dir`` (default ``runs/<config>``) what :mod:`ds_policy.run` describes:
``config.json``, ``log.csv``, ``last.ckpt``, ``best.pt`` and ``final.pt``. ``--resume`` continues
from ``last.ckpt`` exactly; ``--init-from OTHER/last.ckpt`` starts a new run from another run's
networks; Ctrl-C (or SIGTERM) writes ``last.ckpt`` before exiting with code 130. Bad settings,
a missing or unreadable checkpoint give a one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Callable

import torch

from ds_policy.config import PROFILES, TrainConfig, apply_overrides, config_from_dict
from ds_policy.networks import resolve_device
from ds_policy.ppo import train_ppo
from ds_policy.run import TrainingRun, load_checkpoint
from ds_policy.sac import train_sac

Trainer = Callable[[TrainConfig, TrainingRun, "dict[str, Any] | None", "dict[str, Any] | None"], Path]
TRAINERS: dict[str, Trainer] = {"ppo": train_ppo, "sac": train_sac}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m ds_policy.train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="default", choices=sorted(PROFILES), help="training profile (default: the shipped default policy's)")
    parser.add_argument("--run-dir", type=Path, default=None, help="output directory (default runs/<config>)")
    parser.add_argument("--resume", action="store_true", help="continue from <run-dir>/last.ckpt")
    parser.add_argument("--init-from", type=Path, default=None,
                        help="start a new run from the networks of another run's last.ckpt (fine-tuning)")
    parser.add_argument("--device", default=None, help="auto | cpu | cuda[:N] (default: the profile's, auto)")
    parser.add_argument("overrides", nargs="*", help="settings as section.name=value, e.g. ppo.learning_rate=1e-4")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    run_dir = args.run_dir or Path("runs") / args.config
    try:
        resume = load_checkpoint(run_dir / "last.ckpt") if args.resume else None
        base = config_from_dict(resume["config"]) if resume is not None else PROFILES[args.config]
        config = apply_overrides(base, args.overrides + ([f"device={args.device}"] if args.device else []))
        resolve_device(config.device)
        source = load_checkpoint(args.init_from) if args.init_from is not None and resume is None else None
    except (ValueError, TypeError) as exc:
        print(f"python -m ds_policy.train: {exc}", file=sys.stderr)
        return 2
    if source is not None and source["algorithm"] != config.algorithm:
        print(f"python -m ds_policy.train: --init-from {args.init_from} is a {source['algorithm']} checkpoint, "
              f"not {config.algorithm}", file=sys.stderr)
        return 2
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)  # before any network is built; a resume restores the saved state
    command = "python -m ds_policy.train " + " ".join(argv if argv is not None else sys.argv[1:])
    run = TrainingRun(config, run_dir, command)
    run.stop.install()
    print(f"training {config.algorithm} ({args.config}) into {run_dir}; {config.total_steps / 1e6:.0f}M steps",
          flush=True)
    best = TRAINERS[config.algorithm](config, run, resume, source)
    print(f"done: best policy {best} (selection SR {run.best_sr:.3f} at step {run.best_step})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
