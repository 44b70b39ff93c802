"""Console tables of `ppad eval`: one plans file (`format_tables`) or several side by side
(`compare_tables`). Strings only; the CLI prints them.

Every block lists both conventions with 1 s / 2 s / 3 s and avg, one row per plan (refined
plans get their own row) and, for collision and curb, the GT floor (the rate at which the
ground-truth trajectory itself hits, which no planner can be blamed for). The header says
which convention is which, the flags each plans file was made with and the sample counts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from ppad_opt.kinematics import KINEMATIC_QUANTITIES

if TYPE_CHECKING:
    from ppad_opt.evaluation.evaluate import EvalResult

__all__ = ["CONVENTION_NOTES", "METRIC_TITLES", "compare_tables", "format_tables"]

CONVENTION_NOTES: dict[str, str] = {
    "stp3": "ST-P3 / VAD / PPAD tables: value at k s = mean over steps 1..2k,\n"
    "averaged over the samples whose 6 future keyframes all exist",
    "uniad": "UniAD tables: value at k s = the value at step 2k, over all samples;\n"
    "steps without GT are masked (count 0, the sample stays in the denominator)",
}

# metrics.json block key -> (title, unit, is a rate shown in %).
METRIC_TITLES: dict[str, tuple[str, str, bool]] = {
    "l2": ("L2 to the GT trajectory", "m", False),
    "collision_grid": (
        "collision, grid (VAD/ST-P3: t0 GT vehicles+humans in range, moved along futures)",
        "%",
        True,
    ),
    "collision_grid_uniad": ("collision, grid_uniad (UniAD: future GT vehicle boxes)", "%", True),
    "collision_box": ("collision, box (exact oriented boxes vs future GT boxes)", "%", True),
    "curb": ("curb (ego footprint crosses a road boundary)", "%", True),
}

_NAME_W = 28
_COL_W = 8


def _num(value: float | None, rate: bool) -> str:
    if value is None:
        return f"{'-':>{_COL_W}}"
    return f"{100.0 * value:>{_COL_W}.2f}" if rate else f"{value:>{_COL_W}.3f}"


def _row(label: str, blocks: Mapping[str, Mapping[str, Any]], rate: bool) -> str:
    """label, then for each convention the 1s/2s/3s/avg cells of `blocks[convention]`."""
    cells = [f"{label[:_NAME_W]:<{_NAME_W}}"]
    for conv in CONVENTION_NOTES:
        values = blocks.get(conv, {})
        cells.append("  " + "".join(_num(values.get(k), rate) for k in ("1s", "2s", "3s", "avg")))
    return "".join(cells)


def _header_rows() -> list[str]:
    width = 4 * _COL_W + 2
    top = " " * _NAME_W + "".join(f"{c:^{width}}" for c in CONVENTION_NOTES)
    sub = f"{'plan':<{_NAME_W}}" + (
        "  " + "".join(f"{h:>{_COL_W}}" for h in ("1s", "2s", "3s", "avg"))
    ) * len(CONVENTION_NOTES)
    return [top, sub]


def _plan_rows(results: Mapping[str, EvalResult]) -> list[tuple[str, str, EvalResult]]:
    """(label, plan kind, result) for each plans file and kind, in the given order."""
    rows = []
    for name, res in results.items():
        for kind in res.kinds:
            rows.append((name if kind == "raw" else f"{name} (refined)", kind, res))
    return rows


def _floor_rows(results: Mapping[str, EvalResult]) -> list[tuple[str, EvalResult]]:
    """One GT-floor row per distinct dataset (the floor depends on the data only)."""
    seen: dict[str, str] = {}
    for name, res in results.items():
        seen.setdefault(res.metrics["plans"]["dataset"]["digest"], name)
    if len(seen) == 1:
        return [("GT floor", results[next(iter(seen.values()))])]
    return [(f"GT floor ({name})", results[name]) for name in seen.values()]


def _metric_block(results: Mapping[str, EvalResult], key: str) -> list[str]:
    title, unit, rate = METRIC_TITLES[key]
    lines = [f"{title} [{unit}]", *_header_rows()]
    for label, kind, res in _plan_rows(results):
        conv = res.metrics["convention"]
        lines.append(_row(label, {c: conv[c][kind][key] for c in conv}, rate))
    if key != "l2":
        for label, res in _floor_rows(results):
            floor = res.metrics["gt_floor"]
            lines.append(_row(label, {c: floor[c][key] for c in floor}, rate))
    return lines


def _kinematics_block(results: Mapping[str, EvalResult]) -> list[str]:
    short = {"lat_accel": "lat_acc", "curvature": "curv", "yaw_rate": "yawrate"}
    names = ("any", "any*", *(short.get(q, q) for q in KINEMATIC_QUANTITIES))
    width = _COL_W
    lines = [
        "kinematic violations [% of samples] (raw: densified to 0.1 s from v0; refined: the",
        "refiner's own knots when the plans carry them)",
        f"{'plan':<{_NAME_W}}" + "".join(f"{q:>{width}}" for q in names),
    ]
    for label, kind, res in _plan_rows(results):
        kin = res.metrics["kinematics"][kind]
        rates = [kin["any_violation_rate"], kin["fut_valid"]["any_violation_rate"]]
        rates += [kin["quantities"][q]["violation_rate"] for q in KINEMATIC_QUANTITIES]
        cells = "".join(
            f"{'-':>{width}}" if r is None else f"{100.0 * r:>{width}.1f}" for r in rates
        )
        lines.append(f"{label[:_NAME_W]:<{_NAME_W}}{cells}")
    return lines


_UNITS = {"speed": "m/s", "accel": "m/s2", "decel": "m/s2", "lat_accel": "m/s2",
          "jerk": "m/s3", "curvature": "1/m", "yaw_rate": "rad/s"}  # fmt: skip


def _sizes_block(results: Mapping[str, EvalResult]) -> list[str]:
    """Mean excess over the limit of the samples that violate it, per quantity."""
    short = {"lat_accel": "lat_acc", "curvature": "curv", "yaw_rate": "yawrate"}
    lines = [
        "kinematic violation sizes: mean excess over the limit where violated, in",
        "  " + ", ".join(f"{short.get(q, q)} {u}" for q, u in _UNITS.items()),
        f"{'plan':<{_NAME_W}}" + "".join(f"{short.get(q, q):>{_COL_W}}" for q in _UNITS),
    ]
    for label, kind, res in _plan_rows(results):
        quantities = res.metrics["kinematics"][kind]["quantities"]
        cells = [quantities[q]["mean_excess_when_violated"] for q in _UNITS]
        lines.append(f"{label[:_NAME_W]:<{_NAME_W}}" + "".join(
            f"{'-':>{_COL_W}}" if v is None else f"{v:>{_COL_W}.3f}" for v in cells))  # fmt: skip
    return lines


def _predicted_block(results: Mapping[str, EvalResult]) -> list[str]:
    """Collisions with the plans' own forecasts, raw and refined ([] when none carries any)."""
    rows = [(label, kind, res) for label, kind, res in _plan_rows(results)
            if "predicted_collision" in res.metrics]  # fmt: skip
    if not rows:
        return []
    prob = rows[0][2].metrics["predicted_collision"]["min_prob"]
    hs = [k for k in rows[0][2].metrics["predicted_collision"][rows[0][1]]]
    lines = [
        "collision with predicted agents [% of samples hitting one by h]",
        f"  (the plans' own forecasts, modes with P(det) x P(mode) >= {prob:g})",
        f"{'plan':<{_NAME_W}}" + "".join(f"{h:>{_COL_W}}" for h in hs),
    ]
    for label, kind, res in rows:
        rates = res.metrics["predicted_collision"][kind]
        lines.append(f"{label[:_NAME_W]:<{_NAME_W}}" + "".join(_num(rates[h], True) for h in hs))
    return lines


def _refine_block(results: Mapping[str, EvalResult]) -> list[str]:
    """Solver statuses, fallbacks, time and L2 shift of each refined plans file."""
    lines: list[str] = []
    for name, res in results.items():
        r = res.metrics.get("refine")
        if r is None:
            continue
        ms = res.timing.get("refine_ms") or {"samples": 0}
        shift, kin = r["l2_shift_m"], r["kinematics_accepted"]
        which = ", ".join(f"{q} {n}" for q, n in kin["per_quantity"].items() if n) or "none"
        timing = (f"median {ms['median']:.1f} ms, p95 {ms['p95']:.1f} ms per sample"
                  if ms["samples"] else "not recorded")  # fmt: skip
        lines += [
            f"refinement of {name}: {r['samples']} samples, {r['accepted']} accepted, "
            f"{r['fallbacks']} fallbacks (rate {100.0 * r['fallback_rate']:.1f}%)",
            f"  status: {', '.join(f'{k} {v}' for k, v in r['status_counts'].items())}",
            f"  refine time: {timing}",
            f"  L2 shift refined vs raw: mean {shift['all']['mean']:.3f} m, "
            f"max {shift['all']['max']:.3f} m (all samples, fallbacks 0)",
            f"  accepted plans still violating a kinematic limit: {kin['violating']} of "
            f"{kin['samples']} ({which})",
        ]
    return lines


def _summary_lines(results: Mapping[str, EvalResult]) -> list[str]:
    lines = ["conventions:"]
    for c, note in CONVENTION_NOTES.items():
        first, *rest = note.split("\n")
        lines += [f"  {c:<6} = {first}", *(f"{'':11}{r}" for r in rest)]
    lines.append("  avg    = mean of the 1 s, 2 s and 3 s values of the same convention")
    lines.append("  collision and curb rates are GT-masked: steps where the GT itself hits "
                 "do not count")  # fmt: skip
    lines.append("plans:")
    for name, res in results.items():
        m = res.metrics
        s, flags, prod, data = (
            m["samples"],
            m["flags"],
            m["plans"]["producer"],
            m["plans"]["dataset"],
        )
        skipped = f", {s['skipped']} skipped {s['skipped_reasons']}" if s["skipped"] else ""
        ignored = f", {s['ignored_records']} unknown records" if s["ignored_records"] else ""
        lines.append(
            f"  {name}: {s['evaluated']} samples ({s['fut_valid']} with a full 3 s future: "
            f"the stp3 set){skipped}{ignored}"
        )
        lines.append(
            f"    flags: ego_status_in_bev={flags['ego_status_in_bev']} "
            f"ego_status_in_planner={flags['ego_status_in_planner']} "
            f"command_source={flags['command_source']}"
        )
        lines.append(
            f"    planner {prod['planner']}, checkpoint {prod['checkpoint_sha256'] or '-'}, "
            f"config {prod['config_hash'] or '-'}"
        )
        lines.append(
            f"    dataset {data['version']}/{data['split']}, {data['samples']} samples "
            f"[{data['digest']}]"
        )
    return lines


def compare_tables(results: Mapping[str, EvalResult], metrics: Sequence[str] = ()) -> str:
    """Side-by-side tables of several evaluated plans files (name -> result), in order.

    metrics: which `METRIC_TITLES` blocks to show (default all). Rates are in %, L2 in m.
    """
    if not results:
        raise ValueError("compare_tables: no results")
    blocks = [_summary_lines(results)]
    blocks += [_metric_block(results, key) for key in (metrics or tuple(METRIC_TITLES))]
    blocks += [_kinematics_block(results), _sizes_block(results)]
    blocks += [b for b in (_predicted_block(results), _refine_block(results)) if b]
    blocks += [[f"perception of {name} (Table 3 of the paper)", *res.perception.format_lines()]
               for name, res in results.items() if res.perception is not None]  # fmt: skip
    return "\n\n".join("\n".join(b) for b in blocks) + "\n"


def format_tables(result: EvalResult) -> str:
    """The tables of one evaluated plans file (its raw and refined plans, and the GT floor)."""
    return compare_tables({result.name: result})
