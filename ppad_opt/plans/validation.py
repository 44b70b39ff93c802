"""`validate_plans`: does a plans file hold one valid plan for every sample of a cache?

Checked: the dataset fingerprint (always fatal), missing samples, unknown and duplicate tokens,
array shapes (T from the cache's `ConvertConfig.future_steps`; agent forecasts and map vectors
consistent among their fields, labels within their enums, scores in [0, 1]), numbers (a string
"1.0" is not one), NaN/inf, the plausibility bounds of `ppad_opt.plans.bounds` (positions
within 1 km of the ego, ego plan steps under 100 m/s, forecast boxes of positive size), the
command (under `command_source: gt` it must be the cache's GT command), refined plans present
either in all records or in none, each with a `refine_status` of the refiner's
(`ppad_opt.refine_status`). Every problem names the sample token and the field; with
`skip_invalid` the bad samples are dropped and counted, so metrics never silently average over
garbage.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Any

import numpy as np

from ppad_opt.plans.bounds import box_size_problems, position_problems, step_speed_problems
from ppad_opt.plans.format import (
    PLAN_STEP_S,
    AgentForecasts,
    MapVectors,
    PlanRecord,
    PlansError,
    PlansHeader,
    Problem,
    RefinedKnots,
    dataset_fingerprint,
)
from ppad_opt.plans.parts import non_number
from ppad_opt.refine_status import status_problem
from ppad_opt.types import Command, DetectionClass, MapClass

if TYPE_CHECKING:
    from ppad_opt.data.cache import Cache

__all__ = ["ValidationReport", "record_problems", "validate_plans"]


@dataclass(frozen=True)
class ValidationReport:
    """The records that passed `validate_plans`, aligned with their cache sample indices.

    indices: ascending cache sample indices evaluated; records: their plans (same order);
    skipped: cache samples not evaluated (missing or invalid plans, `skip_invalid` only);
    skipped_reasons: "field: kind" -> number of skipped cache samples (each counted once, by
    its first problem); ignored_records: records whose token the cache does not hold;
    problems: everything found; has_refined: the records carry refined plans.
    """

    indices: tuple[int, ...]
    records: tuple[PlanRecord, ...]
    skipped: int
    skipped_reasons: dict[str, int]
    ignored_records: int
    problems: tuple[Problem, ...]
    has_refined: bool


def _array_problems(token: str, name: str, value: Any, shape: tuple[int, ...]) -> list[Problem]:
    arr = np.asarray(value)
    if arr.dtype == object or arr.dtype.kind not in "iuf":
        what = non_number(arr.item()) if arr.dtype == object and arr.ndim == 0 else None
        if what:  # a string (or a bool) where a number belongs: never converted
            return [Problem(token, name, f"not a numeric array: {what}", "not_number")]
        return [Problem(token, name, "not a numeric array", "shape")]
    # no rows (a sample without agents or map elements): the trailing sizes are not stored
    empty = arr.size == 0 and shape[0] == 0 and arr.ndim == len(shape)
    if arr.shape != shape and not empty:
        return [Problem(token, name, f"expected shape {shape}, got {arr.shape}", "shape")]
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        return [Problem(token, name, f"non-finite value at index {bad}", "non_finite")]
    return []


def _label_problems(token: str, name: str, value: Any, enum: type[IntEnum]) -> list[Problem]:
    """A label array whose shape passed: integers within `enum`."""
    arr = np.asarray(value)
    bad = (arr != np.round(arr)) | (arr < 0) | (arr >= len(enum))
    if bad.any():
        i = np.argwhere(bad)[0].tolist()
        reason = f"{arr[tuple(i)]!r} at index {i} is not a {enum.__name__} (0..{len(enum) - 1})"
        return [Problem(token, name, reason, "label")]
    return []


def _score_problems(token: str, name: str, value: Any) -> list[Problem]:
    """A finite score array whose shape passed: within [0, 1]."""
    arr = np.asarray(value)
    bad = (arr < 0) | (arr > 1)
    if bad.any():
        i = np.argwhere(bad)[0].tolist()
        return [Problem(token, name, f"{arr[tuple(i)]!r} at index {i} not in [0, 1]", "range")]
    return []


def _group_problems(
    token: str,
    group: str,
    obj: Any,
    want: dict[str, tuple[int, ...]],
    label: type[IntEnum],
    scores: tuple[str, ...],
) -> list[Problem]:
    """Shapes and finiteness of the fields `want` of `obj` (None fields are optional and
    skipped), then the `label` enum and the [0, 1] range of `scores` where those passed."""
    out: list[Problem] = []
    for name, shape in want.items():
        value = getattr(obj, name)
        if value is None:
            continue
        found = _array_problems(token, f"{group}.{name}", value, shape)
        out += found
        if not found and name == "label":
            out += _label_problems(token, f"{group}.{name}", value, label)
        elif not found and name in scores:
            out += _score_problems(token, f"{group}.{name}", value)
    return out


def _plan_problems(token: str, name: str, value: Any, shape: tuple[int, ...]) -> list[Problem]:
    """An ego plan (..., T, 2) [m] at 0.5 s: shape, finiteness, then the plausibility bounds."""
    found = _array_problems(token, name, value, shape)
    if found:
        return found
    xy = np.asarray(value, dtype=np.float64)
    return position_problems(token, name, xy) or step_speed_problems(
        token, name, xy, PLAN_STEP_S, from_origin=True
    )


def _forecast_problems(token: str, f: AgentForecasts, steps: int) -> list[Problem]:
    a = np.asarray(f.modes_xy).shape[0] if np.asarray(f.modes_xy).ndim == 4 else 0
    m = np.asarray(f.modes_xy).shape[1] if a else 0
    want = {
        "center_m": (a, 3), "size_wlh_m": (a, 3), "yaw_rad": (a,), "label": (a,),
        "modes_xy": (a, m, steps, 2), "scores": (a, m), "velocity_mps": (a, 2),
        "detection_score": (a,),
    }  # fmt: skip
    g = "agent_forecasts"
    out = _group_problems(token, g, f, want, DetectionClass, ("detection_score",))
    failed = {p.field for p in out}
    if f"{g}.center_m" not in failed:
        out += position_problems(token, f"{g}.center_m", np.asarray(f.center_m)[..., :2])
    if f"{g}.modes_xy" not in failed:
        out += position_problems(token, f"{g}.modes_xy", f.modes_xy)
    if f"{g}.size_wlh_m" not in failed:
        out += box_size_problems(token, f"{g}.size_wlh_m", f.size_wlh_m)
    return out


def _map_problems(token: str, v: MapVectors) -> list[Problem]:
    points = np.asarray(v.points_m)
    m = points.shape[0] if points.ndim == 3 else 0
    p = points.shape[1] if m else 0
    out = _group_problems(
        token, "map_vectors", v, {"points_m": (m, p, 2), "label": (m,), "score": (m,)},
        MapClass, ("score",),
    )  # fmt: skip
    if m and p < 2:
        out.append(
            Problem(token, "map_vectors.points_m", f"{p} point(s) per element, need 2", "shape")
        )
    if not any(q.field == "map_vectors.points_m" for q in out):
        out += position_problems(token, "map_vectors.points_m", points)
    return out


def _knot_problems(token: str, k: RefinedKnots, steps: int) -> list[Problem]:
    """Knots covering the T steps of 0.5 s from t = 0 (K = T * 0.5 / knot_dt_s + 1), finite."""
    dt = k.knot_dt_s
    if not (np.isfinite(dt) and dt > 0):
        return [Problem(token, "refined_knots.knot_dt_s", f"expected > 0, got {dt!r}", "range")]
    n = round(steps * PLAN_STEP_S / dt) + 1
    out = _group_problems(
        token, "refined_knots", k,
        {"xy": (n, 2), "velocity_mps": (n, 2), "accel_mps2": (n, 2)}, MapClass, (),
    )  # fmt: skip
    if not any(q.field == "refined_knots.xy" for q in out):
        xy = np.asarray(k.xy, dtype=np.float64)
        out += position_problems(token, "refined_knots.xy", xy) or step_speed_problems(
            token, "refined_knots.xy", xy, dt, from_origin=False
        )
    return out


def record_problems(
    record: PlanRecord, steps: int, cache_command: Command | None, refined_expected: bool
) -> list[Problem]:
    """Everything wrong with one record: shapes (T = `steps`), non-numbers, non-finite values,
    the plausibility bounds (`ppad_opt.plans.bounds`), labels and scores of the agent
    forecasts and map vectors, a command other than `cache_command` (when given: the plans
    claim the GT command), a refined plan missing where other records have one, a
    `refine_status` that is not the refiner's, a refined plan without one."""
    t = record.sample_token
    out = _plan_problems(t, "ego_plan", record.ego_plan, (steps, 2))
    if record.ego_plans_per_command is not None:
        shape = (len(Command), steps, 2)
        out += _plan_problems(t, "ego_plans_per_command", record.ego_plans_per_command, shape)
    if record.ego_plan_refined is not None:
        out += _plan_problems(t, "ego_plan_refined", record.ego_plan_refined, (steps, 2))
    elif refined_expected:
        out.append(Problem(t, "ego_plan_refined", "missing (other records have one)", "missing"))
    out += _status_problems(t, record)
    if record.refined_knots is not None:
        if record.ego_plan_refined is None:
            out.append(Problem(t, "refined_knots", "without ego_plan_refined", "missing"))
        out += _knot_problems(t, record.refined_knots, steps)
    if record.agent_forecasts is not None:
        out += _forecast_problems(t, record.agent_forecasts, steps)
    if record.map_vectors is not None:
        out += _map_problems(t, record.map_vectors)
    if cache_command is not None and record.command != cache_command:
        reason = f"{record.command.name} but the GT command is {cache_command.name}"
        out.append(Problem(t, "command", reason, "command"))
    return out


def _status_problems(token: str, record: PlanRecord) -> list[Problem]:
    """A `refine_status` the refiner does not write, or a refined plan without one."""
    status = record.refine_status
    if status is None:
        return [Problem(token, "refine_status", "missing (ego_plan_refined needs one)",
                        "missing")] if record.ego_plan_refined is not None else []  # fmt: skip
    why = status_problem(status)
    return [] if why is None else [Problem(token, "refine_status", why, "status")]


def _summary(problems: Sequence[Problem], skip_flag: str | None, examples: int = 6) -> str:
    """Counts per "field: kind" and the first problem of each kind (then more, up to
    `examples` in all), so a message about one bad sample is not drowned by another kind;
    then how to drop them, when the command has a `skip_flag`."""
    counts: dict[str, int] = {}
    first: dict[str, Problem] = {}
    for p in problems:
        key = f"{p.field}: {p.kind}"
        counts[key] = counts.get(key, 0) + 1
        first.setdefault(key, p)
    shown = list(first.values())[:examples]
    shown += [p for p in problems if p not in shown][: max(examples - len(shown), 0)]
    kinds = ", ".join(f"{k} x{n}" for k, n in counts.items())
    more = f" (and {len(problems) - len(shown)} more)" if len(problems) > len(shown) else ""
    hint = f"; pass {skip_flag} to drop and count those samples" if skip_flag else ""
    return (
        f"{len(problems)} problems in the plans ({kinds}): "
        f"{'; '.join(str(p) for p in shown)}{more}{hint}"
    )


def validate_plans(
    header: PlansHeader,
    records: Sequence[PlanRecord],
    cache: Cache,
    skip_invalid: bool = False,
    skip_flag: str | None = "--skip-invalid",
) -> ValidationReport:
    """Check plans against `cache`: one valid record per cache sample, from this dataset.

    Always raises PlansError for a fingerprint of another dataset. For missing samples,
    unknown or duplicate tokens, any problem of `record_problems`, raises PlansError naming
    the sample tokens and fields (and suggesting `skip_flag`, the calling command's flag for
    `skip_invalid`; None: no suggestion), unless `skip_invalid`: then those samples are
    dropped and counted in the report.
    """
    mine = dataset_fingerprint(cache.manifest)
    if header.dataset != mine:
        raise PlansError(
            f"field 'dataset': the plans were made for {header.dataset}, the cache is {mine}",
            [Problem("*", "dataset", "fingerprint mismatch", "dataset")],
        )
    steps = cache.convert_config.future_steps
    gt_command = header.flags.command_source == "gt"
    refined_expected = any(r.ego_plan_refined is not None for r in records)
    counts: dict[str, int] = {}
    for r in records:
        counts[r.sample_token] = counts.get(r.sample_token, 0) + 1
    problems: list[Problem] = []
    first_problem: dict[int, Problem] = {}
    good: dict[int, PlanRecord] = {}
    ignored = 0
    for r in records:
        token = r.sample_token
        if token not in cache:
            problems.append(Problem(token, "sample_token", "not a sample of the cache", "unknown"))
            ignored += 1
            continue
        i = cache.index_of(token)
        if counts[token] > 1:
            if i not in first_problem:
                p = Problem(token, "sample_token", f"appears {counts[token]} times", "duplicate")
                problems.append(p)
                first_problem[i] = p
            continue
        cmd = Command(int(cache.command[i])) if gt_command else None
        found = record_problems(r, steps, cmd, refined_expected)
        if found:
            problems += found
            first_problem[i] = found[0]
        else:
            good[i] = r
    for i, token in enumerate(cache.tokens):
        if token not in counts:
            p = Problem(token, "sample_token", "in the cache but not in the plans", "missing")
            problems.append(p)
            first_problem[i] = p
    if problems and not skip_invalid:
        raise PlansError(_summary(problems, skip_flag), problems)
    reasons: dict[str, int] = {}
    for p in first_problem.values():
        key = f"{p.field}: {p.kind}"
        reasons[key] = reasons.get(key, 0) + 1
    indices = tuple(sorted(good))
    return ValidationReport(
        indices=indices,
        records=tuple(good[i] for i in indices),
        skipped=len(first_problem),
        skipped_reasons=dict(sorted(reasons.items())),
        ignored_records=ignored,
        problems=tuple(problems),
        has_refined=refined_expected,
    )
