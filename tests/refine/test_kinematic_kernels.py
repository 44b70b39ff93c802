"""`fill_kinematic_rows`' numba kernel against the numpy formulas of its rows (bitwise): the
coefficient blocks, the bounds with and without lat / lon scales and margin, the zero-cone
equality rows and the inactive cone rows of the first pass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from refine import RefineConfig
from refine.kinematic_rows import fill_kinematic_rows, lateral_accel_bound
from refine.layout import layout_for

CFG = RefineConfig()
K = CFG.num_knots
LAYOUT = layout_for(K, 2)
RNG = np.random.default_rng(7)
HEADING = RNG.uniform(-np.pi, np.pi, K)
HEADING[3] = 0.0  # exact zero sines: signed zeros in the normals
SPEED = RNG.uniform(0.0, 18.0, K)
SPEED[5] = 0.0


def filled(**kw: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """coo, l, u after one call on NaN-filled arrays (every entry it owns is written)."""
    coo = np.full(LAYOUT.A_perm.shape[0], np.nan)
    l, u = np.full(LAYOUT.m, np.nan), np.full(LAYOUT.m, np.nan)  # noqa: E741
    fill_kinematic_rows(coo, l, u, LAYOUT, HEADING, SPEED, CFG, **kw)  # type: ignore[arg-type]
    return coo, l, u


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(
        np.asarray(a, float).view(np.uint64), np.asarray(b, float).view(np.uint64)
    )


@pytest.mark.parametrize("margin", [None, 0.1])
@pytest.mark.parametrize("cone", [None, np.linspace(0.3, 0.0, K)])
def test_blocks_match_the_numpy_formulas(margin: float | None, cone: np.ndarray | None) -> None:
    coo, _, _ = filled(cone=cone, margin=margin)
    scale = 1.0 - (CFG.row_margin if margin is None else margin)
    t = np.stack([np.cos(HEADING), np.sin(HEADING)], 1)[1:]
    n = np.stack([-t[:, 1], t[:, 0]], 1)
    w = scale * CFG.limits.max_yaw_rate_rps * t
    c = np.tan(CFG.max_heading_deviation_rad if cone is None else cone[1:])[..., None]
    expect = {
        "speed": t, "lon_accel": t, "lat_accel": n,
        "yaw_rate": np.concatenate([np.hstack([n, -w]), np.hstack([-n, -w])]),
        "heading": np.concatenate([n - c * t, -n - c * t]),
    }  # fmt: skip
    for fam, block in expect.items():
        assert same(LAYOUT.A_block(coo, fam), block), fam
    assert np.isnan(LAYOUT.A_block(coo, "jerk")).all()  # the constant entries are not touched


@pytest.mark.parametrize("scaled", [False, True])
def test_bounds(scaled: bool) -> None:
    lat, lon = RNG.uniform(0.2, 1.0, K), RNG.uniform(0.2, 1.0, K)
    kw = {"lat_scale": lat, "lon_scale": lon} if scaled else {}
    _, l, u = filled(margin=0.1, **kw)  # noqa: E741
    lim, r = CFG.limits, LAYOUT.rows
    f_lat, f_lon = (lat[1:], lon[1:]) if scaled else (1.0, 1.0)
    b = lateral_accel_bound(SPEED[1:], CFG, 0.1) * f_lat
    assert same(l[r["lat_accel"]], -b) and same(u[r["lat_accel"]], b)
    assert same(l[r["lon_accel"]], np.broadcast_to(-0.9 * lim.max_decel_mps2 * f_lon, K - 1))
    assert same(u[r["lon_accel"]], np.broadcast_to(0.9 * lim.max_accel_mps2 * f_lon, K - 1))
    assert (l[r["speed"]] == 0.0).all() and (u[r["speed"]] == 0.9 * lim.max_speed_mps).all()
    assert (l[r["yaw_rate"]] == -np.inf).all() and (u[r["yaw_rate"]] == 0.0).all()
    j = 0.9 * lim.max_jerk_mps3 * math.cos(math.pi / 8) * CFG.knot_dt_s
    assert (l[r["jerk"]] == -j).all() and (u[r["jerk"]] == j).all()
    assert np.isnan(l[r["trust"]]).all()  # other families are not touched


def test_heading_rows_zero_cone_and_none() -> None:
    cone = np.full(K, 0.2)
    cone[-6:] = 0.0  # the stopping tail
    _, l, u = filled(cone=cone)  # noqa: E741
    hr = LAYOUT.rows["heading"]
    left, right = slice(hr.start, hr.start + K - 1), slice(hr.start + K - 1, hr.stop)
    zero = cone[1:] == 0.0
    assert same(l[left], np.where(zero, 0.0, -np.inf)) and (u[left] == 0.0).all()
    assert (l[right] == -np.inf).all() and same(u[right], np.where(zero, np.inf, 0.0))
    _, l, u = filled()  # noqa: E741
    assert (l[hr] == -np.inf).all() and (u[hr] == np.inf).all()


def test_given_tangent_is_the_headings() -> None:
    tangent = np.stack([np.cos(HEADING), np.sin(HEADING)], 1)
    cone = np.full(K, 0.1)
    for a, b in zip(filled(cone=cone), filled(cone=cone, tangent=tangent), strict=True):
        assert same(a, b)
