"""Planners behind `ppad plan --planner NAME` (baselines) and `--checkpoint CKPT` (networks).

| name | plan (planning frame, T = 6 at 0.5 s) | uses |
|---|---|---|
| `gt` | the GT future (oracle; the yardstick, L2 = 0) | the future |
| `constant-velocity` | v0 * t from the ego velocity at t0 | ego status |
| `go-straight` | (0, speed * t) | ego speed |
| `pdm-closed` (privileged) | the best IDM proposal along the GT future path | GT agents, future |
| checkpoint (`ego-mlp`, PPAD) | the network's plan for the GT command | what it was trained on |
"""

from __future__ import annotations

from pathlib import Path

from ppad_opt.planners.base import Planner, RecordPlanner
from ppad_opt.planners.constant_velocity import ConstantVelocityPlanner
from ppad_opt.planners.go_straight import GoStraightPlanner
from ppad_opt.planners.gt import GTPlanner
from ppad_opt.planners.pdm_closed import PdmClosedPlanner

__all__ = [
    "BASELINES",
    "ConstantVelocityPlanner",
    "GTPlanner",
    "GoStraightPlanner",
    "PdmClosedPlanner",
    "Planner",
    "RecordPlanner",
    "make_planner",
]

# CLI name -> baseline planner class (the names are the classes' `name`).
BASELINES: dict[str, type[RecordPlanner]] = {
    cls.name: cls
    for cls in (GTPlanner, ConstantVelocityPlanner, GoStraightPlanner, PdmClosedPlanner)
}


def make_planner(
    name: str | None = None,
    checkpoint: str | Path | None = None,
    device: str = "cpu",
    batch_size: int = 64,
) -> Planner:
    """The planner of `ppad plan --planner NAME` or `--checkpoint CKPT` (exactly one; a
    checkpoint file or a training run directory, whose newest checkpoint is used).

    Raises ValueError for an unknown name (listing the known ones) or for both / neither,
    FileNotFoundError for a missing checkpoint.
    """
    if (name is None) == (checkpoint is None):
        raise ValueError("give exactly one of a planner name and a checkpoint")
    if checkpoint is not None:
        if not Path(checkpoint).exists():
            raise FileNotFoundError(f"checkpoint {checkpoint} does not exist")
        from ppad_opt.planners.checkpoint import CheckpointPlanner

        return CheckpointPlanner(checkpoint, device=device, batch_size=batch_size)
    assert name is not None
    if name not in BASELINES:
        known = ", ".join(sorted(BASELINES))
        raise ValueError(
            f"unknown planner {name!r}; baselines: {known} (networks: --checkpoint CKPT)"
        )
    return BASELINES[name]()
