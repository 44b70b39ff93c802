"""Densification and kinematic checks on plans whose kinematics are known by hand."""

import dataclasses

import numpy as np
import pytest

from ppad_opt.kinematics import (
    KINEMATIC_QUANTITIES,
    KinematicLimits,
    check_kinematics,
    densify,
)

STEPS = 0.5 * np.arange(1, 7)


def test_straight_constant_speed_densifies_to_constant_speed():
    v = 8.0
    plan = np.column_stack([np.zeros(6), v * STEPS])
    d = densify(plan, np.array([0.0, v]))
    assert d.t.shape == (31,) and np.allclose(d.t, 0.1 * np.arange(31))
    assert np.allclose(d.xy[0], 0) and np.allclose(d.xy[5::5], plan)
    assert np.allclose(d.speed, v) and np.allclose(d.heading, np.pi / 2)
    for q in (d.lon_accel, d.lat_accel, d.curvature, d.yaw_rate, d.jerk):
        assert np.allclose(q, 0, atol=1e-9)
    assert not check_kinematics(d, KinematicLimits()).any_violation


def test_constant_acceleration_is_reproduced_exactly():
    a, v0 = 2.0, 4.0  # y = v0 t + a t^2 / 2 is a cubic: the spline reproduces it
    plan = np.column_stack([np.zeros(6), v0 * STEPS + 0.5 * a * STEPS**2])
    d = densify(plan, np.array([0.0, v0]))
    assert np.allclose(d.speed, v0 + a * d.t)
    assert np.allclose(d.lon_accel, a) and np.allclose(d.lat_accel, 0, atol=1e-9)
    assert np.allclose(d.jerk, 0, atol=1e-9)


@pytest.mark.parametrize(("radius", "speed"), [(20.0, 5.0), (50.0, 10.0), (10.0, 3.0)])
def test_circle_gives_curvature_one_over_r_and_lateral_accel_v2_over_r(radius, speed):
    # left turn starting at the origin heading +y: centre at (-R, 0)
    omega = speed / radius
    ang = omega * STEPS
    plan = np.column_stack([radius * (np.cos(ang) - 1.0), radius * np.sin(ang)])
    d = densify(plan, np.array([0.0, speed]))
    # spline error of a circle sampled every 0.5 s: < 0.3 % inside, < 2 % at the free far end
    assert np.allclose(d.speed, speed, rtol=0.001)
    assert np.allclose(d.curvature, 1.0 / radius, rtol=0.02)
    assert np.allclose(d.curvature[:-5], 1.0 / radius, rtol=0.003)
    assert np.allclose(d.lat_accel, speed**2 / radius, rtol=0.02)
    assert np.allclose(d.yaw_rate, omega, rtol=0.02)
    assert np.allclose(d.lon_accel, 0.0, atol=0.02 * speed**2 / radius)


def test_standing_still_holds_the_heading_forward_and_has_no_curvature():
    d = densify(np.zeros((6, 2)), np.zeros(2))
    assert np.allclose(d.heading, np.pi / 2) and (d.curvature == 0).all()
    assert np.allclose(d.speed, 0) and (d.yaw_rate == 0).all()


def test_heading_is_held_below_half_a_metre_per_second():
    # creeping forward at 0.2 m/s then stopping: heading stays +y even as v -> 0
    plan = np.column_stack([np.zeros(6), 0.2 * STEPS])
    d = densify(plan, np.array([0.0, 0.2]))
    assert np.allclose(d.heading, np.pi / 2) and (d.curvature == 0).all()


def test_limits_flag_exactly_the_violating_quantities():
    v = 12.0
    plan = np.column_stack([np.zeros(6), v * STEPS])
    d = densify(plan, np.array([0.0, v]))
    report = check_kinematics(d, KinematicLimits(max_speed_mps=10.0))
    assert report.violated == {q: q == "speed" for q in KINEMATIC_QUANTITIES}
    assert report.excess["speed"] == pytest.approx(2.0)
    assert report.violating_knots["speed"] == 31
    assert report.max_value["speed"] == pytest.approx(12.0)

    radius, speed = 20.0, 5.0  # lateral 1.25 m/s^2, curvature 0.05, yaw rate 0.25
    ang = speed / radius * STEPS
    circle = np.column_stack([radius * (np.cos(ang) - 1.0), radius * np.sin(ang)])
    dc = densify(circle, np.array([0.0, speed]))
    limits = KinematicLimits(max_lat_accel_mps2=1.0, max_curvature_per_m=0.04)
    flagged = {q for q, bad in check_kinematics(dc, limits).violated.items() if bad}
    assert flagged == {"lat_accel", "curvature"}

    # 15 m/s braking at 5 m/s^2 to a stop at t = 3 s
    braking = np.column_stack([np.zeros(6), 15.0 * STEPS - 2.5 * STEPS**2])
    rb = check_kinematics(densify(braking, np.array([0.0, 15.0])), KinematicLimits())
    assert {q for q, bad in rb.violated.items() if bad} == {"decel"}
    assert rb.excess["decel"] == pytest.approx(5.0 - 4.05)


def test_jerk_is_the_third_derivative():
    j = 1.5  # y = v0 t + j t^3 / 6
    plan = np.column_stack([np.zeros(6), 5.0 * STEPS + j * STEPS**3 / 6])
    d = densify(plan, np.array([0.0, 5.0]))
    assert np.allclose(d.jerk[:, 1], j) and np.allclose(d.jerk[:, 0], 0)
    assert not check_kinematics(d, KinematicLimits()).violated["jerk"]
    assert check_kinematics(d, KinematicLimits(max_jerk_mps3=1.0)).excess["jerk"] == pytest.approx(
        0.5
    )


def test_bad_inputs_and_limits_raise():
    with pytest.raises(ValueError, match=r"plan_xy must be \(T >= 1, 2\)"):
        densify(np.zeros((6, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        densify(np.full((6, 2), np.nan), np.zeros(2))
    with pytest.raises(ValueError, match="max_speed_mps"):
        KinematicLimits(max_speed_mps=0.0)
    assert dataclasses.is_dataclass(KinematicLimits)


def test_kinematics_module_does_not_import_torch():
    import ast
    import pathlib

    import ppad_opt.kinematics as k

    tree = ast.parse(pathlib.Path(k.__file__).read_text())
    names = {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    names |= {
        (n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
    }
    assert "torch" not in names and names <= {
        "__future__",
        "dataclasses",
        "functools",
        "math",
        "numba",
        "numpy",
        "scipy",
    }
