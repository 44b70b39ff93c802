"""Arc-length polylines on shapes with answers known by hand: an L, a straight line, a circle."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppad_opt.world.polyline import Polyline, bezier, interp_scalar, unit


def l_shape() -> Polyline:
    """3 m east then 4 m north: length 7, corner at s = 3."""
    return Polyline.from_points(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]))


def diagonal_line() -> Polyline:
    """(0, 0) -> (10, 10), heading 45 deg, sampled every ~1.4 m."""
    return Polyline.from_points(np.linspace([0.0, 0.0], [10.0, 10.0], 11))


def circle(radius_m: float, counter_clockwise: bool = True, step_m: float = 0.25) -> Polyline:
    """Three quarters of a circle about the origin starting at (R, 0)."""
    n = int(np.ceil(1.5 * np.pi * radius_m / step_m)) + 1
    theta = np.linspace(0.0, 1.5 * np.pi, n) * (1.0 if counter_clockwise else -1.0)
    return Polyline.from_points(radius_m * np.stack([np.cos(theta), np.sin(theta)], axis=1))


def test_l_shape_arc_length_and_interpolation() -> None:
    line = l_shape()
    assert line.length == pytest.approx(7.0)
    np.testing.assert_allclose(line.s, [0.0, 3.0, 7.0])
    expected = {0.0: (0, 0), 1.5: (1.5, 0), 3.0: (3, 0), 5.0: (3, 2), 7.0: (3, 4)}
    for s, xy in expected.items():
        np.testing.assert_allclose(line.interpolate(s), xy, atol=1e-12)
    # clamped beyond the ends
    np.testing.assert_allclose(line.interpolate(-2.0), (0, 0))
    np.testing.assert_allclose(line.interpolate(9.0), (3, 4))
    # vectorised: (..., ) -> (..., 2)
    assert line.interpolate(np.zeros((2, 3))).shape == (2, 3, 2)


def test_point_at_agrees_with_interpolate() -> None:
    line = circle(7.0)
    for s in np.linspace(-1.0, line.length + 1.0, 57):
        np.testing.assert_allclose(line.point_at(float(s)), line.interpolate(s), atol=1e-9)


def test_interp_scalar_clamps_and_interpolates() -> None:
    xs, ys = [0.0, 1.0, 3.0], [10.0, 20.0, 0.0]
    assert interp_scalar(-1.0, xs, ys) == 10.0
    assert interp_scalar(0.5, xs, ys) == pytest.approx(15.0)
    assert interp_scalar(2.0, xs, ys) == pytest.approx(10.0)
    assert interp_scalar(5.0, xs, ys) == 0.0


def test_from_points_drops_duplicates_and_rejects_degenerate_input() -> None:
    line = Polyline.from_points(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0001]]))
    assert line.xy.shape == (2, 2)
    with pytest.raises(ValueError, match="all points coincide"):
        Polyline.from_points(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"\(N>=2, 2\)"):
        Polyline.from_points(np.zeros((1, 2)))


def test_straight_line_heading_normal_and_zero_curvature() -> None:
    line = diagonal_line()
    s = np.linspace(0.0, line.length, 23)
    np.testing.assert_allclose(line.heading(s), np.pi / 4)
    np.testing.assert_allclose(line.normal(s), np.tile([-(0.5**0.5), 0.5**0.5], (23, 1)))
    np.testing.assert_allclose(line.curvature(s), 0.0, atol=1e-9)


@pytest.mark.parametrize("counter_clockwise", [True, False])
def test_circle_heading_normal_and_curvature(counter_clockwise: bool) -> None:
    radius = 20.0
    line = circle(radius, counter_clockwise)
    sign = 1.0 if counter_clockwise else -1.0
    s = np.linspace(2.0, line.length - 2.0, 40)
    theta = sign * s / radius
    tangent = theta + sign * np.pi / 2
    # headings come from the containing 0.25 m chord: within half a chord angle
    err = np.angle(np.exp(1j * (line.heading(s) - tangent)))
    assert np.abs(err).max() < 0.25 / radius
    # the left normal points to the centre on a left turn, away from it on a right turn
    radial = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    np.testing.assert_allclose(line.normal(s), -sign * radial, atol=0.25 / radius)
    # left turns have positive curvature
    np.testing.assert_allclose(line.curvature(s), sign / radius, rtol=0.02)


def test_curvature_is_zero_where_the_line_has_no_length() -> None:
    line = Polyline.from_points(np.array([[0.0, 0.0], [1e-2, 0.0]]))
    assert line.curvature(0.005) == pytest.approx(0.0)


def test_offset_of_straight_line_is_parallel_at_distance() -> None:
    line = Polyline.from_points(np.array([[0.0, 0.0], [4.0, 0.0], [10.0, 0.0]]))
    left, right = line.offset(2.0), line.offset(-1.5)
    np.testing.assert_allclose(left.xy, [[0, 2], [4, 2], [10, 2]], atol=1e-12)
    np.testing.assert_allclose(right.xy[:, 1], -1.5)
    assert left.length == pytest.approx(10.0)


def test_offset_of_circle_changes_its_radius() -> None:
    line = circle(20.0)
    inner = line.offset(3.0)  # left of a counter-clockwise circle = towards the centre
    np.testing.assert_allclose(np.linalg.norm(inner.xy, axis=1), 17.0, atol=1e-3)
    assert inner.length == pytest.approx(line.length * 17.0 / 20.0, rel=1e-3)


@pytest.mark.parametrize(
    ("point", "s", "d"),
    [((3.0, 2.0), 3.0, 2.0), ((7.0, -1.5), 7.0, -1.5), ((0.0, 0.7), 0.0, 0.7), ((5, 0), 5, 0)],
)
def test_project_beside_straight_segment_is_exact(point: tuple, s: float, d: float) -> None:
    line = Polyline.from_points(np.array([[0.0, 0.0], [10.0, 0.0]]))
    s_got, d_got = line.project(np.array([point]))
    assert s_got.shape == d_got.shape == (1,)
    assert s_got[0] == pytest.approx(s, abs=1e-12)
    assert d_got[0] == pytest.approx(d, abs=1e-12)


def test_project_past_the_end_clamps_to_the_end_point() -> None:
    line = Polyline.from_points(np.array([[0.0, 0.0], [10.0, 0.0]]))
    s, d = line.project(np.array([[13.0, 4.0], [-3.0, -4.0]]))
    np.testing.assert_allclose(s, [10.0, 0.0])
    np.testing.assert_allclose(d, [5.0, -5.0])


def test_slice_keeps_geometry() -> None:
    line = l_shape()
    part = line.slice(2.0, 5.0)  # samples every 0.5 m, so the corner at s = 3 is kept
    assert part.length == pytest.approx(3.0)
    np.testing.assert_allclose(part.xy[0], (2, 0))
    np.testing.assert_allclose(part.xy[-1], (3, 2))
    _, d = line.project(part.xy)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="s1 > s0"):
        line.slice(4.0, 4.0)


def test_resample_keeps_geometry_and_end_points() -> None:
    line = circle(10.0, step_m=0.1)
    coarse = line.resample(0.7)
    np.testing.assert_allclose(coarse.xy[[0, -1]], line.xy[[0, -1]], atol=1e-12)
    assert np.diff(coarse.s).max() <= 0.7 + 1e-9
    _, d = line.project(coarse.xy)
    np.testing.assert_allclose(d, 0.0, atol=1e-9)  # resampled points lie on the original
    assert coarse.length == pytest.approx(line.length, rel=1e-3)


def test_reversed_keeps_geometry_and_flips_direction() -> None:
    line = circle(15.0)
    back = line.reversed()
    np.testing.assert_allclose(back.xy, line.xy[::-1])
    assert back.length == pytest.approx(line.length)
    s, d = line.project(np.array([[14.0, 1.0]]))
    s_back, d_back = back.project(np.array([[14.0, 1.0]]))
    assert s_back[0] == pytest.approx(line.length - s[0])
    assert d_back[0] == pytest.approx(-d[0])
    mid = line.length / 2
    dyaw = np.angle(np.exp(1j * (back.heading(mid) - line.heading(mid) - np.pi)))
    assert abs(dyaw) < 0.05


def test_bezier_and_unit() -> None:
    pts = bezier(np.zeros(2), np.array([1.0, 0.0]), np.array([2.0, 0.0]), np.array([3.0, 0.0]), 4)
    np.testing.assert_allclose(pts, [[0, 0], [1, 0], [2, 0], [3, 0]], atol=1e-12)
    np.testing.assert_allclose(unit(np.pi / 2), (0, 1), atol=1e-12)


def gentle_curve() -> Polyline:
    """A 60 m S-bend (cubic Bezier) sampled every 0.5 m, like a generated road reference."""
    pts = bezier(
        np.zeros(2), np.array([20.0, 8.0]), np.array([40.0, -8.0]), np.array([60.0, 0]), 400
    )
    return Polyline.from_points(pts).resample(0.5)


GENTLE = gentle_curve()
# largest heading change between consecutive chords [rad] (~0.02 at the ends of the S)
GENTLE_MAX_TURN = float(np.abs(np.diff(np.unwrap(GENTLE.heading(GENTLE.s[:-1])))).max())


@settings(max_examples=200, deadline=None)
@given(
    s=st.floats(min_value=1.0, max_value=GENTLE.length - 1.0),
    d=st.floats(min_value=-2.0, max_value=2.0),
)
def test_project_inverts_offset_from_the_curve(s: float, d: float) -> None:
    point = GENTLE.interpolate(s) + d * GENTLE.normal(s)
    s_got, d_got = GENTLE.project(point[None])
    # next to a vertex on the inner side the nearest point may sit on the neighbouring chord,
    # turned by up to GENTLE_MAX_TURN: s then moves by up to |d| tan(turn), d to second order
    assert s_got[0] == pytest.approx(s, abs=abs(d) * np.tan(GENTLE_MAX_TURN) + 1e-6)
    assert d_got[0] == pytest.approx(d, abs=1e-3)
