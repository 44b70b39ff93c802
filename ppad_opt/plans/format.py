"""The PLANS file: one JSON object per sample, the exchange format between planners and tools.

Layout (JSON Lines, UTF-8; ARCHITECTURE.md "PLANS"):

    line 1     header: {"format": "ppad-plans", "format_version": 1, "producer": {...},
               "dataset": {...}, "flags": {...}, "ppad_opt_version": ...}
    line 2...  one `PlanRecord` per sample: {"sample_token", "command", "ego_plan", ...}

All positions are absolute waypoints in the sample's planning frame (LiDAR_TOP of its keyframe:
x right, y forward) [m], T = 6 steps at 0.5 s. Commands are written by `Command` name
("RIGHT" | "LEFT" | "STRAIGHT"; integers in VAD's order are accepted on reading). Non-finite
numbers are written as `null` (strict JSON) and read back as NaN, so validation can name them.

Optional parts of a record (absent, not null, when a producer does not write them):
`ego_plans_per_command`, `ego_plan_refined` + `refine_status` (+ `refined_knots`, the accepted
trajectory at the refiner's knots), `agent_forecasts` (boxes, forecast modes with
their probabilities and, optionally, `velocity_mps` and `detection_score`) and `map_vectors`
(the producer's map polylines with class and score). The last four were
added to version 1 without a bump: they are optional and no existing field changed meaning, so
files written before them read unchanged and readers that ignore them lose nothing. Bump
`FORMAT_VERSION` only when a field changes meaning. Arrays with no rows (a sample without
agents or map elements) are written as `[]` and read back as (0, ...) arrays.

Reading never judges the content: a field that is not a numeric array (a string "1.0" where a
number belongs included: it is never converted) is kept as a 0-d object array and reported by
`ppad_opt.plans.validation.validate_plans`, which compares the records with a cache.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import ppad_opt
from ppad_opt.atomic import atomic_write_text
from ppad_opt.data.cache import content_digest
from ppad_opt.plans.parts import (
    AgentForecasts,
    MapVectors,
    PlansError,
    Problem,
    RefinedKnots,
    array_value,
    jsonable,
    parse_part,
)
from ppad_opt.types import Command

__all__ = [
    "COMMAND_SOURCES",
    "FORMAT",
    "FORMAT_VERSION",
    "PLAN_STEP_S",
    "AgentForecasts",
    "DatasetFingerprint",
    "MapVectors",
    "PlanFlags",
    "PlanRecord",
    "PlansError",
    "PlansHeader",
    "Problem",
    "Producer",
    "RefinedKnots",
    "dataset_fingerprint",
    "read_plans",
    "write_plans",
]

FORMAT = "ppad-plans"
FORMAT_VERSION = 1  # bump when a field changes meaning
COMMAND_SOURCES: tuple[str, ...] = ("gt", "predicted", "none")
PLAN_STEP_S = 0.5  # [s] the spacing of the plans' waypoints (nuScenes keyframes, 2 Hz)


# ----------------------------------------------------------------------------- header


@dataclass(frozen=True)
class Producer:
    """What wrote the plans: planner name, checkpoint sha256 (12 hex) and config hash."""

    planner: str
    checkpoint_sha256: str | None = None
    config_hash: str | None = None


@dataclass(frozen=True)
class DatasetFingerprint:
    """The cache the plans belong to (from its manifest; the path is deliberately not in it).

    digest: 16 hex digits of the sha256 over the manifest's per-file sha256 table, so any
    change of converted content (or of the conversion settings that change it) changes it.
    """

    version: str
    split: str | None
    samples: int
    digest: str


@dataclass(frozen=True)
class PlanFlags:
    """How the plans were made (METRICS.md flags; they travel into metrics.json).

    ego_status_in_bev / ego_status_in_planner: whether ego status (velocity, acceleration,
    CAN) entered the BEV features / the planning head; command_source: `gt` (the GT command,
    VAD's protocol), `predicted` or `none` (the planner ignores commands).
    """

    ego_status_in_bev: bool
    ego_status_in_planner: bool
    command_source: str = "gt"

    def __post_init__(self) -> None:
        if self.command_source not in COMMAND_SOURCES:
            raise ValueError(
                f"PlanFlags.command_source: expected one of {COMMAND_SOURCES}, "
                f"got {self.command_source!r}"
            )


@dataclass(frozen=True)
class PlansHeader:
    """The first line of a plans file."""

    producer: Producer
    dataset: DatasetFingerprint
    flags: PlanFlags
    ppad_opt_version: str = ppad_opt.__version__
    format_version: int = FORMAT_VERSION

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "format_version": self.format_version,
            "producer": dataclasses.asdict(self.producer),
            "dataset": dataclasses.asdict(self.dataset),
            "flags": dataclasses.asdict(self.flags),
            "ppad_opt_version": self.ppad_opt_version,
        }

    @staticmethod
    def from_dict(data: Any, source: str) -> PlansHeader:
        """Parse a header object; PlansError naming `source` and the field otherwise."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise PlansError(f"{source}: line 1 is not a {FORMAT} header")
        version = data.get("format_version")
        if version != FORMAT_VERSION:
            raise PlansError(
                f"{source}: plans format version {version!r}, this ppad-opt reads {FORMAT_VERSION}"
            )
        try:
            return PlansHeader(
                producer=Producer(**data["producer"]),
                dataset=DatasetFingerprint(**data["dataset"]),
                flags=PlanFlags(**data["flags"]),
                ppad_opt_version=str(data["ppad_opt_version"]),
                format_version=int(version),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PlansError(f"{source}: bad header field ({exc!r})") from exc


def dataset_fingerprint(manifest: dict[str, Any]) -> DatasetFingerprint:
    """Fingerprint of a cache from its manifest (`Cache.manifest`)."""
    return DatasetFingerprint(
        version=str(manifest["version"]),
        split=manifest.get("split"),
        samples=int(manifest["counts"]["samples"]),
        digest=content_digest(manifest),
    )


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True)
class PlanRecord:
    """One sample's plans (shapes are checked by `validate_plans`, not on construction).

    ego_plan: (T, 2) [m] the plan for `command`; ego_plans_per_command: optional (3, T, 2),
    indexed by `Command`; ego_plan_refined: optional (T, 2) after refinement, with
    refine_status (the refiner's status string, `ppad_opt.refine_status`; required with a
    refined plan) and, for accepted solutions, refined_knots
    (`RefinedKnots`, the trajectory the refiner checked); agent_forecasts, map_vectors:
    optional, the producer's perception (`AgentForecasts`, `MapVectors`).
    """

    sample_token: str
    command: Command
    ego_plan: np.ndarray
    ego_plans_per_command: np.ndarray | None = None
    ego_plan_refined: np.ndarray | None = None
    refine_status: str | None = None
    refined_knots: RefinedKnots | None = None
    agent_forecasts: AgentForecasts | None = None
    map_vectors: MapVectors | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "sample_token": self.sample_token,
            "command": self.command.name,
            "ego_plan": jsonable(self.ego_plan),
        }
        for name in ("ego_plans_per_command", "ego_plan_refined"):
            value = getattr(self, name)
            if value is not None:
                out[name] = jsonable(value)
        if self.refine_status is not None:
            out["refine_status"] = self.refine_status
        for part in ("refined_knots", "agent_forecasts", "map_vectors"):
            value = getattr(self, part)
            if value is not None:
                out[part] = value.to_dict()
        return out


def _command(value: Any, token: str, source: str) -> Command:
    try:
        if isinstance(value, str):
            return Command[value.upper()]
        if isinstance(value, int) and not isinstance(value, bool):
            return Command(value)
    except (KeyError, ValueError):
        pass
    names = "|".join(c.name for c in Command)
    raise PlansError(
        f"{source}: sample {token!r}, field 'command': expected {names} or 0..2, got {value!r}",
        [Problem(token, "command", f"not a command: {value!r}", "command")],
    )


_RECORD_KEYS = {f.name for f in dataclasses.fields(PlanRecord)}


def record_from_dict(data: Any, source: str) -> PlanRecord:
    """Parse one record object; PlansError for a non-object, unknown keys or a bad command."""
    if not isinstance(data, dict) or not isinstance(data.get("sample_token"), str):
        raise PlansError(f"{source}: not a plan record with a string 'sample_token'")
    token = data["sample_token"]
    unknown = sorted(set(data) - _RECORD_KEYS)
    if unknown or "ego_plan" not in data or "command" not in data:
        what = f"unknown fields {unknown}" if unknown else "'ego_plan' and 'command' required"
        field = unknown[0] if unknown else "ego_plan"
        raise PlansError(
            f"{source}: sample {token!r}, field {field!r}: {what}",
            [Problem(token, field, what, "shape")],
        )
    status = data.get("refine_status")
    parts = {
        name: None if data.get(name) is None else parse_part(cls, name, data[name], token, source)
        for name, cls in (("refined_knots", RefinedKnots), ("agent_forecasts", AgentForecasts),
                          ("map_vectors", MapVectors))
    }  # fmt: skip
    return PlanRecord(
        sample_token=token,
        command=_command(data["command"], token, source),
        ego_plan=array_value(data["ego_plan"]),
        ego_plans_per_command=(
            None if data.get("ego_plans_per_command") is None
            else array_value(data["ego_plans_per_command"])
        ),
        ego_plan_refined=(
            None if data.get("ego_plan_refined") is None else array_value(data["ego_plan_refined"])
        ),
        refine_status=None if status is None else str(status),
        **parts,
    )  # fmt: skip


# ----------------------------------------------------------------------------- files


def write_plans(path: str | Path, header: PlansHeader, records: Iterable[PlanRecord]) -> Path:
    """Atomically write a plans file (header line, then one line per record); returns path."""
    lines = [json.dumps(header.to_dict(), allow_nan=False)]
    lines += [json.dumps(r.to_dict(), allow_nan=False) for r in records]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_plans(path: str | Path) -> tuple[PlansHeader, list[PlanRecord]]:
    """Read a plans file; PlansError naming the line for unparseable JSON or a bad header.

    Content is not validated here (see `validate_plans`): a wrong shape or NaN is kept.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise PlansError(f"{source}: not UTF-8 text ({exc})") from exc
    lines = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip()]
    if not lines:
        raise PlansError(f"{source}: empty plans file (no header line)")

    def parse(lineno: int, line: str) -> Any:
        try:
            return json.loads(line)
        except json.JSONDecodeError as exc:
            raise PlansError(f"{source}:{lineno}: not valid JSON ({exc})") from exc

    header = PlansHeader.from_dict(parse(*lines[0]), source)
    records = [record_from_dict(parse(n, line), f"{source}:{n}") for n, line in lines[1:]]
    return header, records
