"""The numba kernels of `ppad_opt.kinematics` against the numpy expressions they replaced,
bitwise: zero, -0, tiny, NaN and inf velocities, stopping and reversing, speeds at the heading
threshold, strided / read-only inputs, K = 0 and 1. Only a NaN's sign may differ, where two NaNs
meet in a product or sum (which one x86 returns depends on the compiler's operand order). The
kernel gets numpy's atan2 and cube: numpy computes those with SVML or libm depending on where
its output lands in memory, so they may differ by an ulp between calls."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.kinematics import (
    KINEMATIC_QUANTITIES,
    MIN_SPEED_FOR_HEADING_MPS,
    KinematicLimits,
    _along_heading_kernel,
    check_kinematics,
    dense_from_states,
    kinematic_values,
)

MIN = MIN_SPEED_FOR_HEADING_MPS


def numpy_along_heading(
    velocity: np.ndarray, accel: np.ndarray, raw: np.ndarray
) -> list[np.ndarray]:
    """(heading, lon, lat, curvature, yaw_rate): the numpy code the kernel replaced, given raw =
    np.arctan2(v_y, v_x)."""
    vx, vy, ax, ay = velocity[:, 0], velocity[:, 1], accel[:, 0], accel[:, 1]
    speed = np.hypot(vx, vy)
    idx = np.where(speed >= MIN, np.arange(speed.shape[0]), -1)
    last = np.maximum.accumulate(idx)
    heading = np.where(last >= 0, raw[np.maximum(last, 0)], np.pi / 2)
    c, s = np.cos(heading), np.sin(heading)
    curvature = (vx * ay - vy * ax) / np.maximum(speed, MIN) ** 3
    curvature[speed < MIN] = 0.0
    return [heading, ax * c + ay * s, ay * c - ax * s, curvature, curvature * speed]


def numpy_value_rows(d) -> np.ndarray:
    lon = d.lon_accel
    return np.stack([d.speed, np.maximum(lon, 0.0), np.maximum(-lon, 0.0), np.abs(d.lat_accel),
                     np.hypot(d.jerk[:, 0], d.jerk[:, 1]), np.abs(d.curvature),
                     np.abs(d.yaw_rate)])  # fmt: skip


def cases(rng: np.random.Generator, k: int):
    s = np.linspace(6.0, -3.0, k)  # braking through a stop into reversing, along +y
    yield np.stack([np.zeros(k), s], 1), np.stack([np.zeros(k), np.full(k, -3.0)], 1)
    yield np.zeros((k, 2)), np.zeros((k, 2))
    yield np.full((k, 2), -0.0), np.full((k, 2), -0.0)
    yield rng.normal(0, 1e-200, (k, 2)), rng.normal(0, 1e-3, (k, 2))
    th = rng.uniform(-np.pi, np.pi, k)  # speeds at the threshold, just under and over
    sp = MIN + rng.choice([-1e-16, 0.0, 1e-16], k)
    yield np.stack([sp * np.cos(th), sp * np.sin(th)], 1), rng.normal(size=(k, 2))
    yield np.tile([MIN, 0.0], (k, 1)), rng.normal(size=(k, 2))
    v, a = rng.normal(0, 3, (k, 2)), rng.normal(size=(k, 2))
    v[: k // 2] *= 1e-3  # slow start: +y until the first fast knot
    v[rng.random(k) < 0.2] = np.nan
    v[rng.random(k) < 0.1, 0] = -np.inf
    a[rng.random(k) < 0.2, 1] = -np.nan
    yield v, a
    yield rng.normal(0, 1e110, (k, 2)), rng.normal(0, 1e110, (k, 2))  # the cube overflows
    w = rng.normal(0, 3, (k, 4))
    ro = rng.normal(size=(k, 2))
    ro.setflags(write=False)
    yield w[:, ::2], ro  # a strided and a read-only input


def bits(x: object) -> bytes:
    """The bytes of x with every NaN made +NaN."""
    a = np.asarray(x)
    return np.where(np.isnan(a), np.nan, a).tobytes()


@pytest.mark.parametrize("k", [0, 1, 2, 7, 31, 301])
def test_kernels_equal_the_numpy_expressions_bit_for_bit(k: int) -> None:
    rng = np.random.default_rng(k)
    limits = (KinematicLimits(), KinematicLimits(*rng.uniform(0.01, 2.0, 7)))
    for velocity, accel in cases(rng, k):
        with np.errstate(all="ignore"):
            d = dense_from_states(rng.normal(size=(k, 2)), velocity, accel, 0.1)
            speed = np.hypot(velocity[:, 0], velocity[:, 1])
            raw = np.arctan2(velocity[:, 1], velocity[:, 0])
            cube = np.maximum(speed, MIN) ** 3
            want = numpy_along_heading(velocity, accel, raw)
            got = _along_heading_kernel(velocity, accel, speed, raw, cube)
        assert [bits(g) for g in got] == [bits(w) for w in want]
        public = [d.heading, d.lon_accel, d.lat_accel, d.curvature, d.yaw_rate]
        for p, w in zip(public, want, strict=True):  # an ulp apart at most, through raw
            np.testing.assert_allclose(p, w, rtol=1e-13, atol=1e-13)
        values = numpy_value_rows(d)
        assert [bits(kinematic_values(d)[q]) for q in KINEMATIC_QUANTITIES] == [
            bits(v) for v in values
        ]
        for lim in limits:
            bound = np.array([lim.as_dict()[q] for q in KINEMATIC_QUANTITIES])
            report = check_kinematics(d, lim)
            peak = np.stack(list(kinematic_values(d).values())).max(axis=1, initial=0.0)
            got_peak = np.array(list(report.max_value.values()))
            assert got_peak.tobytes() == peak.tobytes()  # NaN signs included
            assert (
                list(report.violating_knots.values()) == (values > bound[:, None]).sum(1).tolist()
            )


def test_batched_states_are_refused() -> None:
    states = np.ones((4, 31, 2))
    with pytest.raises(ValueError, match="expected"):
        dense_from_states(states, states, states, 0.1)
