"""`python -m learned.training.train --config FILE [--resume | --overwrite] [key=value ...]`: the
runner.

Also the torchrun entry point: `torchrun --nproc_per_node 2 -m learned.training.train --config ...`.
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
    from learned.training.trainer import TrainResult

__all__ = ["add_train_arguments", "main", "run_train"]


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """--config, --resume, --overwrite and the key=value overrides of a training run."""
    parser.add_argument("--config", required=True, help="a TrainConfig YAML (configs/train/)")
    parser.add_argument(
        "--resume", action="store_true",
        help="continue from the newest intact checkpoint in output_dir",
    )  # fmt: skip
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace an existing output_dir (deleted once the new run has a checkpoint)",
    )  # fmt: skip
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")


def run_train(args: argparse.Namespace) -> TrainResult:
    """Load the config named by `args` and train (raises ConfigError, FileExistsError, ...)."""
    from learned.training.train_config import TrainConfig
    from learned.training.trainer import train

    cfg = load_config(args.config, TrainConfig, args.overrides)
    return train(cfg, resume=args.resume, overwrite=args.overwrite)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse `argv`, train, log a one-line summary; 2 on a config or input error, 1 when the
    run diverged (non-finite losses or validation)."""
    parser = argparse.ArgumentParser(prog="python -m learned.training.train", description=__doc__)
    add_train_arguments(parser)
    args = parser.parse_intermixed_args(argv)  # --resume may follow the overrides
    from learned.training.trainer import TrainingDiverged

    main_rank = os.environ.get("RANK", "0") == "0"
    logging.basicConfig(
        level=logging.INFO if main_rank else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        result = run_train(args)
    except KeyboardInterrupt:  # one line, no traceback; checkpoints are written atomically
        logging.getLogger("learned.training.train").error("interrupted")
        return 130
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as exc:
        logging.getLogger("learned.training.train").error("%s", exc)
        return 2
    except TrainingDiverged as exc:
        logging.getLogger("learned.training.train").error("%s", exc)
        return 1
    val = " ".join(f"{k}={v:.4f}" for k, v in result.val.items())
    logging.getLogger("learned.training.train").info(
        "step %d, %.1f s, %.1f samples/s, checkpoint %s %s",
        result.step, result.wall_s, result.samples_per_s, result.checkpoint, val,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
