"""`python -m learned.train --config FILE [--resume] [key=value ...]`: the training runner.

Also the torchrun entry point: `torchrun --nproc_per_node 2 -m learned.train --config ...`.
`ppad train` takes the same arguments: `add_train_arguments(parser)` (imports no torch) and
`run_train(args) -> TrainResult`.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from ppad_opt.config import ConfigError, load_config

if TYPE_CHECKING:  # torch is imported only when a run starts, not to build a parser
    from learned.trainer import TrainResult

__all__ = ["add_train_arguments", "main", "run_train"]


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """--config, --resume and the key=value overrides of a training run."""
    parser.add_argument("--config", required=True, help="a TrainConfig YAML (configs/train/)")
    parser.add_argument(
        "--resume", action="store_true", help="continue from the newest checkpoint in output_dir"
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")


def run_train(args: argparse.Namespace) -> TrainResult:
    """Load the config named by `args` and train (raises ConfigError, FileExistsError, ...)."""
    from learned.train_config import TrainConfig
    from learned.trainer import train

    cfg = load_config(args.config, TrainConfig, args.overrides)
    return train(cfg, resume=args.resume)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse `argv`, train, log a one-line summary; 2 on a config or input error."""
    parser = argparse.ArgumentParser(prog="python -m learned.train", description=__doc__)
    add_train_arguments(parser)
    args = parser.parse_intermixed_args(argv)  # --resume may follow the overrides
    main_rank = os.environ.get("RANK", "0") == "0"
    logging.basicConfig(
        level=logging.INFO if main_rank else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        result = run_train(args)
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as exc:
        logging.getLogger("learned.train").error("%s", exc)
        return 2
    val = " ".join(f"{k}={v:.4f}" for k, v in result.val.items())
    logging.getLogger("learned.train").info(
        "step %d, %.1f s, %.1f samples/s, checkpoint %s %s",
        result.step, result.wall_s, result.samples_per_s, result.checkpoint, val,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
