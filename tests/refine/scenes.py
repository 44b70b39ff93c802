"""Tiny named refinement scenes whose answers follow by hand, and independent checks.

Planning frame: x right, y forward [m]; the ego starts at (0, 0) heading +y. Plans are the
6 waypoints at t = 0.5 .. 3.0 s (`T_S`). Agent boxes are `CAR_LW_M` unless said otherwise.
The checks never use `refine`'s own check code: they recompute from the result arrays (the
hard rows from the result's own QP matrices).
"""

from __future__ import annotations

import numpy as np

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.kinematics import MIN_SPEED_FOR_HEADING_MPS, DenseTrajectory, KinematicLimits
from refine import RefineConfig, RefineInput, RefineResult

T_S = 0.5 * np.arange(1, 7)  # (6,) [s] waypoint times
KNOT_DT_S = 0.1  # [s]
CAR_LW_M = (4.5, 1.9)  # [m] a stopped passenger car
EGO_LENGTH_M, EGO_WIDTH_M, EGO_AHEAD_M = 4.084, 1.85, 0.5  # VAD / ST-P3 ego footprint


def _xy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack([np.broadcast_to(x, T_S.shape), np.broadcast_to(y, T_S.shape)], axis=1)


def stopped_agent(x: float, y: float, yaw: float = np.pi / 2, lw=CAR_LW_M) -> dict:
    """RefineInput agent fields of one box standing at (x, y) [m], one mode with score 1."""
    return dict(
        agent_xy=np.tile([x, y], (1, 1, 6, 1)),
        agent_yaw_rad=np.full((1, 1, 6), yaw),
        agent_size_lw_m=[list(lw)],
        agent_scores=[[1.0]],
        agent_current_xy=[[x, y]],
        agent_current_yaw_rad=[yaw],
    )


def straight(speed: float, **fields) -> RefineInput:
    """Constant `speed` [m/s] straight ahead, zero acceleration."""
    return RefineInput(_xy(0.0, speed * T_S), [0.0, speed], [0.0, 0.0], **fields)


# --- plans that already satisfy every limit (property 1)


def straight_5mps_no_agents() -> RefineInput:
    """5 m/s straight: y = 5 t."""
    return straight(5.0, sample_token="straight_5mps_no_agents")


def gentle_left_arc_r50_5mps() -> RefineInput:
    """5 m/s on a left circle of radius 50 m: a_lat = 0.5 m/s^2, kappa = 0.02 /m."""
    th = 5.0 * T_S / 50.0
    plan = _xy(-50.0 * (1.0 - np.cos(th)), 50.0 * np.sin(th))
    return RefineInput(plan, [0.0, 5.0], [-0.5, 0.0], sample_token="gentle_left_arc_r50_5mps")


def accelerating_from_rest_1mps2() -> RefineInput:
    """From rest at 1 m/s^2 straight ahead: y = t^2 / 2 (3 m/s at 3 s)."""
    return RefineInput(
        _xy(0.0, 0.5 * T_S**2), [0.0, 0.0], [0.0, 1.0], sample_token="accelerating_from_rest_1mps2"
    )


def standing_still() -> RefineInput:
    """0 m/s, every waypoint at the origin."""
    return RefineInput(np.zeros((6, 2)), [0.0, 0.0], [0.0, 0.0], sample_token="standing_still")


def straight_5mps_far_agent_clear_boundaries() -> RefineInput:
    """5 m/s straight; a car 30 m to the right moving alongside at 5 m/s; curbs at x = +-3.5 m
    (within the boundary activation distance, 1.375 m clear of the footprint + margin)."""
    car = stopped_agent(30.0, 0.0)
    car["agent_xy"] = _xy(30.0, 5.0 * T_S)[None, None]
    curbs = np.array(
        [[[-3.5, -10.0], [-3.5, 20.0], [-3.5, 50.0]], [[3.5, -10.0], [3.5, 20.0], [3.5, 50.0]]]
    )
    return straight(5.0, boundaries_xy=curbs, sample_token="far_agent_clear_boundaries", **car)


FEASIBLE_SCENES = {
    f.__name__: f
    for f in (
        straight_5mps_no_agents,
        gentle_left_arc_r50_5mps,
        accelerating_from_rest_1mps2,
        standing_still,
        straight_5mps_far_agent_clear_boundaries,
    )
}

# --- plans through a stopped car (property 3); the footprint front is 2.54 m ahead of the point


def stopped_car_12m_plan_5mps() -> RefineInput:
    """5 m/s straight through a car standing 12 m ahead: a stop takes about 4.5 m, 7.2 m fit
    before the footprint reaches the car's rear at 9.75 m."""
    return straight(5.0, sample_token="stopped_car_12m_plan_5mps", **stopped_agent(0.0, 12.0))


def stopped_car_20m_plan_8mps() -> RefineInput:
    """8 m/s straight through a car standing 20 m ahead: a stop takes about 10.2 m, 15.2 m fit."""
    return straight(8.0, sample_token="stopped_car_20m_plan_8mps", **stopped_agent(0.0, 20.0))


def stopped_car_22m_plan_10mps() -> RefineInput:
    """10 m/s straight through a car standing 22 m ahead. A jerk-limited stop takes about
    15.3 m; the planned point has 17.2 m before the footprint front (2.54 m ahead of it)
    reaches the car's rear at 19.75 m."""
    return straight(10.0, sample_token="stopped_car_22m_plan_10mps", **stopped_agent(0.0, 22.0))


def parked_car_1p8m_right_plan_5mps() -> RefineInput:
    """5 m/s straight past a car parked 12 m ahead, 1.8 m right: overlaps by 0.075 m."""
    return straight(5.0, sample_token="parked_car_1p8m_right", **stopped_agent(1.8, 12.0))


STOPPED_CAR_SCENES = {
    f.__name__: f
    for f in (
        stopped_car_12m_plan_5mps,
        stopped_car_20m_plan_8mps,
        stopped_car_22m_plan_10mps,
        parked_car_1p8m_right_plan_5mps,
    )
}

# --- impossible jumps (property 4)


def lateral_jump_8m_at_1p5s() -> RefineInput:
    """5 m/s straight, the waypoints from 1.5 s on shifted 8 m right (8 m in 0.5 s)."""
    plan = _xy(np.where(T_S >= 1.5, 8.0, 0.0), 5.0 * T_S)
    return RefineInput(plan, [0.0, 5.0], [0.0, 0.0], sample_token="lateral_jump_8m_at_1p5s")


def forward_jump_10m_at_1p5s() -> RefineInput:
    """5 m/s straight, the waypoints from 1.5 s on 10 m further ahead (25 m/s for 0.5 s)."""
    plan = _xy(0.0, 5.0 * T_S + np.where(T_S >= 1.5, 10.0, 0.0))
    return RefineInput(plan, [0.0, 5.0], None, sample_token="forward_jump_10m_at_1p5s")


JUMP_SCENES = {f.__name__: f for f in (lateral_jump_8m_at_1p5s, forward_jump_10m_at_1p5s)}

# --- more variety (property 2)


def pedestrian_crossing_ahead() -> RefineInput:
    """6 m/s straight; a pedestrian crossing left to right 15 m ahead at 1.5 m/s."""
    ped = stopped_agent(-3.0, 15.0, yaw=0.0, lw=(0.6, 0.6))
    ped["agent_xy"] = _xy(-3.0 + 1.5 * T_S, 15.0)[None, None]
    ped["agent_current_xy"] = [[-3.0, 15.0]]
    return straight(6.0, sample_token="pedestrian_crossing_ahead", **ped)


def curb_0p5m_right_of_footprint() -> RefineInput:
    """5 m/s straight; a curb at x = 1.4 m, 0.475 m right of the footprint (margin 0.2 m)."""
    curb = np.array([[[1.4, -5.0], [1.4, 40.0]]])
    return straight(5.0, boundaries_xy=curb, sample_token="curb_0p5m_right_of_footprint")


def oncoming_car_two_modes() -> RefineInput:
    """5 m/s straight; an oncoming car 3.5 m left at 8 m/s, second mode swerving into the lane."""
    car = stopped_agent(-3.5, 40.0, yaw=-np.pi / 2)
    stay = _xy(-3.5, 40.0 - 8.0 * T_S)
    swerve = _xy(-3.5 + np.minimum(T_S, 2.0) * 1.5, 40.0 - 8.0 * T_S)
    car.update(
        agent_xy=np.stack([stay, swerve])[None],
        agent_yaw_rad=np.full((1, 2, 6), -np.pi / 2),
        agent_scores=[[0.7, 0.3]],
    )
    return straight(5.0, sample_token="oncoming_car_two_modes", **car)


def stopped_at_light_braking_1mps2() -> RefineInput:
    """At rest at a red light, the IMU still reading the last braking (a0 = -1 m/s^2 along y),
    plan: stay. Feasible: a_1 >= 1 m/s^2 keeps v_1 >= 0 (the first jerk row has a slack)."""
    return RefineInput(
        np.zeros((6, 2)), [0.0, 0.0], [0.0, -1.0], sample_token="stopped_at_light_braking_1mps2"
    )


VARIED_SCENES = {
    **FEASIBLE_SCENES,
    **STOPPED_CAR_SCENES,
    **JUMP_SCENES,
    **{
        f.__name__: f
        for f in (
            pedestrian_crossing_ahead,
            curb_0p5m_right_of_footprint,
            oncoming_car_two_modes,
            stopped_at_light_braking_1mps2,
        )
    },
}

# --- independent checks


def states_dense(result: RefineResult, dt_s: float = KNOT_DT_S) -> DenseTrajectory:
    """The result's knot states as a `DenseTrajectory` (jerk = a_{k+1} - a_k over dt, the last
    knot repeating the last interval), heading held below 0.5 m/s (+y before any motion)."""
    xy, vel, acc = result.xy, result.velocity_mps, result.accel_mps2
    jerk = np.diff(acc, axis=0, append=acc[-1:] + (acc[-1:] - acc[-2:-1])) / dt_s
    speed = np.hypot(vel[:, 0], vel[:, 1])
    heading = held_heading(vel)
    t_hat = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    n_hat = np.stack([-t_hat[:, 1], t_hat[:, 0]], axis=-1)
    moving = speed >= MIN_SPEED_FOR_HEADING_MPS
    cross = vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]
    kappa = np.where(moving, cross / np.maximum(speed, MIN_SPEED_FOR_HEADING_MPS) ** 3, 0.0)
    return DenseTrajectory(
        t=result.t_s,
        xy=xy,
        velocity=vel,
        accel=acc,
        jerk=jerk,
        heading=heading,
        speed=speed,
        lon_accel=(acc * t_hat).sum(-1),
        lat_accel=(acc * n_hat).sum(-1),
        curvature=kappa,
        yaw_rate=kappa * speed,
    )


def held_heading(velocity: np.ndarray) -> np.ndarray:
    """(K,) [rad] heading of velocity (K, 2), held below 0.5 m/s, +y before any motion."""
    out = np.empty(velocity.shape[0])
    last = np.pi / 2
    for k, (vx, vy) in enumerate(velocity):
        if np.hypot(vx, vy) >= MIN_SPEED_FOR_HEADING_MPS:
            last = float(np.arctan2(vy, vx))
        out[k] = last
    return out


def overlap_knots(xy: np.ndarray, velocity: np.ndarray, inp: RefineInput, agent: int = 0) -> int:
    """Knots 1..K-1 where the ego footprint (4.084 x 1.85 m, centre 0.5 m ahead along the held
    velocity heading) strictly overlaps mode 0 of `agent`, a box standing at its current pose."""
    heading = held_heading(velocity)
    ahead = EGO_AHEAD_M * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    ego = rect_corners(xy + ahead, EGO_LENGTH_M, EGO_WIDTH_M, heading)
    lw = inp.agent_size_lw_m[agent]
    assert inp.agent_current_xy is not None and inp.agent_current_yaw_rad is not None
    box = rect_corners(inp.agent_current_xy[agent], lw[0], lw[1], inp.agent_current_yaw_rad[agent])
    return int((sat_overlap(ego[1:], box[None]) > 0).sum())


def solution_vector(result: RefineResult) -> np.ndarray:
    """(n,) the QP variables of a solved result, rebuilt from its states: p, v, a from the
    arrays; each collision / boundary slack the least that satisfies its rows (all >= 0)."""
    prob = result.problem
    assert prob is not None
    lay = prob.layout
    z = np.zeros(lay.n)
    for c in range(2):
        z[lay.p[c]] = result.xy[:, c]
        z[lay.v[c]] = result.velocity_mps[:, c]
        z[lay.a[c]] = result.accel_mps2[:, c]
    az = prob.A @ z
    for family, slack in (("collision", lay.s_coll), ("boundary", lay.s_bnd)):
        r = lay.rows[family]
        if slack.size == 0:
            continue
        need = np.maximum(prob.l[r] - az[r], 0.0).reshape(slack.shape[0], -1, slack.shape[1])
        z[slack] = need.max(axis=1)  # rows sharing a slack: the most any of them needs
    return z


def hard_row_violation(result: RefineResult) -> float:
    """[row units] the largest violation of the result's own QP hard rows by its states."""
    prob = result.problem
    assert prob is not None
    v = prob.row_violation(solution_vector(result))[prob.layout.hard_rows]
    return float(v.max(initial=0.0)) if np.isfinite(v).all() else float("inf")


def possible_accel(
    inp: RefineInput, limits: KinematicLimits, margin: float, floor_mps2: float = 0.002
):
    """(2,) the measured ego acceleration (0 when None) clipped to what a car can do now, with
    every limit times (1 - margin): along the velocity (+y at rest) within [-max_decel,
    max_accel], braking no harder than a release at 80% of the jerk octagon's radius ends at
    standstill (a^2 / 2j <= v), accelerating no harder than one ends at max_speed; across it
    within max(min(max_lat, kappa v^2), floor) and the yaw rate times v."""
    a0 = np.zeros(2) if inp.ego_accel_mps2 is None else np.asarray(inp.ego_accel_mps2, float)
    v0 = np.asarray(inp.ego_velocity_mps, float)
    speed = float(np.hypot(*v0))
    t = v0 / speed if speed >= 0.5 else np.array([0.0, 1.0])
    n = np.array([-t[1], t[0]])
    k = 1.0 - margin
    jerk = 0.8 * k * limits.max_jerk_mps3 * np.cos(np.pi / 8)
    lo = max(-k * limits.max_decel_mps2, -np.sqrt(2 * jerk * speed))
    room = max(k * limits.max_speed_mps - speed, 0.0)
    hi = min(k * limits.max_accel_mps2, np.sqrt(2 * jerk * room))
    lat_bound = max(k * min(limits.max_lat_accel_mps2, limits.max_curvature_per_m * speed**2),
                    floor_mps2)  # fmt: skip
    lat_bound = min(lat_bound, k * limits.max_yaw_rate_rps * speed)
    lon = float(np.clip(a0 @ t, lo, hi))
    lat = float(np.clip(a0 @ n, -lat_bound, lat_bound))
    return lon * t + lat * n


def start_error(inp: RefineInput, result: RefineResult, cfg: RefineConfig | None = None) -> float:
    """Largest |difference| of the result's knot-0 position, velocity and acceleration from
    (0, 0), the ego velocity and the physically possible ego acceleration (`possible_accel`)."""
    cfg = cfg if cfg is not None else RefineConfig()
    a0 = possible_accel(inp, cfg.limits, cfg.row_margin, cfg.lat_accel_floor_mps2)
    return float(
        max(
            np.abs(result.xy[0]).max(),
            np.abs(result.velocity_mps[0] - inp.ego_velocity_mps).max(),
            np.abs(result.accel_mps2[0] - a0).max(),
        )
    )
