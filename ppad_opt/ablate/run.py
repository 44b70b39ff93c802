"""Train and evaluate every row of an ablation table with the same budget (`ppad ablate`).

For each row of `tables.TABLES[table]`: the base config with the user's overrides, then the
row's overrides, then `schedule.max_steps`; train it (`learned.training.trainer.train`), plan
the config's val cache with its final checkpoint, and evaluate the plans (`ppad eval`'s
`evaluate`). Tables 5 and 6 give every row the same number of steps. Table 4 has two columns:
equal steps, and equal compute, where each row trains for steps x F_max / F_row optimizer
steps, F_row being its counted FLOPs per training step (`learned.bench.train_cost`) and F_max
that of the costliest row (which trains `steps`): the one-shot head is an order of magnitude
cheaper per step than the iterative module, so at equal steps it has had far less compute.

Layout of `out`: `ablate.json` (the request, the resume key), `costs.json` (each row's
counted cost, measured once: a resumed run keeps its budgets), `rows/<row>_<steps>/` per run
(`run/` the training run, `plans.jsonl`, `eval/`, `row.json` its result and completion
marker), and `table<N>.md` / `table<N>.json` (`report.write_table`). Runs are keyed by row and
step count, so a Table 4 row whose equal-compute steps equal `steps` is trained once.

Resumable: rerun the same command and finished rows are reused (their `row.json` records the
checkpoint's sha256), an interrupted training resumes exactly from its last checkpoint.
A folder made by another request is refused unless `overwrite`.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ppad_opt.ablate.tables import TABLES, AblationRow, rows_of
from ppad_opt.atomic import atomic_write_json
from ppad_opt.config import config_hash, load_config
from ppad_opt.jobs.checks import output
from ppad_opt.stage_marker import clear_marker, marker_matches, read_marker, write_marker

__all__ = ["COLUMNS", "AblationResult", "RowResult", "run_ablation"]

COLUMNS = {"equal_steps": "equal steps", "equal_compute": "equal compute"}
MANIFEST = "ablate.json"
COSTS = "costs.json"  # the rows' counted training cost, written once
METRICS = ("l2", "collision_grid", "collision_box", "curb")


@dataclass(frozen=True)
class RowResult:
    """One trained and evaluated row. steps: optimizer steps trained; flops_per_step: counted
    FLOPs of one training step; params / planner_params: trainable parameters of the model
    and of its planning head; train_s: wall time of its training [s] (None when reused from
    an earlier session and not recorded); metrics: the stp3 convention's raw-plan `l2` [m]
    and `collision_grid`, `collision_box`, `curb` [fraction] as {"1s", "2s", "3s", "avg"};
    samples: val samples with a full future (what stp3 averages over); checkpoint: its path."""

    number: int
    label: str
    marks: tuple[bool, ...]
    in_paper: bool
    steps: int
    flops_per_step: int
    params: int
    planner_params: int
    train_s: float | None
    metrics: dict[str, dict[str, float | None]]
    samples: int
    checkpoint: str


@dataclass(frozen=True)
class AblationResult:
    """table: 4, 5 or 6; marks: the names of the table's switch columns; columns: column name
    (`COLUMNS`) -> rows in the table's order; request: what `ablate.json` records."""

    table: int
    marks: tuple[str, ...]
    columns: dict[str, tuple[RowResult, ...]]
    request: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "table": self.table,
            "marks": list(self.marks),
            "request": self.request,
            "columns": {k: [asdict(r) for r in rows] for k, rows in self.columns.items()},
        }


def _name(row: AblationRow) -> str:
    return f"row {row.label}" if row.label.isdigit() else row.label


def _row_config(config: Path, overrides: tuple[str, ...], row: AblationRow, steps: int,
                run_dir: Path) -> Any:  # fmt: skip
    from learned.training.train_config import TrainConfig

    tail = (f"schedule.max_steps={steps}", "schedule.max_epochs=null", f"output_dir={run_dir}")
    return load_config(config, TrainConfig, [*overrides, *row.overrides, *tail])


def _request(table: int, config: Path, overrides: tuple[str, ...], steps: int) -> dict[str, Any]:
    """The resume key: the table, the base config's content (hash) and the budget."""
    from learned.training.train_config import TrainConfig

    base = load_config(config, TrainConfig, list(overrides))
    if base.model.name != "ppad" or base.model.ppad is None:
        raise ValueError(f"--config {config}: model.name must be 'ppad', got {base.model.name!r}")
    if base.data.train_cache is None or base.data.val_cache is None:
        raise ValueError(f"--config {config}: data.train_cache and data.val_cache must be set")
    return {"table": table, "config": str(config), "config_hash": config_hash(base),
            "overrides": list(overrides), "steps": steps}  # fmt: skip


def _prepare(out: Path, request: dict[str, Any], config: Path, overwrite: bool) -> bool:
    """Make `out` ready; True when resuming a folder of the same request."""
    manifest = out / MANIFEST
    if marker_matches(manifest, request) and not overwrite:
        return True
    output(out, overwrite, inputs={"--config": config}, kind="dir")
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    write_marker(manifest, request)
    return False


def _stored_costs(out: Path, rows: tuple[AblationRow, ...]) -> dict[str, Any]:
    """The rows' `TrainStepCost`s recorded by the first run of this folder (`COSTS`), so a
    resumed run keeps its equal-compute budgets even if the counter or the code changed."""
    from learned.bench.train_cost import TrainStepCost

    try:
        stored = json.loads((out / COSTS).read_text(encoding="utf-8"))
        return {row.key: TrainStepCost(**stored[row.key]) for row in rows if row.key in stored}
    except (OSError, ValueError, TypeError):
        return {}


def _train(cfg: Any) -> tuple[Path, float | None]:
    """The final checkpoint of the run `cfg`, training (or resuming) it unless it finished."""
    from learned.training.checkpoint import latest_checkpoint
    from learned.training.run_done import finished_checkpoint
    from learned.training.trainer import train

    done = finished_checkpoint(cfg)
    if done is not None:
        return done, None
    resume = latest_checkpoint(cfg.output_dir) is not None
    result = train(cfg, resume=resume, overwrite=not resume and cfg.output_dir.exists())
    return result.checkpoint, result.wall_s


def _run_row(row: AblationRow, cfg: Any, cost: Any, row_dir: Path, progress: bool) -> RowResult:
    """Train, plan and evaluate one row unless `row.json` records this run as done."""
    from learned.training.checkpoint_checksum import file_sha256
    from ppad_opt.data.cache import open_cache
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.jobs.plan import plan
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.planners import make_planner

    marker = row_dir / "row.json"
    key = {"config_hash": config_hash(cfg), "row": row.key}
    checkpoint, train_s = _train(cfg)
    digest = file_sha256(checkpoint)
    done = read_marker(marker)
    if done is not None and done["key"] == key and done["info"].get("sha256") == digest:
        stored: dict[str, Any] = dict(done["info"]["result"])
        stored["marks"] = tuple(stored["marks"])
        return RowResult(**stored)
    clear_marker(marker)
    val = open_cache(cfg.data.val_cache)
    plans = plan(val, make_planner(checkpoint=checkpoint), row_dir / "plans.jsonl", progress)
    ev = evaluate(val, plans, row_dir / "eval", MetricsConfig(), progress=progress)
    stp3 = ev.metrics["convention"]["stp3"]["raw"]
    result = RowResult(
        number=row.number,
        label=row.label,
        marks=row.marks,
        in_paper=row.in_paper,
        steps=cfg.schedule.max_steps,
        flops_per_step=cost.flops,
        params=cost.params,
        planner_params=cost.planner_params,
        train_s=train_s,
        metrics={name: dict(stp3[name]) for name in METRICS},
        samples=int(stp3["samples"]),
        checkpoint=str(checkpoint),
    )
    write_marker(marker, key, {"sha256": digest, "result": json.loads(json.dumps(asdict(result)))})
    return result


def run_ablation(
    table: int,
    config: str | Path,
    steps: int,
    out: str | Path,
    overrides: tuple[str, ...] = (),
    overwrite: bool = False,
    progress: bool = True,
) -> AblationResult:
    """Train and evaluate every row of `table` (module docstring); writes the tables."""
    from learned.bench.train_cost import train_step_cost
    from ppad_opt.ablate.report import format_table, write_table

    if steps < 1:
        raise ValueError(f"--steps must be >= 1, got {steps}")
    config, out = Path(config), Path(out)
    rows = rows_of(table, overrides)
    request = _request(table, config, overrides, steps)
    if _prepare(out, request, config, overwrite):
        print(f"ablate: resuming {out} (finished rows are reused)")
    costs = _stored_costs(out, rows)
    for row in rows:  # the cost does not depend on the step count
        if row.key not in costs:
            costs[row.key] = train_step_cost(_row_config(config, overrides, row, steps, out / "x"))
        c = costs[row.key]
        print(f"ablate: table {table}, {_name(row)}: {c.params:,} parameters "
              f"({c.planner_params:,} in the planner), {c.flops / 1e9:.2f} GFLOP per training "
              "step")  # fmt: skip
    atomic_write_json(out / COSTS, {k: asdict(c) for k, c in costs.items()}, indent=1)
    plan_steps = {"equal_steps": {row.key: steps for row in rows}}
    if table == 4:
        top = max(c.flops for c in costs.values())
        plan_steps["equal_compute"] = {
            key: max(1, round(steps * top / c.flops)) for key, c in costs.items()
        }
    columns: dict[str, tuple[RowResult, ...]] = {}
    for column, budget in plan_steps.items():
        results = []
        for row in rows:
            n = budget[row.key]
            row_dir = out / "rows" / f"{row.key}_{n}steps"
            cfg = _row_config(config, overrides, row, n, row_dir / "run")
            print(f"ablate: table {table}, {_name(row)}, {COLUMNS[column]}: {n} steps")
            results.append(_run_row(row, cfg, costs[row.key], row_dir, progress))
        columns[column] = tuple(results)
    result = AblationResult(table, TABLES[table][0], columns, request)
    md, js = write_table(result, out)
    print(format_table(result))
    print(f"wrote {md} and {js}")
    return result
