"""The report's histograms: each constraint of the raw plans against the refined ones.

One PNG of small panels (matplotlib, Agg canvas: no display needed): per kinematic quantity,
the per-sample peak divided by its limit (1 = at the limit, the red line; raw and refined
overlaid on the same bins), then the mean L2 to the GT [m], the L2 shift of refinement [m] and
the refiner's time per sample [ms]. Panels whose data are missing say so.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ppad_opt.atomic import atomic_write_bytes
from ppad_opt.evaluation.samples import SampleEval
from ppad_opt.kinematics import KINEMATIC_QUANTITIES

__all__ = ["histograms_png"]

_COLOURS = {"raw": "#d62728", "refined": "#1f77b4"}
_DPI = 110


def _panel(
    ax: Any, title: str, data: Mapping[str, np.ndarray], unit: str, limit: float | None
) -> None:
    values = [v[np.isfinite(v)] for v in data.values()]
    if not values or not any(v.size for v in values):
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(title, fontsize=9)
        return
    top = max(float(v.max()) for v in values if v.size)
    hi = max(top, (limit or 0.0) * 1.2, 1e-6)
    bins = np.linspace(0.0, hi, 31)
    for kind, clean in zip(data, values, strict=True):
        ax.hist(np.clip(clean, 0.0, hi), bins=bins, histtype="stepfilled", alpha=0.45,
                color=_COLOURS.get(kind, "grey"), label=f"{kind} (n={clean.size})")  # fmt: skip
    if limit is not None:
        ax.axvline(limit, color="black", linestyle="--", linewidth=1.0, label="limit")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(unit, fontsize=8)
    ax.set_ylabel("samples", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7)


def histograms_png(
    evals: Sequence[SampleEval], limits: Mapping[str, float], out_png: str | Path
) -> Path:
    """Write the histogram sheet (module docstring) of `evals` to out_png; returns the path."""
    kinds: list[str] = [k for k in ("raw", "refined") if evals and k in evals[0].metrics]
    panels: list[tuple[str, dict[str, np.ndarray], str, float | None]] = []
    for q in KINEMATIC_QUANTITIES:
        ratio = {
            k: np.array([s.kinematics[k].max_value[q] / limits[q] for s in evals]) for k in kinds
        }
        panels.append((f"{q}: peak / limit", ratio, "peak / limit [-]", 1.0))
    l2 = {
        k: np.array([s.metrics[k].l2_m[s.metrics[k].valid.astype(bool)].mean()
                     if s.metrics[k].valid.any() else np.nan for s in evals])
        for k in kinds
    }  # fmt: skip
    panels.append(("mean L2 to the GT plan", l2, "m", None))
    refined = "refined" in kinds
    panels.append(
        (
            "L2 shift refined vs raw",
            {"refined": np.array([s.shift_m for s in evals])} if refined else {},
            "m",
            None,
        )
    )
    ms = np.array([s.refine_ms for s in evals if s.refine_ms is not None], dtype=np.float64)
    panels.append(("refine time per sample", {"refined": ms} if ms.size else {}, "ms", None))
    cols = 4
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(4.0 * cols, 3.0 * rows), dpi=_DPI)
    FigureCanvasAgg(fig)
    for i, (title, data, unit, limit) in enumerate(panels):
        _panel(fig.add_subplot(rows, cols, i + 1), title, data, unit, limit)
    fig.suptitle(f"constraints of {len(evals)} samples, raw vs refined", fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(Path(out_png), buf.getvalue())
