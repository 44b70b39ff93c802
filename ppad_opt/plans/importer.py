"""Plans of a planner outside ppad-opt: the public writer and `ppad plans import`.

`write_plans_for_cache` turns per-sample arrays (sample token -> (T, 2) absolute waypoints [m]
in the planning frame, LiDAR_TOP of the keyframe: x right, y forward) into a plans file for a
cache. It writes the header with the cache's dataset fingerprint and one record per cache
sample, in cache order. Where no command is given, the record takes the cache's GT command.
`validate_plans` checks everything before anything is written. `import_plans` does the same
for a foreign file (`FORMATS`):

    jsonl  one object per line: `sample_token`, `ego_plan` (T x 2, absolute, planning frame)
           and optionally `command` (RIGHT | LEFT | STRAIGHT, or 0..2 in VAD's order)
    vad    VAD's per-sample planning output (`ppad_opt.plans.vad`)

Every error names the file, the line (jsonl) or entry (vad), the sample token and the field.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.outputs import check_output
from ppad_opt.plans.format import (
    FORMAT,
    PlanFlags,
    PlanRecord,
    PlansError,
    PlansHeader,
    Problem,
    Producer,
    dataset_fingerprint,
    write_plans,
)
from ppad_opt.plans.parts import array_value
from ppad_opt.plans.validation import validate_plans
from ppad_opt.types import Command

__all__ = [
    "DEFAULT_FLAGS",
    "FORMATS",
    "ForeignPlan",
    "ImportSummary",
    "default_flags",
    "import_plans",
    "parse_command",
    "read_jsonl_plans",
    "write_plans_for_cache",
]

FORMATS: tuple[str, ...] = ("jsonl", "vad")
# What a planner is assumed to use when the caller does not say: no ego status, the GT command.
DEFAULT_FLAGS = PlanFlags(ego_status_in_bev=False, ego_status_in_planner=False)
_JSONL_FIELDS = ("sample_token", "ego_plan", "command")


@dataclass(frozen=True)
class ForeignPlan:
    """One sample's plan as a foreign file or caller gives it, before it meets the cache.

    where: its place, for messages ("p.jsonl:3"); ego_plan: (T, 2) [m] absolute, planning
    frame (any value: validation judges it); command: None takes the cache's GT command;
    ego_plans_per_command: optional (3, T, 2) [m], indexed by `Command`.
    """

    sample_token: str
    where: str
    ego_plan: np.ndarray
    command: Command | None = None
    ego_plans_per_command: np.ndarray | None = None


@dataclass(frozen=True)
class ImportSummary:
    """What `import_plans` wrote: the file, its header, the number of records, and how many
    of them took their command from the cache (the foreign file gave none)."""

    path: Path
    header: PlansHeader
    samples: int
    commands_from_cache: int


def parse_command(value: Any, where: str, token: str) -> Command:
    """A `Command`, its name (any case) or its index in VAD's order (0 Right, 1 Left,
    2 Straight); PlansError naming `where`, the sample and the field otherwise."""
    if isinstance(value, Command):
        return value
    if isinstance(value, str) and value.upper() in Command.__members__:
        return Command[value.upper()]
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        if 0 <= int(value) < len(Command):
            return Command(int(value))
    names = "|".join(Command.__members__)
    reason = f"expected {names} or 0..{len(Command) - 1} (VAD's order), got {value!r}"
    raise PlansError(
        f"{where}: sample {token!r}, field 'command': {reason}",
        [Problem(token, "command", reason, "command")],
    )


def _located(problems: Sequence[Problem], plans: Sequence[ForeignPlan], source: str) -> str:
    """A validation failure with each problem prefixed by the place(s) of its sample."""
    places: dict[str, list[str]] = {}
    for p in plans:
        places.setdefault(p.sample_token, []).append(p.where)
    shown = [f"{', '.join(places.get(p.sample_token, [source]))}: {p}" for p in problems[:8]]
    more = f" (and {len(problems) - len(shown)} more)" if len(problems) > len(shown) else ""
    return f"{len(problems)} problem(s) in {source} against the cache: {'; '.join(shown)}{more}"


def _cache_records(
    cache: Cache, header: PlansHeader, plans: Sequence[ForeignPlan], source: str
) -> tuple[list[PlanRecord], int]:
    """The records of `plans` in cache order and how many took the cache's command;
    PlansError locating every problem `validate_plans` finds."""
    records: list[PlanRecord] = []
    from_cache = 0
    for p in plans:
        command = p.command
        if command is None:
            known = p.sample_token in cache
            # an unknown token keeps a placeholder: validation reports the token itself
            i = cache.index_of(p.sample_token) if known else None
            command = Command(int(cache.command[i])) if i is not None else Command.STRAIGHT
            from_cache += int(known)
        records.append(PlanRecord(p.sample_token, command, p.ego_plan, p.ego_plans_per_command))
    try:
        report = validate_plans(header, records, cache, skip_flag=None)
    except PlansError as exc:
        raise PlansError(_located(exc.problems, plans, source), exc.problems) from None
    return list(report.records), from_cache


def _write(
    out: Path, cache: Cache, header: PlansHeader, plans: Sequence[ForeignPlan], source: str
) -> ImportSummary:
    records, from_cache = _cache_records(cache, header, plans, source)
    path = write_plans(out, header, records)
    return ImportSummary(path, header, len(records), from_cache)


def write_plans_for_cache(
    out: str | Path,
    cache: Cache | str | Path,
    ego_plans: Mapping[str, Any],
    *,
    planner: str,
    commands: Mapping[str, Command | int | str] | None = None,
    ego_plans_per_command: Mapping[str, Any] | None = None,
    flags: PlanFlags = DEFAULT_FLAGS,
    overwrite: bool = False,
) -> Path:
    """Write a valid plans file for `cache` from per-sample arrays; returns its path.

    ego_plans: sample token -> (T, 2) [m] absolute waypoints at 0.5 s steps, planning frame
    (LiDAR_TOP of the keyframe: x right, y forward), one for every cache sample (T: the cache's
    `future_steps`, 6); commands: token -> the command the plan is for (`Command`, name, or
    0..2 in VAD's order), the cache's GT command where absent; ego_plans_per_command: optional
    token -> (3, T, 2) [m], one plan per `Command`; flags: what the planner used (ego status,
    `command_source`; under "gt" a given command must be the GT one); planner: its name in
    tables. Nothing is written unless every sample validates (PlansError naming sample and
    field otherwise); an existing `out` needs `overwrite`.
    """
    path = check_output(out, overwrite=overwrite)
    cache = cache if isinstance(cache, Cache) else open_cache(cache)
    per_command = ego_plans_per_command or {}
    plans = []
    for token, plan in ego_plans.items():
        where = f"ego_plans[{token!r}]"
        command = None if commands is None or token not in commands else commands[token]
        plans.append(
            ForeignPlan(
                sample_token=token,
                where=where,
                ego_plan=array_value(plan),
                command=None if command is None else parse_command(command, where, token),
                ego_plans_per_command=(
                    None if token not in per_command else array_value(per_command[token])
                ),
            )
        )
    header = PlansHeader(Producer(planner), dataset_fingerprint(cache.manifest), flags)
    return _write(path, cache, header, plans, "ego_plans").path


def read_jsonl_plans(path: str | Path) -> list[ForeignPlan]:
    """The plans of a foreign JSON Lines file (module docstring, `jsonl`); PlansError naming
    the file and line for text that is not JSON, a record that is not an object with a string
    `sample_token`, an unknown or missing field, or a bad command. Values are not judged here
    (`validate_plans` does that against the cache)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise PlansError(f"{source}: not UTF-8 text ({exc})") from exc
    plans: list[ForeignPlan] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{source}:{lineno}"
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise PlansError(f"{where}: not valid JSON ({exc})") from exc
        if isinstance(obj, dict) and obj.get("format") == FORMAT:
            raise PlansError(f"{where}: already a {FORMAT} file (it has a header): use it as is")
        if not isinstance(obj, dict) or not isinstance(obj.get("sample_token"), str):
            raise PlansError(
                f"{where}: expected an object with a string 'sample_token', got {line[:60]!r}"
            )
        token = obj["sample_token"]
        unknown = sorted(set(obj) - set(_JSONL_FIELDS))
        missing = "ego_plan" not in obj
        if unknown or missing:
            field = unknown[0] if unknown else "ego_plan"
            reason = (
                f"unknown field (expected {', '.join(_JSONL_FIELDS)})" if unknown else "missing"
            )
            raise PlansError(
                f"{where}: sample {token!r}, field {field!r}: {reason}",
                [Problem(token, field, reason, "unknown" if unknown else "missing")],
            )
        raw = obj.get("command")
        command = None if raw is None else parse_command(raw, where, token)
        plans.append(ForeignPlan(token, where, array_value(obj["ego_plan"]), command))
    if not plans:
        raise PlansError(f"{source}: no plans (the file holds no records)")
    return plans


def default_flags(fmt: str) -> PlanFlags:
    """The flags a format's planner is assumed to have: `DEFAULT_FLAGS` for jsonl; for vad,
    VAD's shipped configs (`ppad_opt.plans.vad.VAD_FLAGS`)."""
    if fmt == "vad":
        from ppad_opt.plans.vad import VAD_FLAGS

        return VAD_FLAGS
    return DEFAULT_FLAGS


def import_plans(
    cache: Cache | str | Path,
    in_path: str | Path,
    out: str | Path,
    fmt: str = "jsonl",
    *,
    planner: str | None = None,
    flags: PlanFlags | None = None,
    overwrite: bool = False,
) -> ImportSummary:
    """Wrap the foreign plans file `in_path` (format `fmt`, one of `FORMATS`) in a plans
    header for `cache`, validate it against the cache and write it to `out`.

    planner: the name in the header and tables (default: "vad", or the stem of `in_path`);
    flags: default `default_flags(fmt)`. `out` may not be `in_path` (even with `overwrite`)
    and, if it exists, needs `overwrite`; nothing is written unless every sample validates.
    """
    if fmt not in FORMATS:
        raise ValueError(f"--format: expected one of {'|'.join(FORMATS)}, got {fmt!r}")
    cache_path = cache.path if isinstance(cache, Cache) else cache
    path = check_output(out, overwrite=overwrite, inputs={"--in": in_path, "--data": cache_path})
    if not Path(in_path).is_file():
        raise FileNotFoundError(f"--in {in_path}: no such file")
    cache = cache if isinstance(cache, Cache) else open_cache(cache)
    if fmt == "vad":
        from ppad_opt.plans.vad import read_vad_plans

        plans = read_vad_plans(in_path)
    else:
        plans = read_jsonl_plans(in_path)
    name = planner or ("vad" if fmt == "vad" else Path(in_path).stem)
    header = PlansHeader(
        producer=Producer(name),
        dataset=dataset_fingerprint(cache.manifest),
        flags=flags or default_flags(fmt),
    )
    return _write(path, cache, header, plans, str(in_path))
