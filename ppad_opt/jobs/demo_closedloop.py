"""The closed-loop part of `ppad demo`: the demo val scenes driven by every planner, reactive.

Rows: `expert` (the recorded expert's future, privileged), `pdm-closed` (IDM proposals scored
against ground-truth agents, privileged), `constant-velocity`, the demo's ego-MLP, PPAD (the
shipped checkpoint) raw and refined against its own forecasts. Each run is a
`ppad closedloop` output folder under `out/closedloop/<planner>/`; the table (the columns of
`TABLE_COLUMNS`, `format_table`) is written as `out/closedloop/table.md` and `table.json`. Every
file is a pure function of the seed (timings only in each run's calls.csv), so a rerun writes
the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_text
from ppad_opt.closedloop.job import ClosedLoopJob, run_job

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


def closedloop_stage(out: Path, ego_mlp: Path, checkpoint: Path, seed: int = 0) -> dict[str, Any]:
    """Drive every row's planner (module docstring); returns row label -> its aggregates."""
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
        summary = run_job(job, root / name, workers=workers, overwrite=True, progress=False)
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
