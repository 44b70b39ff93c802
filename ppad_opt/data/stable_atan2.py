"""`atan2` whose result does not depend on where numpy places the arrays in memory.

Why the converter does not call `np.arctan2` (issue 13 case 7): on a CPU with AVX512_SKX,
numpy 1.26's float64 `arctan2` loop uses the SVML kernel only when the output does not
overlap the inputs, and otherwise the scalar libm `atan2`. The overlap test is conservative:
it takes a strided input such as `heading[:, 1]` to end 8 bytes past its own buffer, so when
malloc places the output right after it (which depends on the heap's history, e.g. on
PYTHONHASHSEED), the libm branch runs. The two differ by 1 ulp on about a quarter of the
inputs, so one dataroot gave caches with different checksums from run to run. Without AVX512
numpy uses libm throughout, so `np.arctan2` also differs between machines.

`atan2` here calls libm (`math.atan2`) once per element: the same value for the same inputs
in every run, whatever the layout or the CPU features. It costs about 0.3 us per element
against 0.05 us: 60 ms for the 178k yaws of the demo train split (400 samples), ~1% of it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["atan2"]


def atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Elementwise atan2(y, x) [rad] in [-pi, pi] of two equally shaped float arrays (...)."""
    y = np.asarray(y, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if y.shape != x.shape:
        raise ValueError(f"atan2: y has shape {y.shape}, x has shape {x.shape}")
    values = map(math.atan2, y.ravel().tolist(), x.ravel().tolist())
    return np.fromiter(values, dtype=np.float64, count=y.size).reshape(y.shape)
