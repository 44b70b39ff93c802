"""Benchmarks of the learned model's building blocks, for `ppad bench model`.

`bench_deformable_attention` times the grid_sample multi-scale deformable attention
(`deformable_attention.ms_deform_attn`) against its explicit-loop reference on one small but
realistic case (sized so the loop finishes in seconds) and checks that both agree; the target
is a speedup of at least 10x. Timings are wall-clock medians on this process's device (CPU
here) with torch's current thread count; machines are noisy, so compare numbers of one run.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from learned.perception.deformable_attention import ms_deform_attn, ms_deform_attn_reference

__all__ = [
    "DEFORMABLE_TARGET_SPEEDUP",
    "DeformableBench",
    "bench_deformable_attention",
    "format_deformable_bench",
]

DEFORMABLE_TARGET_SPEEDUP = 10.0  # fast / reference, same inputs


@dataclass(frozen=True)
class DeformableBench:
    """One deformable-attention timing: the case sizes (B, Q, heads, D per head, P points, the
    (H, W) of the L levels), the median wall time [ms] of each implementation over `repeats`
    runs, speedup = reference_ms / fast_ms, and the largest |fast - reference| of the outputs."""

    batch: int
    num_queries: int
    num_heads: int
    head_dims: int
    num_points: int
    level_shapes: tuple[tuple[int, int], ...]
    repeats: int
    fast_ms: float
    reference_ms: float
    speedup: float
    max_abs_diff: float
    target_speedup: float = DEFORMABLE_TARGET_SPEEDUP

    @property
    def num_levels(self) -> int:
        return len(self.level_shapes)

    @property
    def meets_target(self) -> bool:
        return self.speedup >= self.target_speedup


def _median_ms(fn: Callable[[], torch.Tensor], repeats: int) -> tuple[float, torch.Tensor]:
    """(median wall time [ms] of `repeats` calls of `fn`, the last result)."""
    times, out = [], torch.empty(0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), out


def bench_deformable_attention(
    repeats: int = 3,
    seed: int = 0,
    *,
    batch: int = 1,
    num_queries: int = 200,
    num_heads: int = 4,
    head_dims: int = 16,
    num_points: int = 4,
    level_shapes: tuple[tuple[int, int], ...] = ((12, 20), (6, 10)),
) -> DeformableBench:
    """Time `ms_deform_attn` against `ms_deform_attn_reference` (float32, CPU, no autograd) on
    random values, sampling locations uniform in [-0.1, 1.1] (some outside the maps) and
    softmax-normalised weights; the fast one gets one untimed warm-up call."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    gen = torch.Generator().manual_seed(seed)
    n_levels, total = len(level_shapes), sum(h * w for h, w in level_shapes)
    value = torch.randn(batch, total, num_heads, head_dims, generator=gen)
    loc_shape = (batch, num_queries, num_heads, n_levels, num_points, 2)
    locations = torch.rand(loc_shape, generator=gen) * 1.2 - 0.1
    logits = torch.randn(batch, num_queries, num_heads, n_levels * num_points, generator=gen)
    weights = logits.softmax(-1).view(loc_shape[:5])
    args = (value, torch.tensor(level_shapes), locations, weights)
    with torch.no_grad():
        ms_deform_attn(*args)
        fast_ms, fast = _median_ms(lambda: ms_deform_attn(*args), repeats)
        reference_ms, reference = _median_ms(lambda: ms_deform_attn_reference(*args), repeats)
    return DeformableBench(
        batch=batch,
        num_queries=num_queries,
        num_heads=num_heads,
        head_dims=head_dims,
        num_points=num_points,
        level_shapes=tuple((int(h), int(w)) for h, w in level_shapes),
        repeats=repeats,
        fast_ms=fast_ms,
        reference_ms=reference_ms,
        speedup=reference_ms / fast_ms,
        max_abs_diff=float((fast - reference).abs().max()),
    )


def format_deformable_bench(result: DeformableBench) -> str:
    """A small table of `result`: the case, both timings, the speedup against its target."""
    r = result
    levels = ", ".join(f"{h}x{w}" for h, w in r.level_shapes)
    met = "met" if r.meets_target else "NOT met"
    rows = [
        f"deformable attention: B={r.batch} Q={r.num_queries} heads={r.num_heads} "
        f"D={r.head_dims} L={r.num_levels} ({levels}) P={r.num_points}, "
        f"median of {r.repeats}",
        f"  {'implementation':<24}{'ms':>12}",
        f"  {'grid_sample (fast)':<24}{r.fast_ms:>12.3f}",
        f"  {'python loop (reference)':<24}{r.reference_ms:>12.3f}",
        f"  speedup {r.speedup:.1f}x (target >= {r.target_speedup:g}x: {met}), "
        f"max |fast - reference| {r.max_abs_diff:.2e}",
    ]
    return "\n".join(rows)
