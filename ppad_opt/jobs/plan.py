"""`plan`: run a planner over every sample of a cache and write the plans file.

The plans file (`ppad_opt.plans.format`) starts with a header naming the planner, its checkpoint and
config hashes, the cache's dataset fingerprint and the planner's flags; then one record per
cache sample, in cache order.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from ppad_opt.plans.format import PlanRecord, PlansHeader, dataset_fingerprint, write_plans

if TYPE_CHECKING:
    from ppad_opt.data.cache import Cache
    from ppad_opt.planners.base import Planner

__all__ = ["plan", "plans_header"]


def plans_header(cache: Cache, planner: Planner) -> PlansHeader:
    """The header of `planner`'s plans on `cache`."""
    return PlansHeader(
        producer=planner.producer(),
        dataset=dataset_fingerprint(cache.manifest),
        flags=planner.flags,
    )


def plan(cache: Cache, planner: Planner, out_path: str | Path, progress: bool = True) -> Path:
    """Plan every sample of `cache` with `planner` and write the plans to `out_path`
    (atomically; JSON Lines, header first). Returns the path.

    Raises ValueError if the planner returns a record for another sample than asked.
    """
    header = plans_header(cache, planner)
    indices = range(len(cache))
    records: list[PlanRecord] = []
    stream = planner.plan_cache(cache, indices)
    bar = tqdm(stream, total=len(cache), desc=f"plan {planner.name}", unit="sample",
               disable=not progress)  # fmt: skip
    for i, record in zip(indices, bar, strict=True):
        if record.sample_token != cache.tokens[i]:
            raise ValueError(
                f"planner {planner.name!r} returned sample {record.sample_token!r} for "
                f"sample {i} ({cache.tokens[i]!r})"
            )
        records.append(record)
    return write_plans(out_path, header, records)
