"""The one planner interface of `ppad plan`, and the base class of per-record planners.

A planner turns cache samples into `PlanRecord`s (absolute waypoints in the planning frame,
x right / y forward [m], T steps at 0.5 s) and says, through `flags` and `producer`, what it
used, so the plans header and metrics.json can label the numbers.
"""

from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

from ppad_opt.config import to_dict
from ppad_opt.plans.format import PlanFlags, PlanRecord, Producer
from ppad_opt.types import SampleRecord

if TYPE_CHECKING:
    from ppad_opt.data.cache import Cache

__all__ = ["Planner", "RecordPlanner"]


@runtime_checkable
class Planner(Protocol):
    """Anything `ppad_opt.jobs.plan.plan` can run.

    name: the planner's name in tables and headers; flags: what it uses (ego status, which
    command); producer(): the header's producer block (name, checkpoint and config hashes);
    plan_cache(cache, indices): one PlanRecord per index, in the order given.
    """

    @property
    def name(self) -> str: ...

    @property
    def flags(self) -> PlanFlags: ...

    def producer(self) -> Producer: ...

    def plan_cache(self, cache: Cache, indices: Sequence[int]) -> Iterator[PlanRecord]: ...


@dataclass(frozen=True)
class RecordPlanner(ABC):
    """A planner that sees one `SampleRecord` at a time; its fields are its whole config.

    steps: waypoints per plan (T); dt_s: time between waypoints [s] (step k at (k + 1) dt_s).
    """

    name: ClassVar[str]
    flags: ClassVar[PlanFlags]

    steps: int = 6
    dt_s: float = 0.5

    def __post_init__(self) -> None:
        if self.steps < 1 or not self.dt_s > 0:
            raise ValueError(f"{self.name}: steps >= 1 and dt_s > 0, got {self.steps}, {self.dt_s}")

    @abstractmethod
    def plan(self, record: SampleRecord) -> PlanRecord:
        """The plan of one sample (ego_plan (T, 2) [m], planning frame)."""

    def producer(self) -> Producer:
        """Planner name and the hash of its name and fields; no checkpoint."""
        canonical = json.dumps({"planner": self.name, **to_dict(self)}, sort_keys=True)
        digest = hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:12]
        return Producer(planner=self.name, config_hash=digest)

    def plan_cache(self, cache: Cache, indices: Sequence[int]) -> Iterator[PlanRecord]:
        """`plan` on each cache sample of `indices`, in order."""
        for i in indices:
            yield self.plan(cache.record(int(i)))
