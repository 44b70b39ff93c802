"""`ppad ablate`: the subcommand (flags and checks; the work is `run.run_ablation`)."""

from __future__ import annotations

import argparse

from ppad_opt.jobs.checks import OVERWRITE_HELP, input_file, int_at_least

__all__ = ["add_ablate_parser", "cmd_ablate"]


def add_ablate_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the `ablate` subcommand (handler `cmd_ablate` in `func`)."""
    p = subparsers.add_parser(
        "ablate",
        help="train and evaluate every row of the paper's Table 4, 5 or 6 with the same budget",
    )
    p.add_argument("--table", type=int, choices=[4, 5, 6], required=True)
    p.add_argument("--config", required=True, help="a PPAD TrainConfig YAML (the base of each row)")
    p.add_argument(
        "--steps",
        type=int_at_least(1),
        default=600,
        help="optimizer steps per row (Table 4 equal compute: those of the costliest row)",
    )
    p.add_argument("--out", required=True, help="results folder (rerun to resume it)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="config overrides for every row (data paths, seed, sizes)")  # fmt: skip
    p.set_defaults(func=cmd_ablate)


def cmd_ablate(args: argparse.Namespace) -> int:
    """Check the config file, run the ablation; returns 0."""
    from ppad_opt.ablate.run import run_ablation

    config = input_file(args.config, "--config", "a TrainConfig YAML file")
    run_ablation(args.table, config, args.steps, args.out, tuple(args.overrides),
                 overwrite=args.overwrite, progress=not args.no_progress)  # fmt: skip
    return 0
