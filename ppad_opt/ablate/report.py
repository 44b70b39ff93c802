"""The ablation table in the paper's layout: Markdown, JSON and the console.

One Markdown table per column of the result (Table 4: equal steps, then equal compute), with
the paper's columns: row, the table's switches (check mark or -), L2 [m] at 1 / 2 / 3 s and
their average, collision [%] at 1 / 2 / 3 s and their average (the ST-P3 / VAD convention,
`collision_grid`), then what the paper does not print but a reader of an ablation needs:
curb crossings avg [%], trainable parameters, optimizer steps and counted training compute
[TFLOP] (steps x FLOPs per step). A row this project adds is marked "(not in the paper)".
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ppad_opt.atomic import atomic_write_json, atomic_write_text

if TYPE_CHECKING:
    from ppad_opt.ablate.run import AblationResult, RowResult

__all__ = ["format_table", "markdown", "write_table"]

_HORIZONS = ("1s", "2s", "3s", "avg")
_TITLES = {4: "component study", 5: "interactions", 6: "interaction iterations"}


def _num(value: float | None, scale: float, digits: int) -> str:
    return "-" if value is None else f"{value * scale:.{digits}f}"


def _cells(r: RowResult) -> list[str]:
    """The row after its first column: switches, L2, collisions, curb, size, budget."""
    marks = ["✓" if m else "-" for m in r.marks]
    l2 = [_num(r.metrics["l2"][h], 1.0, 3) for h in _HORIZONS]
    col = [_num(r.metrics["collision_grid"][h], 100.0, 2) for h in _HORIZONS]
    compute = r.steps * r.flops_per_step / 1e12
    curb = _num(r.metrics["curb"]["avg"], 100.0, 2)
    return [*marks, *l2, *col, curb, f"{r.params / 1e6:.2f} M", str(r.steps), f"{compute:.2f}"]


def _label(r: RowResult) -> str:
    return r.label if r.in_paper else f"{r.label} (not in the paper)"


def _header(result: AblationResult) -> list[str]:
    first = {4: "row", 5: "interactions", 6: "interaction iterations"}[result.table]
    l2 = [f"L2 {h} (m)" for h in _HORIZONS]
    col = [f"Col. {h} (%)" for h in _HORIZONS]
    return [first, *result.marks, *l2, *col, "curb avg (%)", "params", "steps", "TFLOP"]


def markdown(result: AblationResult) -> str:
    """The Markdown text: a title, the request, one table per column."""
    lines = [
        f"# Table {result.table}: {_TITLES[result.table]}",
        "",
        f"`{command(result)}`; stp3 convention, raw plans, {_samples(result)} val samples with "
        "a full future.",
    ]
    head = _header(result)
    for column, rows in result.columns.items():
        lines += ["", f"## {column.replace('_', ' ')}", ""]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for r in rows:
            lines.append("| " + " | ".join([_label(r), *_cells(r)]) + " |")
    return "\n".join(lines) + "\n"


def command(result: AblationResult) -> str:
    """The `ppad ablate` command line of the request (overrides included, --out left out)."""
    req = result.request
    words = ["ppad ablate", f"--table {result.table}", f"--config {req['config']}",
             f"--steps {req['steps']}", *req["overrides"]]  # fmt: skip
    return " ".join(words)


def _samples(result: AblationResult) -> int:
    return next(iter(result.columns.values()))[0].samples


def format_table(result: AblationResult) -> str:
    """The console table: one aligned block per column."""
    head = _header(result)
    blocks = []
    for column, rows in result.columns.items():
        table = [head, *([_label(r), *_cells(r)] for r in rows)]
        widths = [max(len(row[i]) for row in table) for i in range(len(head))]
        body = ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in table]
        blocks.append("\n".join([f"table {result.table}, {column.replace('_', ' ')}:", *body]))
    return "\n\n".join(blocks)


def write_table(result: AblationResult, out: Path) -> tuple[Path, Path]:
    """Write `table<N>.md` and `table<N>.json` into `out` (atomically); returns both paths."""
    md = atomic_write_text(out / f"table{result.table}.md", markdown(result))
    js = atomic_write_json(out / f"table{result.table}.json", result.to_dict(), indent=2)
    return md, js
