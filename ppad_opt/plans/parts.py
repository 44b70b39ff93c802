"""The parts of a plans record beyond the ego plan, and the JSON array helpers they share.

`AgentForecasts` and `MapVectors` are the producer's perception; `RefinedKnots` is the refined
trajectory as the refiner committed to it: its knots every `knot_dt_s` with velocity and
acceleration, so the kinematic checks of `ppad eval` read the trajectory the refiner checked
instead of a spline through its 0.5 s samples. `Problem` / `PlansError` are what reading and
validation report. Layout and versioning: `ppad_opt.plans.format`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "AgentForecasts",
    "MapVectors",
    "PlansError",
    "Problem",
    "RefinedKnots",
    "array_value",
    "jsonable",
    "non_number",
    "parse_part",
]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a plans file: which sample, which field, and what."""

    sample_token: str
    field: str
    reason: str
    kind: str  # short category for counting: missing | unknown | duplicate | shape | ...

    def __str__(self) -> str:
        return f"sample {self.sample_token!r}, field {self.field!r}: {self.reason}"


class PlansError(ValueError):
    """A plans file that cannot be read or does not match the cache; names sample and field."""

    def __init__(self, message: str, problems: Sequence[Problem] = ()) -> None:
        super().__init__(message)
        self.problems: tuple[Problem, ...] = tuple(problems)


@dataclass(frozen=True)
class AgentForecasts:
    """Forecasts of A agents with M modes over T steps, planning frame.

    center_m: (A, 3) [m]; size_wlh_m: (A, 3) width, length, height [m]; yaw_rad: (A,);
    label: (A,) int `DetectionClass`; modes_xy: (A, M, T, 2) absolute positions [m];
    scores: (A, M) mode probabilities (or logits, as the producer documents); optional:
    velocity_mps (A, 2) [m/s] the current box velocity, detection_score (A,) the detection
    confidence in [0, 1] (1 for ground-truth agents). None fields are not written.
    """

    center_m: np.ndarray
    size_wlh_m: np.ndarray
    yaw_rad: np.ndarray
    label: np.ndarray
    modes_xy: np.ndarray
    scores: np.ndarray
    velocity_mps: np.ndarray | None = None
    detection_score: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return _fields_dict(self)


@dataclass(frozen=True)
class MapVectors:
    """M map polylines of P points, planning frame (what the producer perceived).

    points_m: (M, P, 2) [m] ordered along each element; label: (M,) int `MapClass`; score:
    (M,) class confidence in [0, 1] (1 for ground-truth elements).
    """

    points_m: np.ndarray
    label: np.ndarray
    score: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return _fields_dict(self)


def _fields_dict(obj: Any) -> dict[str, Any]:
    """The dataclass `obj`'s array fields as JSON values, None fields left out."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is not None:
            out[f.name] = jsonable(value)
    return out


@dataclass(frozen=True)
class RefinedKnots:
    """The refined trajectory at the refiner's knots, planning frame.

    knot_dt_s: [s] knot spacing; xy: (K, 2) [m] positions at t = 0, knot_dt_s, ... (xy[0] is
    the ego, (0, 0)); velocity_mps, accel_mps2: (K, 2) [m/s], [m/s^2] the piecewise-jerk
    states. Written only for accepted solutions: on fallback the refined plan is the raw one.
    """

    knot_dt_s: float
    xy: np.ndarray
    velocity_mps: np.ndarray
    accel_mps2: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return _fields_dict(self)


def jsonable(arr: np.ndarray) -> Any:
    """Nested lists of a numeric array, non-finite values as None (strict JSON)."""
    a = np.asarray(arr)
    if a.dtype == object:
        return a.tolist() if a.ndim else a.item()
    if a.dtype.kind in "iub":
        return a.tolist()
    a = a.astype(np.float64)
    if np.isfinite(a).all():
        return a.tolist()
    obj = a.astype(object)
    obj[~np.isfinite(a)] = None
    return obj.tolist()


def _is_number(leaf: Any) -> bool:
    """A JSON number (an int or a float; a bool or a string is not one)."""
    return isinstance(leaf, int | float | np.integer | np.floating) and not isinstance(
        leaf, bool | np.bool_
    )


def non_number(value: Any) -> str | None:
    """The first leaf of the nested lists `value` that is neither a number nor None, said with
    its index (`"'1.0' at index [0, 1] is a str, not a number"`), or None when there is none."""
    stack: list[tuple[Any, tuple[int, ...]]] = [(value, ())]
    while stack:
        item, at = stack.pop()
        if isinstance(item, list | tuple):
            stack += [(x, (*at, i)) for i, x in reversed(list(enumerate(item)))]
        elif item is not None and not _is_number(item):
            return f"{item!r} at index {list(at)} is a {type(item).__name__}, not a number"
    return None


def _holder(value: Any) -> np.ndarray:
    holder = np.empty((), dtype=object)
    holder[()] = value
    return holder


def array_value(value: Any, dtype: type = np.float64) -> np.ndarray:
    """`value` as a numeric array (None -> NaN); anything else (a string or a bool where a
    number belongs, ragged lists) as a 0-d object array holding it, which validation reports:
    a string "1.0" is never read as the number 1.0."""
    try:
        probe = np.asarray(value)
        if probe.dtype.kind in "iuf":
            to_int = np.issubdtype(dtype, np.integer) and probe.dtype.kind == "f"
            if to_int and not np.array_equal(probe, np.round(probe)):
                return probe  # a label 1.5 stays 1.5, for validation to name
            return probe.astype(dtype, copy=False)
        if probe.dtype.kind == "O" and non_number(value) is None:  # numbers and None (NaN)
            return np.asarray(value, dtype=dtype)
    except (ValueError, TypeError):
        pass
    return _holder(value)


# trailing shape of each array field when it has no rows ([] in JSON reads as shape (0,))
_EMPTY_TAIL: dict[str, tuple[int, ...]] = {
    "center_m": (3,), "size_wlh_m": (3,), "yaw_rad": (), "label": (), "modes_xy": (0, 0, 2),
    "scores": (0,), "velocity_mps": (2,), "detection_score": (), "points_m": (0, 2),
    "score": (), "xy": (2,), "accel_mps2": (2,),
}  # fmt: skip


def _parse_fields(cls: type, field: str, data: Any, token: str, source: str) -> dict[str, Any]:
    """The arrays of the dataclass `cls` (a record part) stored under record
    field `field`: every required key, any optional one (missing or null -> None), no other;
    `label` as int64, the rest float64 (a null required value as NaN, for validation to
    report), a field without rows as a (0, ...) array."""
    fields = dataclasses.fields(cls)
    required = {f.name for f in fields if f.default is dataclasses.MISSING}
    names = [f.name for f in fields]
    if not isinstance(data, dict) or not required <= set(data) or not set(data) <= set(names):
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise PlansError(
            f"{source}: sample {token!r}, field {field!r}: expected keys {sorted(required)} "
            f"(optional {sorted(set(names) - required)}), got {got}",
            [Problem(token, field, "bad keys", "shape")],
        )
    out: dict[str, Any] = {}
    for name in names:
        if name not in required and data.get(name) is None:
            continue
        arr = array_value(data[name], np.int64 if name == "label" else np.float64)
        if arr.dtype != object and arr.shape == (0,):
            arr = arr.reshape((0, *_EMPTY_TAIL[name]))
        out[name] = arr
    return out


_SCALARS = {"knot_dt_s"}  # RefinedKnots' number (NaN when not a number)


def parse_part(cls: Any, field: str, data: Any, token: str, source: str) -> Any:
    """The `cls` (`AgentForecasts`, `MapVectors`, `RefinedKnots`) stored under record field
    `field` (PlansError naming sample and field for missing or unknown keys)."""
    values = _parse_fields(cls, field, data, token, source)
    for name in _SCALARS & set(values):
        arr = values[name]
        values[name] = float(arr) if arr.dtype != object and arr.ndim == 0 else float("nan")
    return cls(**values)
