"""`ppad refine`: refine the plans of a plans file with the OSQP layer and write them back.

This is where the core composes the two engines' worlds: a `PlanRecord` (from any planner)
plus its cache `SampleRecord` become a `refine.RefineInput`; the `RefineResult` goes back
into the plans file as `ego_plan_refined` + `refine_status` (+ `refined_knots`, the accepted
trajectory at the knots with its states), and every number of the solve
into a per-sample CSV next to it. Obstacles are the plans file's own agent forecasts
(`predicted`, what a planner would see) or the ground-truth agent futures (`gt`, for
testing); road boundaries come from the cache's map vectors. With `skip_invalid` the samples
that fail `validate_plans` are dropped (not written) and counted, as `ppad eval` does.
"""

import csv
import io
import itertools
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from ppad_opt.atomic import atomic_write_text
from ppad_opt.data.cache import Cache
from ppad_opt.metrics.refine_effect import status_kind
from ppad_opt.plans.format import PlanRecord, PlansError, RefinedKnots, read_plans, write_plans
from ppad_opt.plans.validation import validate_plans
from ppad_opt.refine_status import FALLBACK_PREFIX
from ppad_opt.types import MapClass, SampleRecord
from refine.config import RefineConfig
from refine.factory import make_refiner
from refine.inputs import RefineInput
from refine.result import ExactCollisions, RefineResult

Obstacles = Literal["predicted", "gt"]


@dataclass(frozen=True)
class RefineRunSummary:
    """What `refine_plans` did: samples refined, their statuses as the plans file holds them
    (`status_kind` of each `refine_status`, the keys `ppad eval` counts), fallbacks, per-sample
    times, and the samples `skip_invalid` dropped (skipped, "field: kind" -> count)."""

    samples: int
    status_counts: dict[str, int]
    fallbacks: int
    median_ms: float
    p95_ms: float
    wall_s: float
    plans_path: Path
    report_path: Path
    skipped: int = 0
    skipped_reasons: dict[str, int] = field(default_factory=dict)

    @property
    def fallback_rate(self) -> float:
        return self.fallbacks / max(self.samples, 1)


def _heading(xy: np.ndarray, first: np.ndarray) -> np.ndarray:
    """(..., T) headings of the segments of xy (..., T, 2), starting from `first` (...,),
    held where a segment is shorter than 0.2 m."""
    out = np.empty(xy.shape[:-1])
    prev_yaw = np.asarray(first, dtype=float)
    prev_xy = xy[..., 0, :]
    out[..., 0] = prev_yaw
    for k in range(1, xy.shape[-2]):
        d = xy[..., k, :] - prev_xy
        moving = np.hypot(d[..., 0], d[..., 1]) > 0.2
        prev_yaw = np.where(moving, np.arctan2(d[..., 1], d[..., 0]), prev_yaw)
        prev_xy = np.where(moving[..., None], xy[..., k, :], prev_xy)
        out[..., k] = prev_yaw
    return out


def refine_input(record: SampleRecord, plan: PlanRecord, obstacles: Obstacles) -> RefineInput:
    """The refinement problem of one sample (planning frame, metres). With predicted obstacles
    a mode's score is its probability times the agent's detection score when the plans carry
    one, so `agent_score_threshold` also drops unlikely detections."""
    state = record.ego_state
    boundaries = record.map_vectors.points_m[record.map_vectors.label == MapClass.BOUNDARY]
    common = {
        "plan_xy": plan.ego_plan,
        "ego_velocity_mps": state.velocity_mps,
        "ego_accel_mps2": state.accel_mps2,
        "boundaries_xy": boundaries.reshape(-1, boundaries.shape[1] if len(boundaries) else 2, 2),
        "sample_token": record.sample_token,
    }
    if obstacles == "gt":
        agents, futures = record.agents, record.agent_futures
        xy = np.where(futures.valid[..., None], futures.xy, np.nan)
        return RefineInput(
            agent_xy=xy[:, None],
            agent_yaw_rad=np.where(futures.valid, futures.yaw_rad, np.nan)[:, None],
            agent_size_lw_m=agents.size_wlh_m[:, [1, 0]],
            agent_scores=np.ones((len(agents), 1)),
            agent_current_xy=agents.center_m[:, :2],
            agent_current_yaw_rad=agents.yaw_rad,
            **common,
        )
    fc = plan.agent_forecasts
    if fc is None or len(fc.center_m) == 0:
        return RefineInput(**common)
    a, m = fc.modes_xy.shape[:2]
    start = np.broadcast_to(fc.center_m[:, None, None, :2], (a, m, 1, 2))
    path = np.concatenate([start, fc.modes_xy], axis=2)
    yaw = _heading(path, np.repeat(fc.yaw_rad[:, None], m, 1))
    scores = fc.scores
    if fc.detection_score is not None:  # P(agent exists) x P(mode): weak detections drop out
        scores = scores * fc.detection_score[:, None]
    return RefineInput(
        agent_xy=fc.modes_xy,
        agent_yaw_rad=yaw[..., 1:],
        agent_size_lw_m=fc.size_wlh_m[:, [1, 0]],
        agent_scores=scores,
        agent_current_xy=fc.center_m[:, :2],
        agent_current_yaw_rad=fc.yaw_rad,
        **common,
    )


REPORT_FIELDS = (
    "sample_token", "found", "status", "fallback_reason", "scp_passes", "iterations",
    "rescued_passes", "refine_ms", "build_ms", "solve_ms", "objective", "slack_used_m",
    "max_hard_row_violation",
    "kinematic_violation_before", "kinematic_violation_after", "collision_knots_before",
    "collision_knots_after", "boundary_knots_before", "boundary_knots_after",
    "fcl_hit_knots_before", "fcl_hit_knots_after", "fcl_swept_intervals_before",
    "fcl_swept_intervals_after", "fcl_min_distance_m_before", "fcl_min_distance_m_after",
    "l2_shift_m",
)  # fmt: skip


def _fcl_fields(prefix: str, e: ExactCollisions | None) -> dict[str, object]:
    nan = float("nan")
    return {
        f"fcl_hit_knots_{prefix}": -1 if e is None else e.hit_knots,
        f"fcl_swept_intervals_{prefix}": -1 if e is None else e.swept_intervals,
        f"fcl_min_distance_m_{prefix}": nan if e is None else round(e.min_distance_m, 4),
    }


def _report_row(token: str, r: RefineResult, plan: np.ndarray) -> dict[str, object]:
    kin_b, kin_a = r.violations_before.kinematics, r.violations_after.kinematics
    shift = float(np.linalg.norm(r.plan_xy - plan, axis=-1).mean())
    return {
        "sample_token": token,
        "found": int(r.found),
        "status": r.status,
        "fallback_reason": r.fallback_reason or "",
        "scp_passes": r.scp_passes,
        "iterations": r.iterations,
        "rescued_passes": r.rescued_passes,
        "refine_ms": round(1e3 * r.total_time_s, 4),
        "build_ms": round(1e3 * r.build_time_s, 4),
        "solve_ms": round(1e3 * r.solve_time_s, 4),
        "objective": r.objective,
        "slack_used_m": r.slack_used,
        "max_hard_row_violation": r.max_hard_row_violation,
        "kinematic_violation_before": int(bool(kin_b and kin_b.any_violation)),
        "kinematic_violation_after": int(bool(kin_a and kin_a.any_violation)),
        "collision_knots_before": r.violations_before.collision_knots,
        "collision_knots_after": r.violations_after.collision_knots,
        "boundary_knots_before": r.violations_before.boundary_knots,
        "boundary_knots_after": r.violations_after.boundary_knots,
        **_fcl_fields("before", r.violations_before.exact),
        **_fcl_fields("after", r.violations_after.exact),
        "l2_shift_m": round(shift, 6),
    }


def _status(r: RefineResult) -> str:
    """The plans file's `refine_status`: the accepted status, or `fallback: <reason>`."""
    return r.status if r.found else f"{FALLBACK_PREFIX}{r.fallback_reason}"


def _knots(r: RefineResult) -> RefinedKnots | None:
    """The accepted trajectory at the refiner's knots (None on fallback: the raw plan)."""
    if not r.found:
        return None
    dt = float(r.t_s[1] - r.t_s[0])
    return RefinedKnots(dt, r.xy, r.velocity_mps, r.accel_mps2)


def _refine_chunk(args: tuple[list[RefineInput], RefineConfig]) -> list[RefineResult]:
    """One worker's share, with its own persistent solver."""
    inputs, cfg = args
    refiner = make_refiner(cfg)
    return [replace(refiner.refine(inp), problem=None) for inp in inputs]


def _ignore_interrupts() -> None:
    """Pool worker initializer: Ctrl-C is the parent's to handle (it terminates the pool), so
    the workers print no traceback of their own."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def refine_all(
    inputs: Sequence[RefineInput], cfg: RefineConfig, workers: int = 1, progress: bool = True
) -> list[RefineResult]:
    """Refine every input, in order; `workers` > 1 splits them into contiguous chunks solved
    by that many processes (spawned; each keeps its own warm-started solver)."""
    if workers <= 1:
        refiner = make_refiner(cfg)
        it = tqdm(inputs, desc="refine", unit="sample", disable=not progress)
        return [replace(refiner.refine(inp), problem=None) for inp in it]
    import multiprocessing as mp

    bounds = np.linspace(0, len(inputs), workers + 1).astype(int)
    chunks = [(list(inputs[a:b]), cfg) for a, b in itertools.pairwise(bounds)]
    with mp.get_context("spawn").Pool(workers, initializer=_ignore_interrupts) as pool:
        parts = pool.map(_refine_chunk, chunks)
    return [r for part in parts for r in part]


def refine_plans(
    cache: Cache,
    plans_in: str | Path,
    out: str | Path,
    cfg: RefineConfig,
    obstacles: Obstacles = "predicted",
    workers: int = 1,
    progress: bool = True,
    skip_invalid: bool = False,
    skip_flag: str | None = None,
) -> RefineRunSummary:
    """Refine every plan of `plans_in` (validated against `cache`) and write `out` (the same
    plans with `ego_plan_refined` and `refine_status`) plus `<out>.refine.csv`.

    Raises PlansError for plans that do not fit the cache (the message suggests `skip_flag`
    when the caller has one); with `skip_invalid` the bad samples are left out of `out` and
    counted in the summary instead."""
    header, records = read_plans(plans_in)
    valid = validate_plans(header, records, cache, skip_invalid=skip_invalid, skip_flag=skip_flag)
    if not valid.indices:
        raise PlansError(
            f"{plans_in}: no valid plans to refine ({valid.skipped} samples skipped: "
            f"{valid.skipped_reasons})",
            valid.problems,
        )
    by_token = {r.sample_token: r for r in valid.records}
    tokens = [cache.tokens[i] for i in valid.indices]
    inputs = [refine_input(cache.record(i), by_token[t], obstacles)
              for i, t in zip(valid.indices, tokens, strict=True)]  # fmt: skip
    t0 = time.perf_counter()
    results = refine_all(inputs, replace(cfg, fcl_report=True), workers, progress)
    wall = time.perf_counter() - t0
    refined = [
        replace(by_token[t], ego_plan_refined=r.plan_xy, refine_status=_status(r),
                refined_knots=_knots(r))
        for t, r in zip(tokens, results, strict=True)
    ]  # fmt: skip
    out = Path(out)
    write_plans(out, header, refined)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=REPORT_FIELDS)
    writer.writeheader()
    for t, r in zip(tokens, results, strict=True):
        writer.writerow(_report_row(t, r, by_token[t].ego_plan))
    report = out.with_suffix(".refine.csv")
    atomic_write_text(report, buf.getvalue())
    ms = np.array([1e3 * r.total_time_s for r in results]) if results else np.zeros(1)
    return RefineRunSummary(
        samples=len(results),
        status_counts=dict(sorted(Counter(status_kind(_status(r)) for r in results).items())),
        fallbacks=sum(not r.found for r in results),
        median_ms=float(np.median(ms)),
        p95_ms=float(np.percentile(ms, 95)),
        wall_s=wall,
        plans_path=out,
        report_path=report,
        skipped=valid.skipped,
        skipped_reasons=valid.skipped_reasons,
    )
