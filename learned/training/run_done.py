"""`DONE.json`: the completion marker of a training run, written last by the trainer.

A run directory with checkpoints but no `DONE.json` is unfinished (interrupted, or stopped on
a non-finite validation), whatever `checkpoints/latest` says. The marker records the inputs
(`config_hash` of the resolved `TrainConfig`, the digests of the train and val caches, see
`ppad_opt.data.cache.content_digest`) and the result (final step, checkpoint name and sha256).
`finished_checkpoint(cfg)` is what a resumable job (`ppad demo`) checks before reusing a run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from learned.training.checkpoint import CHECKPOINT_DIR
from learned.training.checkpoint_checksum import checksum_problem, file_sha256
from learned.training.train_config import TrainConfig
from ppad_opt.config import config_hash
from ppad_opt.data.cache import CacheError, content_digest, open_cache
from ppad_opt.stage_marker import clear_marker, read_marker, write_marker

__all__ = ["DONE", "clear_run_done", "finished_checkpoint", "run_key", "write_run_done"]

DONE = "DONE.json"


def _cache_digest(path: Path | None) -> str | None:
    if path is None:
        return None
    return content_digest(open_cache(path, verify=False).manifest)


def run_key(cfg: TrainConfig) -> dict[str, Any]:
    """The inputs of a run: config hash and cache digests (CacheError if a cache is bad)."""
    return {
        "config_hash": config_hash(cfg),
        "train_cache_digest": _cache_digest(cfg.data.train_cache),
        "val_cache_digest": _cache_digest(cfg.data.val_cache),
    }


def write_run_done(cfg: TrainConfig, step: int, checkpoint: Path) -> Path:
    """Write `output_dir/DONE.json` for a run that finished at `step` with `checkpoint`."""
    info = {"step": step, "checkpoint": checkpoint.name, "sha256": file_sha256(checkpoint)}
    return write_marker(cfg.output_dir / DONE, run_key(cfg), info)


def clear_run_done(output_dir: Path) -> None:
    """Remove `DONE.json` before a run (re)starts training."""
    clear_marker(Path(output_dir) / DONE)


def finished_checkpoint(cfg: TrainConfig) -> Path | None:
    """The final checkpoint of the run `cfg` if its `DONE.json` records this config and these
    caches and the checkpoint is still intact; None otherwise (unfinished, or other inputs)."""
    marker = read_marker(cfg.output_dir / DONE)
    if marker is None:
        return None
    try:
        key = run_key(cfg)
    except CacheError:
        return None
    info = marker["info"]
    file = cfg.output_dir / CHECKPOINT_DIR / str(info.get("checkpoint", ""))
    if marker["key"] != key or not file.is_file() or checksum_problem(file) is not None:
        return None
    return file if file_sha256(file) == info.get("sha256") else None
