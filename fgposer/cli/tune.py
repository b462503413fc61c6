"""``fgposer tune``: tune the weights with Optuna's TPE on bvh-train and walks (fgposer/tune.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fgposer.cli.common import progress
from fgposer.errors import FgposerError


def add_parser(subparsers, parents) -> None:
    tune = subparsers.add_parser(
        "tune", help="tune the weights with Optuna's TPE (as the paper did)")
    tune.add_argument("--method", default="full")
    tune.add_argument("--trials", type=int, default=30)
    tune.add_argument("--storage", default="sqlite:///fgposer-tune.db",
                      help="any Optuna storage URL (default a local SQLite file)")
    tune.add_argument("--study", default="fgposer", help="study name (continued if it exists)")
    tune.add_argument("--seed", type=int, default=0)
    tune.add_argument("--quick", action="store_true", help="two tuning sequences, not all")
    tune.add_argument("--data", default="../shared/data", metavar="DIR",
                      help="folder with bvh-train/, the tuning clips (default ../shared/data)")
    tune.add_argument("-o", "--output", default="tuned.toml", metavar="TOML")
    tune.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        import optuna  # noqa: F401
    except ModuleNotFoundError:
        raise FgposerError("tune needs Optuna: pip install 'fgposer[tune]'") from None
    from fgposer.tune import TUNING_CLIPS, plot_convergence, tune, tuning_split, write_weights

    split = tuning_split(quick=args.quick, data_dir=args.data)
    real = [s for s in split if not s.motion.startswith("walk:")]
    if not real:
        print(f"warning: {Path(args.data) / 'bvh-train'} lacks the tuning clips "
              f"({', '.join(TUNING_CLIPS)}): tuning on procedural walks only",
              file=sys.stderr)
    best, value, trials = tune(args.method, split, args.trials, args.storage, args.study,
                               seed=args.seed, workdir=Path(args.output).parent / "tune-trials",
                               progress=progress("tune", "trial"))
    what = f"{len(real)} bvh-train clips and {len(split) - len(real)} walks" if real \
        else f"{len(split)} procedural walks"
    note = (f"method {args.method}, {trials} trials in study {args.study!r}, mean global "
            f"MPJPE {value:.2f} cm on {what} (none of them reported)")
    write_weights(best, args.output, note)
    plot = plot_convergence(args.storage, args.study,
                            Path(args.output).with_suffix(".convergence.png"))
    print(f"wrote {args.output} and {plot}: {note}")
    print(f"use it: fgposer run DIR --method {args.method} --config {args.output}")
    return 0
