"""Training checkpoints: format, atomic writing, loading with named mismatches.

A checkpoint is one `torch.save` file (written to a temporary sibling and renamed, by
`ppad_opt.atomic`), loadable with `torch.load(weights_only=True)`. Its top-level keys:

    format / format_version   "ppad-opt-checkpoint", FORMAT_VERSION
    step, epoch, step_in_epoch  optimizer steps done; the data position (the next step is
                              step_in_epoch of epoch; batches = step_in_epoch * grad_accum_steps)
    model                     state dict of the unwrapped model (input-normalisation buffers too)
    optimizer, scheduler      AdamW and LambdaLR state dicts
    rng                       per-rank list of {python, numpy, torch[, cuda]} RNG states
    world_size                processes of the run that wrote it
    nonfinite_steps           optimizer steps skipped so far for a non-finite loss/gradient
    config, config_hash       `to_dict(TrainConfig)` and its `config_hash`
    model_name                `config.model.name`
    normalisation             {"image_size", "mean_rgb", "std_rgb", "perception",
                               "model": model.normalisation() or {}}
    metrics                   last logged train values and validation means
    versions                  torch and ppad-opt versions
    provenance                {"argv": the command line of the process that wrote it} (and,
                              in an exported file, "command": how it was trained; optional:
                              files written before it read unchanged)

A run directory holds `checkpoints/step_XXXXXXXX.pt`, beside each its sha256
(`step_XXXXXXXX.pt.sha256`, `learned.training.checkpoint_checksum`), and `checkpoints/latest`: the
name of the newest *good* checkpoint. A new file becomes `latest` only after its bytes on disk were
verified against the checksum, its weights are finite and its validation values (if any) are finite;
only then are older files pruned, so a bad newest file never costs the good ones. Loading verifies
the checksum: a mismatch is a `CorruptCheckpointError` naming the file.
"""

from __future__ import annotations

import io
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

import ppad_opt
from learned.training.checkpoint_checksum import checksum_path, checksum_problem, write_checksum
from learned.training.config_upgrade import upgrade_stored_config
from learned.training.train_config import TrainConfig
from ppad_opt.atomic import atomic_write_bytes, atomic_write_text
from ppad_opt.config import ConfigError, config_hash, from_dict, to_dict

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "Checkpoint",
    "CheckpointError",
    "CorruptCheckpointError",
    "SavedCheckpoint",
    "check_config_matches",
    "config_differences",
    "latest_checkpoint",
    "load_checkpoint",
    "load_intact_checkpoint",
    "load_model_state",
    "save_checkpoint",
]

FORMAT = "ppad-opt-checkpoint"
FORMAT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
LATEST = "latest"

log = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """A checkpoint that is unreadable, of another format, or does not fit the config/model."""


class CorruptCheckpointError(CheckpointError):
    """A checkpoint whose bytes fail their stored sha256, or that cannot be unpickled."""


@dataclass(frozen=True)
class SavedCheckpoint:
    """What `save_checkpoint` wrote: path, sha256 (verified on disk), and whether it became
    `latest` (`promoted`; if not, `reason` says why and `latest` still names the previous one)."""

    path: Path
    sha256: str
    promoted: bool
    reason: str | None = None


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint (see the module docstring for the fields)."""

    path: Path
    step: int
    epoch: int
    step_in_epoch: int
    config: TrainConfig
    config_hash: str
    model_state: Mapping[str, torch.Tensor]
    optimizer_state: Mapping[str, Any]
    scheduler_state: Mapping[str, Any]
    rng: Sequence[Mapping[str, Any]]
    world_size: int
    nonfinite_steps: int
    normalisation: Mapping[str, Any]
    metrics: Mapping[str, Any]
    provenance: Mapping[str, Any] = field(default_factory=dict)


def checkpoint_path(output_dir: Path, step: int) -> Path:
    return Path(output_dir) / CHECKPOINT_DIR / f"step_{step:08d}.pt"


def save_checkpoint(
    path: Path,
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    cfg: TrainConfig,
    step: int,
    epoch: int,
    step_in_epoch: int,
    rng: Sequence[Mapping[str, Any]],
    nonfinite_steps: int,
    metrics: Mapping[str, Any],
    keep: int | None = None,
) -> SavedCheckpoint:
    """Write a checkpoint and its checksum atomically, verify the file on disk, and, if it is
    good (finite weights and validation values), point `latest` at it and keep the newest
    `keep` checkpoints up to it. CorruptCheckpointError if the written file fails its checksum
    (nothing else is touched then)."""
    norm = getattr(model, "normalisation", None)
    d = cfg.data.data
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "step": step,
        "epoch": epoch,
        "step_in_epoch": step_in_epoch,
        "model": state,
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "rng": list(rng),
        "world_size": len(rng),
        "nonfinite_steps": nonfinite_steps,
        "config": to_dict(cfg),
        "config_hash": config_hash(cfg),
        "model_name": cfg.model.name,
        "normalisation": {
            "image_size": list(d.image_size),
            "mean_rgb": list(d.mean_rgb),
            "std_rgb": list(d.std_rgb),
            "perception": d.perception,
            "model": norm() if callable(norm) else {},
        },
        "metrics": dict(metrics),
        "versions": {"torch": str(torch.__version__), "ppad_opt": str(ppad_opt.__version__)},
        "provenance": {"argv": list(sys.argv)},
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())
    digest = write_checksum(path, buf.getvalue())
    problem = checksum_problem(path)
    if problem is not None:
        raise CorruptCheckpointError(f"checkpoint {path} as written: {problem}")
    reason = _not_good(state, metrics)
    if reason is not None:
        log.warning(
            "checkpoint %s is kept but not made latest: %s (latest stays %s)",
            path, reason, _pointer(path.parent) or "unset",
        )  # fmt: skip
        return SavedCheckpoint(path, digest, promoted=False, reason=reason)
    atomic_write_text(path.parent / LATEST, path.name + "\n")
    if keep is not None:
        upto = [p for p in sorted(path.parent.glob("step_*.pt")) if p.name <= path.name]
        for old in upto[:-keep]:
            old.unlink(missing_ok=True)
            checksum_path(old).unlink(missing_ok=True)
    return SavedCheckpoint(path, digest, promoted=True)


def _not_good(model: Mapping[str, torch.Tensor], metrics: Mapping[str, Any]) -> str | None:
    """Why a checkpoint may not become `latest` (non-finite validation value or weight)."""
    bad = [f"{k}={v}" for k, v in metrics.items()
           if k.startswith("val/") and isinstance(v, float) and not math.isfinite(v)]  # fmt: skip
    if bad:
        return "non-finite validation " + ", ".join(sorted(bad))
    weights = [k for k, v in model.items() if v.is_floating_point() and not v.isfinite().all()]
    if weights:
        return f"non-finite weights in {', '.join(weights[:4])}"
    return None


def _pointer(directory: Path) -> str | None:
    """The file name `latest` in `directory` names, or None."""
    pointer = directory / LATEST
    return pointer.read_text(encoding="utf-8").strip() if pointer.is_file() else None


def latest_checkpoint(path: str | Path) -> Path | None:
    """The checkpoint file named by `path`: a `.pt` file itself, or the newest one of a run
    directory or its `checkpoints/` directory (`latest`, else the highest step); None if none."""
    p = Path(path)
    if p.is_file():
        return p
    for directory in (p / CHECKPOINT_DIR, p):
        pointer = directory / LATEST
        if pointer.is_file():
            named = directory / pointer.read_text(encoding="utf-8").strip()
            if named.is_file():
                return named
        found = sorted(directory.glob("step_*.pt"))
        if found:
            return found[-1]
    return None


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Read and validate a checkpoint (a file or a run directory, see `latest_checkpoint`).

    Raises FileNotFoundError when there is none, CheckpointError when it is unreadable, of
    another format/version, or its config does not fit `TrainConfig` (naming the key).
    """
    file = latest_checkpoint(path)
    if file is None:
        raise FileNotFoundError(f"no checkpoint at {path}")
    problem = checksum_problem(file)
    if problem is not None:
        raise CorruptCheckpointError(f"checkpoint {file}: {problem}")
    if not checksum_path(file).is_file():
        log.warning("checkpoint %s has no %s beside it: not verified", file,
                    checksum_path(file).name)  # fmt: skip
    try:
        payload = torch.load(file, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt or foreign files
        raise CorruptCheckpointError(f"cannot read checkpoint {file}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{file} is not a ppad-opt checkpoint (no format {FORMAT!r})")
    version = payload.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{file} has checkpoint format version {version!r}; this ppad-opt reads "
            f"{FORMAT_VERSION}"
        )
    try:
        stored = upgrade_stored_config(payload["config"], f"checkpoint {file}")
        cfg = from_dict(TrainConfig, stored, source=f"checkpoint {file}")
    except ConfigError as exc:
        raise CheckpointError(
            f"the config stored in {file} does not fit TrainConfig: {exc}"
        ) from exc
    return Checkpoint(
        path=file,
        step=int(payload["step"]),
        epoch=int(payload["epoch"]),
        step_in_epoch=int(payload["step_in_epoch"]),
        config=cfg,
        config_hash=str(payload["config_hash"]),
        model_state=payload["model"],
        optimizer_state=payload["optimizer"],
        scheduler_state=payload["scheduler"],
        rng=payload["rng"],
        world_size=int(payload["world_size"]),
        nonfinite_steps=int(payload["nonfinite_steps"]),
        normalisation=payload["normalisation"],
        metrics=payload.get("metrics", {}),
        provenance=payload.get("provenance", {}),
    )


def load_intact_checkpoint(
    run_dir: str | Path, map_location: str | torch.device = "cpu"
) -> Checkpoint:
    """The newest checkpoint of a run directory that passes its checksum (for `--resume`).

    A corrupted `latest` is skipped, with a warning naming it, for the newest older intact one;
    CorruptCheckpointError naming every file when none is intact, FileNotFoundError when the
    directory holds no checkpoint.
    """
    newest = latest_checkpoint(run_dir)
    if newest is None:
        raise FileNotFoundError(f"no checkpoint at {run_dir}")
    problems: list[str] = []
    older = sorted(newest.parent.glob("step_*.pt"), reverse=True)
    for file in [newest, *(p for p in older if p.name < newest.name)]:
        try:
            ck = load_checkpoint(file, map_location)
        except CorruptCheckpointError as exc:
            problems.append(str(exc))
            continue
        if problems:
            log.warning(
                "%s; resuming from %s (step %d), the newest intact checkpoint",
                "; ".join(problems), file.name, ck.step,
            )  # fmt: skip
        return ck
    raise CorruptCheckpointError(f"no intact checkpoint in {run_dir}: " + "; ".join(problems))


def config_differences(a: Any, b: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(dotted key, value in a, value in b) for every leaf where the plain dicts `a` and `b`
    (`to_dict` trees, or configs) differ."""
    if not isinstance(a, Mapping):
        a = to_dict(a)
    if not isinstance(b, Mapping):
        b = to_dict(b)
    out: list[tuple[str, Any, Any]] = []
    for key in sorted(set(a) | set(b)):
        name = f"{prefix}.{key}" if prefix else str(key)
        va, vb = a.get(key), b.get(key)
        if isinstance(va, Mapping) and isinstance(vb, Mapping):
            out += config_differences(va, vb, name)
        elif va != vb:
            out.append((name, va, vb))
    return out


def check_config_matches(
    checkpoint: Checkpoint, cfg: TrainConfig, must_match: Sequence[str]
) -> list[tuple[str, Any, Any]]:
    """Raise CheckpointError if `cfg` differs from the checkpoint's config under any of the
    dotted prefixes `must_match`; returns the other differences (key, checkpoint, cfg)."""
    diffs = config_differences(checkpoint.config, cfg)

    def covered(key: str) -> bool:
        return any(key == p or key.startswith(p + ".") for p in must_match)

    bad = [d for d in diffs if covered(d[0])]
    if bad:
        lines = "; ".join(f"'{k}': checkpoint {va!r}, config {vb!r}" for k, va, vb in bad)
        raise CheckpointError(
            f"checkpoint {checkpoint.path} was written with another config: {lines}"
        )
    return [d for d in diffs if not covered(d[0])]


def load_model_state(
    model: nn.Module, state: Mapping[str, torch.Tensor], source: str, strict: bool = True
) -> None:
    """`model.load_state_dict(state)` with every shape mismatch (always an error) and, if
    `strict`, every missing/unexpected key named in one CheckpointError."""
    own = model.state_dict()
    problems = [
        f"parameter '{k}': checkpoint {tuple(v.shape)}, model {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and tuple(v.shape) != tuple(own[k].shape)
    ]
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if strict:
        problems += [f"parameter '{k}' missing from the checkpoint" for k in missing]
        problems += [f"parameter '{k}' not in the model" for k in unexpected]
    if problems:
        shown = "; ".join(problems[:8]) + (
            f"; ... {len(problems) - 8} more" if len(problems) > 8 else ""
        )
        raise CheckpointError(f"{source} does not fit {type(model).__name__}: {shown}")
    if missing or unexpected:
        log.warning(
            "%s: %d missing, %d unexpected keys ignored", source, len(missing), len(unexpected)
        )
    model.load_state_dict(dict(state), strict=strict)
