"""`ppad bench refine` output: bench_refine.json (summary, targets, config; NaN as null),
bench_refine_samples.csv (one row per sample) and the console table (`format_refine_bench`)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_json, atomic_write_text
from refine.bench_results import (
    BARE_OSQP,
    BENCH_TARGETS,
    HARD_TOL,
    IPOPT,
    IPOPT_TOL,
    RefineBenchResult,
    RefineBenchSample,
)


def _jsonable(obj: Any) -> Any:
    """Nested dicts / lists with non-finite floats as None (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _csv_row(r: RefineBenchSample, solver_names: Sequence[str]) -> dict[str, Any]:
    row: dict[str, Any] = {
        k: v for k, v in asdict(r).items() if k not in ("solvers", "nlp", "collision_before",
                                                          "collision_after")
    }  # fmt: skip
    for when, flags in (("before", r.collision_before), ("after", r.collision_after)):
        for k, v in asdict(flags).items():
            row[f"collision_{k}_{when}"] = v
    runs = {x.name: x for x in r.solvers} | ({"nlp": r.nlp} if r.nlp is not None else {})
    for name in solver_names:
        run = runs.get(name)
        for k in ("ms", "found", "status", "objective", "max_hard_row_violation", "xy_gap_m"):
            row[f"{name}.{k}"] = "" if run is None else getattr(run, k)
    return {k: ("" if v is None else v) for k, v in row.items()}


def write_refine_bench(result: RefineBenchResult, out_dir: Path) -> tuple[Path, Path]:
    """Write `bench_refine.json` (summary, targets, config) and `bench_refine_samples.csv`
    (one row per sample, solver columns "<solver>.<field>") into out_dir, atomically.
    Returns (json path, csv path)."""
    out_dir = Path(out_dir)
    doc = {
        "summary": asdict(result.summary),
        "targets": dict(BENCH_TARGETS),
        "config": asdict(result.config),
    }
    json_path = atomic_write_json(out_dir / "bench_refine.json", _jsonable(doc), indent=2)
    names = [t.name for t in result.summary.timings if not t.name.startswith("refiner")]
    rows = [_csv_row(r, names) for r in result.samples]
    buf = io.StringIO()
    fields = list(rows[0]) if rows else ["sample_token"]
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    csv_path = atomic_write_text(out_dir / "bench_refine_samples.csv", buf.getvalue())
    return json_path, csv_path


def _f(x: float, spec: str = ".2f", scale: float = 1.0, suffix: str = "") -> str:
    return f"{scale * x:{spec}}{suffix}" if math.isfinite(x) else "-"


def _pct(x: float) -> str:
    return _f(x, ".1f", 100.0, "%")


_LABELS = {
    "refiner": "Refiner (osqp, warm, SCP)",
    "refiner.build": "  of which build + checks",
    "refiner.solve": "  of which osqp update + solve",
    BARE_OSQP: "bare osqp (fresh setup + solve)",
    IPOPT: f"ipopt (exact QP, tol {IPOPT_TOL:g})",
    "nlp": "nlp (bicycle model, ipopt)",
}


def format_refine_bench(result: RefineBenchResult) -> str:
    """The console table: per-solver median / p95 ms per sample, the ratios, the objective
    gap, fallback and violation rates, each `BENCH_TARGETS` entry with a yes / NO mark."""
    s, cfg = result.summary, result.config
    cpu = "not pinned" if s.cpu is None else f"pinned to cpu {s.cpu}"
    lines = [
        f"ppad bench refine: {s.samples} samples ({s.distinct_records} distinct records, noisy "
        f"GT-future plans), {cpu}, scp_passes {cfg.scp_passes}, eps {cfg.eps_abs:g} abs / "
        f"{cfg.eps_rel:g} rel, "
        f"polishing {'on' if cfg.polishing else 'off'}, OSQP cap {cfg.max_iter} iterations then "
        f"{cfg.stall_solver}; {s.wall_s:.1f} s wall; first refine (numba kernels load) "
        f"{1e3 * s.first_refine_s:.0f} ms, untimed",
        "",
        f"{'solver (on the final QP of each sample)':<40}{'samples':>8}{'median ms':>11}"
        f"{'p95 ms':>9}{'found':>8}",
    ]
    for t in s.timings:
        label = _LABELS.get(t.name, t.name)
        found = "" if t.name.startswith("refiner.") else _pct(t.found_rate)
        lines.append(f"{label:<40}{t.samples:>8}{_f(t.median_ms):>11}{_f(t.p95_ms):>9}"
                     f"{found:>8}")  # fmt: skip
    checks = {c.name: c for c in s.checks}

    def row(label: str, value: str, name: str | None = None, target: str = "") -> str:
        ok = ""
        if name is not None:
            c = checks[name]
            ok = "yes" if c.passed else "NO"
        return f"{label:<48}{value:>20}  {target:<10}{ok}"

    gap_t = BENCH_TARGETS["objective_gap"]

    def target(name: str, pct: bool = True) -> str:
        op = ">=" if name == "objective_gap_share" else "<="
        value = BENCH_TARGETS[name]
        return f"{op} {_pct(value) if pct else format(value, 'g')}"

    lines += [
        "",
        f"{'check':<48}{'value':>20}  {'target':<10}ok",
        row(
            "Refiner median ms per sample",
            _f(checks["median_ms"].value),
            "median_ms",
            target("median_ms", pct=False),
        ),
        row(
            "Refiner p95 ms per sample",
            _f(checks["p95_ms"].value),
            "p95_ms",
            target("p95_ms", pct=False),
        ),
        row(
            "ratio Refiner / bare osqp (medians)",
            _f(s.ratio_to_bare_osqp),
            "ratio_to_bare_osqp",
            f"<= {BENCH_TARGETS['ratio_to_bare_osqp']:g}",
        ),
        row("ratio qpsolvers-osqp / Refiner", _f(s.ratio_qpsolvers_osqp)),
        row("ratio ipopt / Refiner", _f(s.ratio_ipopt)),
        row(
            f"objective within {_pct(gap_t)} of ipopt (share of {s.objective_gap_samples})",
            _pct(s.objective_gap_share),
            "objective_gap_share",
            f">= {_pct(BENCH_TARGETS['objective_gap_share'])}",
        ),
        row(
            "  |gap| median / p95 / max",
            f"{_f(s.objective_gap_median, '.1e')} / "
            f"{_f(s.objective_gap_p95, '.1e')} / {_f(s.objective_gap_max, '.1e')}",
        ),
        row(
            "fallback rate (returned the learned plan)",
            _pct(s.fallback_rate),
            "fallback_rate",
            target("fallback_rate"),
        ),
        row("solved in one SCP pass (share of all samples)", _pct(s.one_pass_share)),
        row(
            "passes OSQP stalled on, solved by the stall solver: samples / passes",
            f"{_pct(s.rescued_sample_share)} / {_pct(s.rescued_pass_share)}",
        ),
        row(
            "between knots (every 10 ms): worst excess / share > 1%",
            f"{_pct(s.between_knot_excess_max)} / {_pct(s.between_knot_excess_share)}",
            "between_knot_excess_share",
            target("between_knot_excess_share"),
        ),
        row(
            f"hard-row violation > {HARD_TOL:g} after (solved)",
            _pct(s.hard_violation_after),
            "hard_violation_after",
            f"<= {_pct(BENCH_TARGETS['hard_violation_after'])}",
        ),
        row(
            "kinematic violation before -> after",
            f"{_pct(s.kinematic_before)} -> {_pct(s.kinematic_after)}",
        ),
        row(
            "  after, solved samples only",
            _pct(s.kinematic_after_solved),
            "kinematic_after_solved",
            target("kinematic_after_solved"),
        ),
        row(
            "agent collision SAT at knots before -> after",
            f"{_pct(s.collision_sat_before)} -> {_pct(s.collision_sat_after)}",
        ),
        row(
            "agent collision fcl at knots before -> after",
            f"{_pct(s.collision_fcl_before)} -> {_pct(s.collision_fcl_after)}",
        ),
        row(
            "agent collision fcl continuous before -> after",
            f"{_pct(s.collision_fcl_swept_before)} -> {_pct(s.collision_fcl_swept_after)}",
            "collision_after",
            target("collision_after"),
        ),
        row(
            "  after: collision unavoidable / any other status",
            f"{_pct(s.collision_unavoidable)} / {_pct(s.collision_unmarked)}",
            "collision_unmarked",
            target("collision_unmarked"),
        ),
    ]
    if s.nlp_samples:
        lines.append(row(f"nlp: found of {s.nlp_samples}; xy from QP median / max [m]",
                         f"{s.nlp_found}; {_f(s.nlp_xy_gap_median_m)} / "
                         f"{_f(s.nlp_xy_gap_max_m)}"))  # fmt: skip
    status = ", ".join(f"{k} {v}" for k, v in s.status_counts.items())
    lines += ["", f"status: {status}"]
    passed = sum(c.passed for c in s.checks)
    lines.append(f"targets met: {passed}/{len(s.checks)}")
    return "\n".join(lines)
