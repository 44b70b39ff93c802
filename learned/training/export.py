"""`export_checkpoint`: a training checkpoint slimmed for shipping and inference.

Training checkpoints carry the AdamW moments (twice the model's size), the scheduler and every
rank's RNG states, none of which planning needs. The exported file keeps the format, the
model state, the config, the normalisation, the step and the metrics (so `load_checkpoint`,
`ppad plan --checkpoint` and `CheckpointPlanner` read it unchanged) and records how it was
trained: `provenance.command`, the given text or else the command line the run recorded, and
`provenance.source`, the checkpoint it came from (file name and step). It cannot be resumed.
"""

from __future__ import annotations

import io
import shlex
from pathlib import Path

import torch

from learned.training.checkpoint import CorruptCheckpointError, latest_checkpoint
from learned.training.checkpoint_checksum import checksum_problem, write_checksum
from ppad_opt.atomic import atomic_write_bytes

__all__ = ["export_checkpoint"]


def export_checkpoint(src: str | Path, dst: str | Path, command: str | None = None) -> Path:
    """Write the slim copy of checkpoint `src` (a file or run directory) to `dst`.

    command: how the run was trained, recorded in the file; None takes the command line the
    training process stored (`provenance.argv`), ValueError when neither exists.
    """
    file = latest_checkpoint(src)
    if file is None:
        raise FileNotFoundError(f"no checkpoint at {src}")
    if Path(dst).resolve() == file.resolve():
        raise ValueError(f"{dst} is the checkpoint to export: write the slim copy elsewhere")
    problem = checksum_problem(file)
    if problem is not None:
        raise CorruptCheckpointError(f"checkpoint {file}: {problem}")
    payload = torch.load(file, map_location="cpu", weights_only=True)
    provenance = dict(payload.get("provenance") or {})
    if command is None:
        argv = provenance.get("argv")
        if not argv:
            raise ValueError(
                f"{file} records no command line (written before checkpoints stored it): "
                "pass the command that trained it"
            )
        command = shlex.join(["ppad", *argv[1:]] if Path(argv[0]).name == "ppad" else argv)
    provenance.update(command=command, source=f"{file.name} (step {payload['step']})")
    slim = {**payload, "optimizer": {}, "scheduler": {}, "rng": [], "provenance": provenance}
    buf = io.BytesIO()
    torch.save(slim, buf)
    out = atomic_write_bytes(Path(dst), buf.getvalue())
    write_checksum(out, buf.getvalue())  # `out.sha256`, checked wherever it is loaded
    return out
