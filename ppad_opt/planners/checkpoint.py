"""`ego-mlp` and every trained network: the adapter from `learned.models.planner.CheckpointPlanner`.

The network returns one plan per command, (B, 3, T, 2) [m] in each sample's planning frame,
indexed by `Command`; the plan evaluated is the one of the sample's GT command (VAD's
protocol, `command_source: gt`) and all three are stored in `ego_plans_per_command`.
A network with `predictions(batch)` (PPAD, `learned.models.predictions.PPADPredictions`) also gives
each record its `agent_forecasts` (the valid agents: boxes, velocity, detection score, forecast
modes and their probabilities) and `map_vectors` (the valid elements with class and score);
every detection is written with its score (filtering is the reader's choice). Networks without
it (ego_mlp) write plans only.
torch and `learned` are imported only when a checkpoint planner is built, so `ppad_opt` and
the baseline planners import without them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ppad_opt.plans.format import AgentForecasts, MapVectors, PlanFlags, PlanRecord, Producer
from ppad_opt.types import Command, SampleRecord

if TYPE_CHECKING:
    from ppad_opt.data.cache import Cache
    from ppad_opt.data.data_config import DataConfig

__all__ = ["CheckpointPlanner", "file_sha256"]


def file_sha256(path: str | Path, digits: int = 12) -> str:
    """First `digits` hex digits of the sha256 of a file (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:digits]


class CheckpointPlanner:
    """Plans with a trained checkpoint through `learned.models.planner.CheckpointPlanner`.

    checkpoint: a checkpoint file or a run directory (its newest checkpoint); device: torch
    device string; batch_size: samples per forward pass; data_config: the batch layout,
    default the network's own (`model.data_config`), which is what it was trained with;
    model: an already built `learned` planner (tests), instead of loading `checkpoint`.

    Read from the network where it has them (else the defaults in brackets): `model_name`
    ("ego_mlp" -> name "ego-mlp"), `checkpoint` (the resolved file, hashed), `config_hash`
    [None], `ego_status_in_planner` [True], `ego_status_in_bev` [False]. It is called as
    `model.predictions(batch)` where it has that and it returns non-None (the plans are its
    `ego_plans`, the agents and map go into the records), else `model.plan(batch)`; the plans
    must be (B, 3, T, 2) indexed by `Command`.
    """

    def __init__(
        self,
        checkpoint: str | Path,
        device: str = "cpu",
        batch_size: int = 64,
        data_config: DataConfig | None = None,
        model: Any = None,
    ) -> None:
        if model is None:
            from learned.models.planner import CheckpointPlanner as LearnedPlanner

            model = LearnedPlanner(checkpoint, device)
        self.model = model
        self.checkpoint = Path(getattr(model, "checkpoint", None) or checkpoint)
        self.batch_size = batch_size
        self.data_config = data_config if data_config is not None else model.data_config
        name = getattr(model, "name", None) or getattr(model, "model_name", None) or "ego-mlp"
        self.name: str = str(name).replace("_", "-")
        self.flags = PlanFlags(
            ego_status_in_bev=bool(getattr(model, "ego_status_in_bev", False)),
            ego_status_in_planner=bool(getattr(model, "ego_status_in_planner", True)),
            command_source="gt",
        )

    def producer(self) -> Producer:
        digest = file_sha256(self.checkpoint) if self.checkpoint.is_file() else None
        config = getattr(self.model, "config_hash", None)
        return Producer(self.name, checkpoint_sha256=digest, config_hash=config)

    def _forward(self, batch: Any) -> tuple[np.ndarray, Any]:
        """(B, 3, T, 2) float64 plans and the network's predictions (None without them)."""
        import torch

        predict = getattr(self.model, "predictions", None)
        with torch.no_grad():
            preds = predict(batch) if predict is not None else None
            out = preds.ego_plans if preds is not None else self.model.plan(batch)
        plans = out.detach().to("cpu", torch.float64).numpy()
        if plans.ndim != 4 or plans.shape[:2] != (batch.batch_size, len(Command)):
            raise ValueError(
                f"{self.name}: the network returned plans of shape {plans.shape}, expected "
                f"({batch.batch_size}, {len(Command)}, T, 2)"
            )
        return plans, preds

    def plan_cache(self, cache: Cache, indices: Sequence[int]) -> Iterator[PlanRecord]:
        """Batched forward passes over `indices` (in order); one record per sample."""
        from torch.utils.data import DataLoader

        from ppad_opt.data.batch import collate
        from ppad_opt.data.dataset import PlanningDataset

        dataset = PlanningDataset(cache, self.data_config, indices=list(indices))
        loader = DataLoader(dataset, batch_size=self.batch_size, shuffle=False, collate_fn=collate)
        for batch in loader:
            yield from self._records(batch)

    def plan_frames(
        self, frames: Sequence[SampleRecord], queue_valid: np.ndarray, images: np.ndarray | None
    ) -> PlanRecord:
        """The plan of one live sample (the closed loop): `frames` (Q + 1,) oldest first with
        their validity, `images` (Q + 1, 6, 3, H, W) prepared as the Dataset prepares them (None
        without cameras), through the Dataset's own `make_item`."""
        from ppad_opt.data.batch import collate
        from ppad_opt.data.dataset import make_item

        batch = collate([make_item(frames, queue_valid, self.data_config, images)])
        return next(self._records(batch))

    def _records(self, batch: Any) -> Iterator[PlanRecord]:
        """One PlanRecord per sample of a batch (the plan of its command, all three plans,
        and the network's agents and map where it has them)."""
        plans, preds = self._forward(batch)
        commands = batch.command.tolist()
        agents = vectors = None
        if preds is not None:
            agents, vectors = _numpy_fields(preds.agents), _numpy_fields(preds.map)
        for b, token in enumerate(batch.sample_token):
            command = Command(int(commands[b]))
            yield PlanRecord(
                sample_token=token,
                command=command,
                ego_plan=plans[b, command].copy(),
                ego_plans_per_command=plans[b].copy(),
                agent_forecasts=None if agents is None else _forecasts(agents, b),
                map_vectors=None if vectors is None else _map_vectors(vectors, b),
            )


_AGENT_FIELDS = ("center", "size_wlh", "yaw", "velocity", "label", "score", "valid",
                 "modes_xy", "mode_probs")  # fmt: skip
_MAP_FIELDS = ("points", "label", "score", "valid")


def _numpy_fields(group: Any) -> dict[str, np.ndarray]:
    """The tensors of a `learned.models.predictions` AgentPredictions / MapPredictions as numpy
    (float64, labels int64, masks bool), batch first."""
    import torch

    names = _MAP_FIELDS if hasattr(group, "points") else _AGENT_FIELDS
    out: dict[str, np.ndarray] = {}
    for name in names:
        t = getattr(group, name).detach().cpu()
        dtype = {"label": torch.int64, "valid": torch.bool}.get(name, torch.float64)
        out[name] = t.to(dtype).numpy()
    return out


def _forecasts(agents: dict[str, np.ndarray], b: int) -> AgentForecasts:
    """Sample `b`'s valid agents (slot order) as `AgentForecasts` (scores = mode probs)."""
    keep = agents["valid"][b]
    a = {k: v[b][keep] for k, v in agents.items() if k != "valid"}
    return AgentForecasts(
        center_m=a["center"], size_wlh_m=a["size_wlh"], yaw_rad=a["yaw"], label=a["label"],
        modes_xy=a["modes_xy"], scores=a["mode_probs"], velocity_mps=a["velocity"],
        detection_score=a["score"],
    )  # fmt: skip


def _map_vectors(vectors: dict[str, np.ndarray], b: int) -> MapVectors:
    """Sample `b`'s valid map elements (slot order) as `MapVectors`."""
    keep = vectors["valid"][b]
    return MapVectors(
        points_m=vectors["points"][b][keep], label=vectors["label"][b][keep],
        score=vectors["score"][b][keep],
    )  # fmt: skip
