"""Arc-length parameterised 2D polylines: the geometric primitive of the world's road map."""

from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property

import numpy as np


def interp_scalar(x: float, xs: list[float], ys: list[float]) -> float:
    """np.interp for one scalar on Python lists (clamped), ~10x faster than numpy for scalars."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect_right(xs, x) - 1
    t = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + t * (ys[i + 1] - ys[i])


@dataclass(frozen=True)
class Polyline:
    """A planar polyline in the map frame.

    xy: (N, 2) metres, N >= 2, no repeated consecutive points;
    s: (N,) cumulative arc length [m], s[0] = 0.
    """

    xy: np.ndarray
    s: np.ndarray

    @staticmethod
    def from_points(xy: np.ndarray) -> "Polyline":
        """Build from (N, 2) points, dropping consecutive duplicates (< 1 mm apart)."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2:
            raise ValueError(f"Polyline: expected (N>=2, 2) points, got {xy.shape}")
        keep = np.ones(len(xy), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-3
        xy = xy[keep]
        if len(xy) < 2:
            raise ValueError("Polyline: all points coincide")
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        return Polyline(xy, np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def interpolate(self, s: np.ndarray | float) -> np.ndarray:
        """Points at arc lengths `s` (...,) -> (..., 2); s is clamped to [0, length]."""
        s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        x = np.interp(s_arr, self.s, self.xy[:, 0])
        y = np.interp(s_arr, self.s, self.xy[:, 1])
        return np.stack([x, y], axis=-1)

    @cached_property
    def _lists(self) -> tuple[list[float], list[float], list[float]]:
        return self.s.tolist(), self.xy[:, 0].tolist(), self.xy[:, 1].tolist()

    def point_at(self, s: float) -> tuple[float, float]:
        """Fast scalar version of `interpolate`: (x, y) at arc length s (clamped)."""
        ss, xs, ys = self._lists
        return interp_scalar(s, ss, xs), interp_scalar(s, ss, ys)

    def heading(self, s: np.ndarray | float) -> np.ndarray:
        """Tangent heading [rad] at arc lengths `s` (...,), from the containing segment."""
        s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        idx = np.clip(np.searchsorted(self.s, s_arr, side="right") - 1, 0, len(self.s) - 2)
        d = self.xy[idx + 1] - self.xy[idx]
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature [1/m] (left positive) at `s`, by differencing headings over 2 m."""
        s_arr = np.asarray(s, dtype=np.float64)
        h = 1.0
        a = self.heading(s_arr - h)
        b = self.heading(s_arr + h)
        ds = np.clip(s_arr + h, 0, self.length) - np.clip(s_arr - h, 0, self.length)
        dyaw = np.angle(np.exp(1j * (b - a)))
        return np.where(ds > 1e-6, dyaw / np.maximum(ds, 1e-6), 0.0)

    def normal(self, s: np.ndarray | float) -> np.ndarray:
        """Unit left normal (..., 2) at `s`."""
        yaw = self.heading(s)
        return np.stack([-np.sin(yaw), np.cos(yaw)], axis=-1)

    def resample(self, step_m: float) -> "Polyline":
        """Uniformly resampled copy with spacing <= step_m (end points kept)."""
        n = max(2, int(np.ceil(self.length / step_m)) + 1)
        return Polyline.from_points(self.interpolate(np.linspace(0.0, self.length, n)))

    def offset(self, d_m: float) -> "Polyline":
        """Parallel curve at lateral distance d_m (left positive), using vertex normals."""
        t = np.gradient(self.xy, axis=0)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        n = np.stack([-t[:, 1], t[:, 0]], axis=1)
        return Polyline.from_points(self.xy + d_m * n)

    def reversed(self) -> "Polyline":
        return Polyline.from_points(self.xy[::-1].copy())

    def slice(self, s0: float, s1: float, step_m: float = 0.5) -> "Polyline":
        """The part between arc lengths s0 < s1, sampled every <= step_m."""
        if not s1 > s0:
            raise ValueError(f"Polyline.slice: need s1 > s0, got {s0}, {s1}")
        n = max(2, int(np.ceil((s1 - s0) / step_m)) + 1)
        return Polyline.from_points(self.interpolate(np.linspace(s0, s1, n)))

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest-point projection of (K, 2) points -> (s (K,), signed lateral d (K,)).

        d is positive to the left of the direction of travel.
        """
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        a = self.xy[:-1]
        ab = self.xy[1:] - a
        len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        ap = p[:, None, :] - a[None]
        u = np.clip(np.einsum("kij,ij->ki", ap, ab) / len2, 0.0, 1.0)
        foot = a[None] + u[..., None] * ab[None]
        dist2 = np.einsum("kij,kij->ki", p[:, None] - foot, p[:, None] - foot)
        j = np.argmin(dist2, axis=1)
        k = np.arange(len(p))
        s = self.s[j] + u[k, j] * np.sqrt(len2[j])
        cross = ab[j, 0] * ap[k, j, 1] - ab[j, 1] * ap[k, j, 0]
        d = np.sign(cross) * np.sqrt(dist2[k, j])
        return s, d


def bezier(p0: np.ndarray, c0: np.ndarray, c1: np.ndarray, p1: np.ndarray, n: int) -> np.ndarray:
    """Cubic Bezier through control points (2,) each -> (n, 2) points."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1


def unit(yaw: float) -> np.ndarray:
    """Unit vector (2,) of heading yaw [rad]."""
    return np.array([np.cos(yaw), np.sin(yaw)])
