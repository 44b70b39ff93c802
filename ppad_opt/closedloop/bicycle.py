"""The ego's motion in the closed loop: a kinematic bicycle about the rear axle at the 0.1 s step.

Model (nuplan-devkit `KinematicBicycleModel`,
nuplan/planning/simulation/controller/motion_model/kinematic_bicycle.py): the state is the
rear-axle pose (x, y, yaw), the longitudinal speed v, the realised acceleration a and the
road-wheel angle delta; the inputs are an acceleration command and a steering-rate command.
Both pass nuPlan's first-order delay, discretised over a step dt:

    a'     = a + dt / (dt + tau_a) * (a_cmd - a)                      tau_a = 0.2 s
    delta' = delta + dt * g * delta_rate_cmd,  g = dt / (dt + tau_d)  tau_d = 0.05 s

and then  v' = v + a' dt,  yaw' = yaw + v tan(delta) / L dt  (wheelbase L). nuPlan's steering
"ideal" angle is delta + dt * rate_cmd, relative to the current angle, so this delay keeps no
memory: the road wheel turns at g = 2/3 of the commanded rate at dt = 0.1 s
(`BicycleConfig.steer_gain`), which the tracker can divide out.

Differences from nuPlan, each for the closed loop's sake:
- limits: the acceleration command is clipped to [-max_decel, max_accel] before its delay (a
  convex blend, so the realised value stays inside too); the realised road-wheel rate
  g * delta_rate_cmd is clipped to +-max_steer_rate and delta to +-max_steer; nuPlan clips only
  delta (pi / 3).
- no reversing: v stops at 0 inside the step (the stopping distance v^2 / (2 |a'|)); once stopped
  a negative a' is recorded as 0 (a stopped car is held by its brakes, it does not decelerate).
- integration: each step is integrated exactly for a constant a' along an arc of the mid-step
  curvature tan((delta + delta') / 2) / L, instead of forward Euler from the step's start (which
  moves nothing on the first step after a command and overshoots a stop by up to v dt).

Limits of the nuScenes car, a Renault Zoe (ZE, 2012-2019):
- wheelbase 2.588 m (nuScenes, VAD `gt_ego_lcf_feat`).
- max road-wheel angle 0.59 rad (33.9 deg): Renault's turning circle between kerbs, 10.56 m, puts
  the outer front tyre on a 5.28 m radius; with the front track 1.511 m the rear-axle centre turns
  on R = sqrt(5.28^2 - 2.588^2) - 1.511 / 2 = 3.85 m, so delta = atan(2.588 / 3.85) = 0.592 rad.
  Its curvature tan(0.59) / 2.588 = 0.26 / m exceeds the refine layer's 0.2 / m, so a refined
  plan never asks for more than the car can steer.
- max road-wheel rate 0.4 rad/s: CommonRoad's vehicle models (Althoff et al., "CommonRoad:
  Composable benchmarks for motion planning on roads", IV 2017, steering v_max for all three
  cars), about 350 deg/s at the steering wheel with the world's ratio of 15.
- max acceleration 3.5 m/s^2: Renault's 0-50 km/h in about 4 s.
- max deceleration 7.0 m/s^2: the world's physical braking limit (`DriverConfig.max_decel_mps2`).
Both exceed nuPlan's comfort bounds (2.40 / 4.05 m/s^2), so a plan that breaks comfort shows it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BicycleConfig", "BicycleState", "clip", "propagate"]


@dataclass(frozen=True)
class BicycleConfig:
    """Geometry, limits and actuator delays of the ego (the nuScenes Renault Zoe; module
    docstring for each source)."""

    wheelbase_m: float = 2.588
    max_steer_rad: float = 0.59  # [rad] road-wheel angle, from the 10.56 m kerb-to-kerb circle
    max_steer_rate_rps: float = 0.4  # [rad/s] road-wheel rate (CommonRoad vehicle models)
    max_accel_mps2: float = 3.5  # [m/s^2] 0-50 km/h in about 4 s
    max_decel_mps2: float = 7.0  # [m/s^2] the world's physical braking limit
    accel_time_constant_s: float = 0.2  # [s] nuPlan accel_time_constant
    steer_time_constant_s: float = 0.05  # [s] nuPlan steering_angle_time_constant

    def __post_init__(self) -> None:
        for name in ("wheelbase_m", "max_steer_rate_rps", "max_accel_mps2", "max_decel_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"BicycleConfig.{name} must be finite and > 0, got {value}")
        if not 0.0 < self.max_steer_rad < math.pi / 2:
            raise ValueError(
                f"BicycleConfig.max_steer_rad must be in (0, pi/2), got {self.max_steer_rad}"
            )
        for name in ("accel_time_constant_s", "steer_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"BicycleConfig.{name} must be finite and >= 0, got {value}")

    def steer_gain(self, dt_s: float) -> float:
        """The fraction of a steering-rate command the road wheel realises over a step of
        `dt_s` [s] (nuPlan's discretised steering delay, module docstring)."""
        return dt_s / (dt_s + self.steer_time_constant_s)


@dataclass(frozen=True)
class BicycleState:
    """The ego at one instant: rear-axle centre in the map frame.

    x_m, y_m: position [m]; yaw_rad: heading, counter-clockwise from +x, in [-pi, pi] [rad];
    speed_mps: longitudinal speed, >= 0 [m/s]; accel_mps2: realised longitudinal acceleration
    (the delayed command) [m/s^2]; steer_rad: road-wheel angle, left positive [rad].
    """

    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    accel_mps2: float
    steer_rad: float


def clip(value: float, lo: float, hi: float) -> float:
    """`value` limited to [lo, hi] (scalar floats: cheaper than numpy in the step loop)."""
    return lo if value < lo else hi if value > hi else value


def propagate(
    state: BicycleState,
    accel_cmd_mps2: float,
    steer_rate_cmd_rps: float,
    dt_s: float,
    cfg: BicycleConfig,
) -> BicycleState:
    """The state `dt_s` later under constant commands (model and limits: module docstring).

    accel_cmd_mps2 [m/s^2] is clipped to the acceleration limits, the road-wheel rate it leaves,
    `cfg.steer_gain(dt_s)` * steer_rate_cmd_rps [rad/s], to +-max_steer_rate_rps; the speed
    never goes negative and the road-wheel angle stays within +-max_steer_rad.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"propagate: dt_s must be finite and > 0, got {dt_s}")
    if not (math.isfinite(accel_cmd_mps2) and math.isfinite(steer_rate_cmd_rps)):
        raise ValueError(
            f"propagate: non-finite command (accel {accel_cmd_mps2}, steer rate "
            f"{steer_rate_cmd_rps})"
        )
    accel_cmd = clip(accel_cmd_mps2, -cfg.max_decel_mps2, cfg.max_accel_mps2)
    rate = clip(
        cfg.steer_gain(dt_s) * steer_rate_cmd_rps, -cfg.max_steer_rate_rps, cfg.max_steer_rate_rps
    )
    accel = state.accel_mps2 + dt_s / (dt_s + cfg.accel_time_constant_s) * (
        accel_cmd - state.accel_mps2
    )
    steer = clip(state.steer_rad + dt_s * rate, -cfg.max_steer_rad, cfg.max_steer_rad)

    v0 = state.speed_mps
    v1 = v0 + accel * dt_s
    if v1 > 0.0:
        dist = 0.5 * (v0 + v1) * dt_s
    else:
        dist = 0.5 * v0 * v0 / -accel if accel < 0.0 else 0.0
        v1 = 0.0
        accel = max(accel, 0.0)

    curvature = math.tan(0.5 * (state.steer_rad + steer)) / cfg.wheelbase_m
    dyaw = curvature * dist
    half = 0.5 * dyaw
    chord = dist * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
    heading = state.yaw_rad + half
    return BicycleState(
        x_m=state.x_m + chord * math.cos(heading),
        y_m=state.y_m + chord * math.sin(heading),
        yaw_rad=math.remainder(state.yaw_rad + dyaw, 2.0 * math.pi),
        speed_mps=v1,
        accel_mps2=accel,
        steer_rad=steer,
    )
