"""Aggregation of `SampleMetrics` into the `stp3` and `uniad` conventions, with the GT floor.

Per-step values of a sample (step k = 1..T, T = 6 at 0.5 s):

- L2: `l2_m[k]`;
- plan collision (per detector): `collision[k] and not gt_collision[k]` (GT masking, VAD/UniAD:
  a step where the GT trajectory itself collides does not count against the plan);
- plan curb: `curb[k] and not gt_curb[k]` (the same masking, applied to road boundaries);
- GT floor (per detector and curb): `gt_collision[k]` / `gt_curb[k]`, the GT's own rate.

Conventions, for a horizon of h s ending at step n = h / 0.5:

- `stp3` (ST-P3 `evaluate.py`, VAD `compute_planner_metric_stp3`, PPAD tables): the mean of the
  per-step values over steps 1..n, averaged over the samples with `fut_valid` only (all 6
  future keyframes exist). Samples with a partial future are excluded entirely.
- `uniad` (UniAD `planning_metrics.py`, default "uniad" strategy): the per-step value at step
  n, averaged over ALL samples. A step whose GT does not exist is masked: it contributes 0 to
  the L2, collision, curb and GT-floor sums, but the sample still counts in the denominator
  (UniAD divides by the number of samples), so partial futures pull the UniAD numbers down.
- `avg`: the mean of the 1 s / 2 s / 3 s values of the same convention.

Rates are fractions (x 100 for the papers' %), L2 in metres. A convention with no samples
gives NaN (None in `to_dict`). The accumulator holds only sums (one float64 array), so
accumulators from several processes merge by addition (`merge`, or all-reduce `state`).
Slices: by command ("command:right" / "command:left" / "command:straight") and ego speed at
t0 ("speed:0-5", ... from `MetricsConfig.speed_bucket_edges_mps`), each with both conventions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ppad_opt.metrics.metrics_config import CONVENTIONS, DETECTORS, MetricsConfig
from ppad_opt.metrics.sample_metrics import SampleMetrics
from ppad_opt.types import Command

__all__ = ["ConventionResult", "PlanningAccumulator", "PlanningResult"]

# Quantity slots of the accumulator's sums, in order.
_QUANTITIES: tuple[str, ...] = (
    "l2",
    *(f"col:{d}" for d in DETECTORS),
    "curb",
    *(f"gt:{d}" for d in DETECTORS),
    "gt:curb",
)
_Q = {name: i for i, name in enumerate(_QUANTITIES)}
ALL = "all"
_STP3, _UNIAD = CONVENTIONS.index("stp3"), CONVENTIONS.index("uniad")


def _nan_to_none(x: float) -> float | None:
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class ConventionResult:
    """One convention over one sample set: values keyed by horizon ("1s", "2s", "3s", "avg").

    samples: samples in the denominator; l2: [m]; collision: detector -> horizon -> rate
    (GT-masked); curb: horizon -> rate (GT-masked).
    """

    samples: int
    l2: dict[str, float]
    collision: dict[str, dict[str, float]]
    curb: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; NaN (no samples) becomes None."""
        fix = _nan_to_none
        return {
            "samples": self.samples,
            "l2": {k: fix(v) for k, v in self.l2.items()},
            "collision": {
                d: {k: fix(v) for k, v in hv.items()} for d, hv in self.collision.items()
            },
            "curb": {k: fix(v) for k, v in self.curb.items()},
        }


@dataclass(frozen=True)
class PlanningResult:
    """Everything the eval tables print.

    conventions: "stp3" / "uniad" -> result over all samples; gt_floor: convention ->
    detector (+ "curb") -> horizon -> the GT trajectory's own collision rate; slices: slice name
    -> convention -> result.
    """

    conventions: dict[str, ConventionResult]
    gt_floor: dict[str, dict[str, dict[str, float]]]
    slices: dict[str, dict[str, ConventionResult]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready nested dict (NaN -> None)."""
        return {
            "conventions": {c: r.to_dict() for c, r in self.conventions.items()},
            "gt_floor": {
                c: {d: {k: _nan_to_none(v) for k, v in hv.items()} for d, hv in dv.items()}
                for c, dv in self.gt_floor.items()
            },
            "slices": {s: {c: r.to_dict() for c, r in cv.items()} for s, cv in self.slices.items()},
        }


class PlanningAccumulator:
    """Sums of per-step values per (group, convention); groups = "all" + slices.

    `state` is a float64 array (G, C, 1 + Q, T): slot 0 of the third axis holds the sample
    count (broadcast over T), the others the per-step sums of `_QUANTITIES`.
    """

    def __init__(self, cfg: MetricsConfig) -> None:
        self.cfg = cfg
        commands = tuple(f"command:{c.name.lower()}" for c in Command)
        self.groups: tuple[str, ...] = (ALL, *commands, *cfg.speed_buckets())
        self._g = {name: i for i, name in enumerate(self.groups)}
        shape = (len(self.groups), len(CONVENTIONS), 1 + len(_QUANTITIES), cfg.num_steps)
        self.state = np.zeros(shape, dtype=np.float64)

    def add(self, m: SampleMetrics) -> None:
        """Add one sample's metrics (its T must equal `cfg.num_steps`)."""
        t = self.cfg.num_steps
        if m.num_steps != t:
            raise ValueError(f"sample {m.sample_token}: {m.num_steps} steps, expected {t}")
        rows = np.zeros((1 + len(_QUANTITIES), t))
        rows[0] = 1.0
        rows[1 + _Q["l2"]] = m.l2_m
        for d in DETECTORS:
            gt = m.gt_collision[d]
            rows[1 + _Q[f"col:{d}"]] = m.collision[d] & ~gt
            rows[1 + _Q[f"gt:{d}"]] = gt
        rows[1 + _Q["curb"]] = m.curb & ~m.gt_curb
        rows[1 + _Q["gt:curb"]] = m.gt_curb
        uniad = rows.copy()
        uniad[1:] *= m.valid  # missing GT steps contribute 0; the sample still counts
        groups = (
            self._g[ALL],
            self._g[f"command:{Command(m.command).name.lower()}"],
            self._g[self.cfg.speed_bucket(m.speed_mps)],
        )
        for g in groups:
            if m.fut_valid:  # all steps exist: nothing to mask
                self.state[g, _STP3] += rows
            self.state[g, _UNIAD] += uniad

    def merge(self, other: PlanningAccumulator) -> None:
        """Add another accumulator's sums (same config) into this one."""
        if other.state.shape != self.state.shape or other.groups != self.groups:
            raise ValueError("PlanningAccumulator.merge: accumulators of different configs")
        self.state += other.state

    # ---------------------------------------------------------------- results

    def _convention(self, g: int, c: int) -> tuple[ConventionResult, dict[str, dict[str, float]]]:
        cfg, sums = self.cfg, self.state[g, c]
        count = float(sums[0, 0])
        per_step = sums[1:] / count if count > 0 else np.full_like(sums[1:], np.nan)
        stp3 = CONVENTIONS[c] == "stp3"

        def horizons(q: str) -> dict[str, float]:
            row = per_step[_Q[q]]
            vals = [float(row[:n].mean() if stp3 else row[n - 1]) for n in cfg.horizon_steps]
            keys = [f"{h}s" for h in cfg.horizons_s]
            return {**dict(zip(keys, vals, strict=True)), "avg": float(np.mean(vals))}

        result = ConventionResult(
            samples=round(count),
            l2=horizons("l2"),
            collision={d: horizons(f"col:{d}") for d in DETECTORS},
            curb=horizons("curb"),
        )
        floor = {d: horizons(f"gt:{d}") for d in DETECTORS}
        floor["curb"] = horizons("gt:curb")
        return result, floor

    def result(self) -> PlanningResult:
        """The tables: both conventions over all samples, GT floor, and every slice."""
        conventions: dict[str, ConventionResult] = {}
        floor: dict[str, dict[str, dict[str, float]]] = {}
        slices: dict[str, dict[str, ConventionResult]] = {}
        for ci, conv in enumerate(CONVENTIONS):
            conventions[conv], floor[conv] = self._convention(self._g[ALL], ci)
        for name in self.groups[1:]:
            slices[name] = {
                c: self._convention(self._g[name], i)[0] for i, c in enumerate(CONVENTIONS)
            }
        return PlanningResult(conventions=conventions, gt_floor=floor, slices=slices)
