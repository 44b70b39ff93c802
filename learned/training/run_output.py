"""The output rule of `ppad train` (`ppad_opt.outputs`): `output_dir` is a new folder, or an
old run continued with `--resume`, or replaced with `--overwrite`; never a cache or
`init_from` run it reads, nor a folder holding one.

`--overwrite` moves the old run aside to a hidden sibling (`.RUN.replaced-PID-XXXX`) and deletes
it only once the new run has written its first verified checkpoint, so an interrupted or failed
restart never costs the old run: it stays in that sibling, named in the log.
"""

from __future__ import annotations

import logging
import os
import secrets
import shutil
from pathlib import Path

from learned.training.checkpoint import latest_checkpoint
from learned.training.train_config import TrainConfig
from ppad_opt.outputs import OutputError, check_output

__all__ = ["check_run_output", "discard_old_run", "move_old_run_aside"]

log = logging.getLogger(__name__)


def check_run_output(cfg: TrainConfig, *, resume: bool, overwrite: bool) -> None:
    """Raise OutputError (naming `output_dir` and the flag to pass) unless the run may write
    `cfg.output_dir`; writes nothing."""
    out = cfg.output_dir
    if resume and overwrite:
        raise OutputError(
            f"output_dir {out}: --resume continues the run there and --overwrite replaces it; "
            "pass one of them"
        )
    inputs = {"data.train_cache": cfg.data.train_cache, "data.val_cache": cfg.data.val_cache,
              "init_from": cfg.init_from}  # fmt: skip
    check_output(out, overwrite=True, inputs=inputs, kind="dir", flag="output_dir")
    if (out.exists() or out.is_symlink()) and not (resume or overwrite):
        found = latest_checkpoint(out)
        held = f"holds checkpoints ({found.name})" if found is not None else "exists"
        raise OutputError(
            f"output_dir {out} already {held}: pass --resume to continue that run, or "
            "--overwrite to start afresh (the old run is deleted once the new one has a "
            "verified checkpoint), or choose another output_dir"
        )
    for stale in sorted(out.parent.glob(f".{out.name}.replaced-*")):
        log.warning("%s holds a run replaced by an interrupted --overwrite; delete it when "
                    "it is no longer needed", stale)  # fmt: skip


def move_old_run_aside(out: Path) -> Path:
    """Rename the run at `out` to a hidden sibling and return that path."""
    old = out.with_name(f".{out.name}.replaced-{os.getpid()}-{secrets.token_hex(4)}")
    os.rename(out, old)
    log.info(
        "--overwrite: the old run %s is kept as %s until the new run has a verified checkpoint",
        out, old,
    )  # fmt: skip
    return old


def discard_old_run(old: Path) -> None:
    """Delete the old run moved aside by `move_old_run_aside` (the new one has a checkpoint)."""
    shutil.rmtree(old, ignore_errors=True)
    log.info("--overwrite: deleted the old run %s", old)
