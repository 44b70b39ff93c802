"""The closed-loop part of `ppad demo`: the demo val scenes driven by every planner, reactive.

Rows: `expert` (the recorded expert's future, privileged), `pdm-closed` (IDM proposals scored
against ground-truth agents, privileged), `constant-velocity`, the demo's ego-MLP, PPAD (the
shipped checkpoint) raw and refined against its own forecasts. Each run is a
`ppad closedloop` output folder under `out/closedloop/<planner>/`; the table (the columns of
`TABLE_COLUMNS`, `format_table`) is written as `out/closedloop/table.md` and `table.json`. Every
file is a pure function of the seed (timings only in each run's calls.csv). A rerun reuses a
planner's folder whose marker (`<planner>.done.json`) records the same job, world preset,
checkpoint bytes and source code (`tests/closedloop/test_job.py` shows that a drive is
byte-identical however its scenarios are spread over processes).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from functools import lru_cache
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_text
from ppad_opt.closedloop.job import ClosedLoopJob, run_job
from ppad_opt.config import config_hash
from ppad_opt.stage_marker import clear_marker, marker_matches, write_marker
from ppad_opt.world.presets import preset

__all__ = ["TABLE_COLUMNS", "closedloop_stage", "format_table"]

TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("score_nuplan", "nuPlan", "{:.3f}"),
    ("score_pdms", "PDMS", "{:.3f}"),
    ("route_completion", "route", "{:.3f}"),
    ("collision_at_fault_rate", "at-fault coll.", "{:.2f}"),
    ("drivable_area_compliance", "drivable", "{:.2f}"),
    ("ego_is_comfortable", "comfort", "{:.2f}"),
    ("kinematic_violation_rate", "kin. viol.", "{:.2f}"),
)


PACKAGES = ("ppad_opt", "refine", "learned")


@lru_cache(maxsize=1)
def code_digest() -> str:
    """sha256 of the Python sources of `PACKAGES` (relative paths and bytes, sorted): a drive
    made by other code is driven again."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for path in sorted(p for name in PACKAGES for p in (root / name).rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def job_key(job: ClosedLoopJob) -> dict[str, Any]:
    """What a closed-loop run is a function of: the job, its world preset's config, the bytes
    of its checkpoint file and the code (`code_digest`)."""
    fields = asdict(job)
    fields["refine_config"] = None if job.refine_config is None else config_hash(job.refine_config)
    fields["cfg"] = config_hash(job.cfg)
    digest = None
    if job.checkpoint is not None:
        digest = hashlib.sha256(Path(job.checkpoint).read_bytes()).hexdigest()
    return {"stage": "closedloop", "job": fields, "world": config_hash(preset(job.world_preset)),
            "checkpoint_sha256": digest, "code": code_digest()}  # fmt: skip


def _drive(job: ClosedLoopJob, out: Path, workers: int, overwrite: bool) -> dict[str, Any]:
    """run_job(job) into `out` unless its marker records this job (then its closedloop.json)."""
    marker, key = out.with_name(out.name + ".done.json"), job_key(job)
    summary = out / "closedloop.json"
    if not overwrite and marker_matches(marker, key) and summary.is_file():
        print(f"closed loop: {out} is up to date")
        loaded: dict[str, Any] = json.loads(summary.read_text(encoding="utf-8"))
        return loaded
    clear_marker(marker)
    result = run_job(job, out, workers=workers, overwrite=True, progress=False)
    write_marker(marker, key)
    return result


def closedloop_stage(
    out: Path, ego_mlp: Path, checkpoint: Path, seed: int = 0, overwrite: bool = False
) -> dict[str, Any]:
    """Drive every row's planner (module docstring; a run already done for the same inputs is
    reused unless `overwrite`); returns row label -> its aggregates."""
    root = out / "closedloop"
    runs: list[tuple[str, ClosedLoopJob, int]] = [
        ("expert", ClosedLoopJob("demo", seed, planner="expert"), 1),
        ("pdm-closed", ClosedLoopJob("demo", seed, planner="pdm-closed"), 1),
        ("constant-velocity", ClosedLoopJob("demo", seed, planner="constant-velocity"), 1),
        ("ego-mlp", ClosedLoopJob("demo", seed, checkpoint=str(ego_mlp)), 1),
        ("ppad", ClosedLoopJob("demo", seed, checkpoint=str(checkpoint), refine=True), 2),
    ]
    rows: dict[str, Any] = {}
    for name, job, workers in runs:
        summary = _drive(job, root / name, workers, overwrite)
        for variant, values in summary["variants"].items():
            label = name if name != "ppad" else f"ppad {variant}"
            rows[label] = values
    atomic_write_text(root / "table.md", format_table(rows) + "\n")
    atomic_write_text(root / "table.json", json.dumps(rows, indent=2, sort_keys=True) + "\n")
    return rows


def format_table(rows: dict[str, Any]) -> str:
    """A Markdown table: one row per planner (variant), the `TABLE_COLUMNS`."""
    head = "| planner | " + " | ".join(label for _, label, _ in TABLE_COLUMNS) + " |"
    lines = [
        "closed loop on the demo val scenes (reactive agents; expert and pdm-closed privileged)",
        head,
        "|" + "---|" * (len(TABLE_COLUMNS) + 1),
    ]
    for label, values in rows.items():
        cells = [fmt.format(values[key]) for key, _, fmt in TABLE_COLUMNS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
