"""The LQR tracker: acceleration and steering-rate commands that make the bicycle follow a plan.

Design (nuplan-devkit `LQRTracker`, nuplan/planning/simulation/controller/tracker/lqr.py and
tracker_utils.py; the default tracker of nuPlan and NAVSIM), two decoupled one-step problems
over a look-ahead of N = tracking_horizon steps of dt = discretization_s:

- reference profiles: the reference is resampled every dt from its first time; the speed v_j and
  the curvature kappa_j at the resampled poses are fitted by regularised least squares,
      min_{v_0, a}  sum_j (d_j - dt v_j)^2 + jerk_penalty |diff(a)|^2
  (v_j = v_0 + dt sum_{i<j} a_i; d_j: displacement j along the reference heading), then
      min_{k_0, k'} sum_j (dpsi_j - dt v_j kappa_j)^2 + curvature_rate_penalty |k'|^2 + 1e-10 k_0^2
  (dpsi_j: heading change j, kappa_j = k_0 + dt sum_{i<j} k'_i). Both depend on the reference
  only, so they are computed once per `Reference` and cached.
- longitudinal: the state v, the input a held over the look-ahead, v_N = v + N dt a; the input
  minimises q_lon (v_N - v_ref)^2 + r_lon a^2 with v_ref the fitted speed at t + N dt.
- lateral: the state e = [lateral error, heading error, road-wheel angle] of the rear axle
  against the reference pose at t, the input the steering rate u held over the look-ahead,
  Euler steps  e_lat' = e_lat + dt v_k e_head,  e_head' = e_head + dt v_k (delta / L - kappa_k),
  delta' = delta + dt u  along v_k = v + k dt a and the fitted kappa at t + k dt (k < N); the
  input minimises e_N' Q_lat e_N + r_lat u^2 (e_N affine in u).
- stopping: when both v and v_ref are below stopping_velocity, a = -k_stop (v - v_ref), u = 0.
Defaults are nuPlan's (nuplan/planning/script/config/simulation/ego_controller/tracker/
lqr_tracker.yaml).

Differences from nuPlan:
- steering-delay compensation (on by default): nuPlan's motion model realises only
  g = dt / (dt + tau_d) = 2/3 of every steering-rate command (bicycle.py), while its LQR plans
  with delta' = delta + dt u, so the ego under-steers by a third; dividing u by g makes that
  row of the model exact. On a 90 deg turn of radius 10 m at 5 m/s (31 knots replanned every
  0.5 s) the largest distance to the path drops from 0.56 m to 0.31 m.
- beyond its last time the reference holds its last pose (the plan ends in a stop there), as
  the closed loop specifies; v_ref is floored at 0 and the speeds of the lateral look-ahead too
  (the bicycle does not reverse);
- the commands are clipped to the bicycle's limits, and the lateral look-ahead uses the clipped
  acceleration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ppad_opt.closedloop.bicycle import BicycleConfig, BicycleState, clip, propagate

__all__ = ["LqrTracker", "Reference", "ReferenceProfiles", "TrackerConfig", "track"]

INITIAL_CURVATURE_PENALTY = 1e-10  # nuPlan's weight on k_0: keeps the fit unique at v_0 = 0


@dataclass(frozen=True)
class TrackerConfig:
    """LQR weights, look-ahead and profile-fit penalties (nuPlan's lqr_tracker.yaml)."""

    q_longitudinal: float = 10.0  # [s^2/m^2] speed error at the look-ahead
    r_longitudinal: float = 1.0  # [s^4/m^2] acceleration
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)  # [1/m^2, 1/rad^2, 1/rad^2]
    r_lateral: float = 1.0  # [s^2/rad^2] steering rate
    tracking_horizon: int = 10  # N look-ahead steps
    discretization_s: float = 0.1  # [s] dt of the look-ahead and of the resampled reference
    jerk_penalty: float = 1e-4  # speed-profile fit: |difference of accelerations|^2
    curvature_rate_penalty: float = 1e-2  # curvature-profile fit: |curvature rate|^2
    stopping_proportional_gain: float = 0.5  # [1/s] k_stop of the stopping controller
    stopping_velocity: float = 0.2  # [m/s] below this (ego and reference) the ego is stopping
    steer_delay_compensation: bool = True  # divide the steering rate by the bicycle's
    # per-step gain dt / (dt + tau_d), so its road wheel turns at the rate the LQR chose (nuPlan:
    # False; module docstring)
    knot_speed_gain_per_s: float = 1.0  # [1/s] speed feedback when the reference has its own
    # speeds and accelerations (the refined plan's knots, tracked as they are)

    def __post_init__(self) -> None:
        if len(self.q_lateral) != 3 or min(self.q_lateral) < 0.0 or self.q_longitudinal < 0.0:
            raise ValueError(
                f"TrackerConfig: q weights must be >= 0 (q_lateral has 3), got "
                f"q_longitudinal={self.q_longitudinal}, q_lateral={self.q_lateral}"
            )
        if not (self.r_longitudinal > 0.0 and self.r_lateral > 0.0):
            raise ValueError(
                f"TrackerConfig: r weights must be > 0, got r_longitudinal="
                f"{self.r_longitudinal}, r_lateral={self.r_lateral}"
            )
        if self.tracking_horizon < 2:
            raise ValueError(
                f"TrackerConfig.tracking_horizon must be >= 2 (the steering rate reaches the "
                f"lateral error only after two Euler steps), got {self.tracking_horizon}"
            )
        for name in (
            "discretization_s",
            "jerk_penalty",
            "curvature_rate_penalty",
            "stopping_proportional_gain",
            "stopping_velocity",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"TrackerConfig.{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class Reference:
    """The trajectory to track: K rear-axle poses in the map frame.

    t_s: (K,) absolute times, strictly increasing, K >= 2 [s]; xy: (K, 2) [m]; yaw: (K,) [rad].
    Poses between times are interpolated linearly (yaw unwrapped); after t_s[-1] the last pose
    is held. speed_mps / accel_mps2: optional (K,) longitudinal speed [m/s] and acceleration
    [m/s^2] of a dynamically feasible trajectory (the refine layer's knots): then the speed is
    not fitted to the poses but tracked as given, its acceleration fed forward
    (`LqrTracker.command`).
    """

    t_s: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    speed_mps: np.ndarray | None = None
    accel_mps2: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        if k < 2 or self.xy.shape != (k, 2) or self.yaw.shape != (k,):
            raise ValueError(
                f"Reference: expected t_s (K,), xy (K, 2), yaw (K,) with K >= 2, got "
                f"{self.t_s.shape}, {self.xy.shape}, {self.yaw.shape}"
            )
        for name in ("speed_mps", "accel_mps2"):
            value = getattr(self, name)
            if value is not None and value.shape != (k,):
                raise ValueError(f"Reference.{name}: expected ({k},), got {value.shape}")
        if (self.speed_mps is None) != (self.accel_mps2 is None):
            raise ValueError("Reference: give both speed_mps and accel_mps2, or neither")
        for name in ("t_s", "xy", "yaw", "speed_mps", "accel_mps2"):
            value = getattr(self, name)
            if value is not None and not np.all(np.isfinite(value)):
                raise ValueError(f"Reference.{name} has non-finite values")
        steps = np.diff(self.t_s)
        if not np.all(steps > 0.0):
            bad = int(np.argmin(steps))
            raise ValueError(
                f"Reference.t_s must be strictly increasing: t_s[{bad}] = {self.t_s[bad]}, "
                f"t_s[{bad + 1}] = {self.t_s[bad + 1]}"
            )


@dataclass(frozen=True)
class ReferenceProfiles:
    """What a `Reference` leaves after the fit: the resampled grid and its fitted profiles.

    t_s: (K,) and xy: (K, 2), yaw: (K,) unwrapped, the reference itself; grid_t_s: (M,) times of
    the fitted profiles [s]; speed_mps: (M,); curvature_per_m: (M,).
    """

    t_s: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    grid_t_s: np.ndarray
    speed_mps: np.ndarray
    curvature_per_m: np.ndarray


def _integration_matrix(m: int, dt_s: float) -> np.ndarray:
    """(m, m) map from [x_0, x'_0 .. x'_{m-2}] to x_j = x_0 + dt sum_{i<j} x'_i, j < m."""
    mat = np.tril(np.full((m, m), dt_s), k=-1)
    mat = np.hstack([np.ones((m, 1)), mat[:, :-1]])
    return mat


def _speed_fit(m: int, cfg: TrackerConfig) -> tuple[np.ndarray, np.ndarray]:
    """For m displacements: the integration matrix (m, m) and the (m, m) linear map from the
    displacements along the heading d to the fitted speeds v (module docstring); both depend
    on m only, so the tracker keeps them per m."""
    dt = cfg.discretization_s
    integ = _integration_matrix(m, dt)
    jerk = np.zeros((m - 2, m))
    idx = np.arange(m - 2)
    jerk[idx, idx + 1] = -1.0
    jerk[idx, idx + 2] = 1.0
    a_mat = dt * integ
    normal = a_mat.T @ a_mat + cfg.jerk_penalty * (jerk.T @ jerk)
    return integ, integ @ np.linalg.solve(normal, a_mat.T)


def _fit_profiles(
    ref: Reference, cfg: TrackerConfig, fits: dict[int, tuple[np.ndarray, np.ndarray]]
) -> ReferenceProfiles:
    """Resample `ref` every dt (holding its last pose for N + 2 extra steps) and fit the speed
    and curvature profiles (module docstring); `fits` caches `_speed_fit` by m."""
    dt = cfg.discretization_s
    yaw = np.unwrap(ref.yaw)
    span = float(ref.t_s[-1] - ref.t_s[0])
    m = math.floor(span / dt + 1e-9) + cfg.tracking_horizon + 2  # displacements
    grid = ref.t_s[0] + dt * np.arange(m + 1)
    x = np.interp(grid, ref.t_s, ref.xy[:, 0])
    y = np.interp(grid, ref.t_s, ref.xy[:, 1])
    psi = np.interp(grid, ref.t_s, yaw)
    if m not in fits:
        fits[m] = _speed_fit(m, cfg)
    integ, speed_map = fits[m]

    heading = psi[:-1]
    speed = speed_map @ (np.diff(x) * np.cos(heading) + np.diff(y) * np.sin(heading))
    b_mat = (dt * speed)[:, None] * integ
    normal = b_mat.T @ b_mat
    normal[np.diag_indices(m)] += cfg.curvature_rate_penalty
    normal[0, 0] += INITIAL_CURVATURE_PENALTY - cfg.curvature_rate_penalty
    curvature = integ @ np.linalg.solve(normal, b_mat.T @ np.diff(psi))
    return ReferenceProfiles(ref.t_s, ref.xy, yaw, grid[:-1], speed, curvature)


class LqrTracker:
    """nuPlan's LQR tracker on the `bicycle` (module docstring). The fitted profiles of the
    last `Reference` seen are cached, so the steps between two plans pay only the two
    one-step LQR solves, and so is the speed fit's matrix per reference length."""

    def __init__(self, cfg: TrackerConfig, bicycle: BicycleConfig) -> None:
        self.cfg = cfg
        self.bicycle = bicycle
        self._ref: Reference | None = None
        self._profiles: ReferenceProfiles | None = None
        self._speed_fits: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        n, dt = cfg.tracking_horizon, cfg.discretization_s
        self._offsets_s = dt * np.arange(n)
        self._steer_gain = bicycle.steer_gain(dt)
        self._lon_gain = (
            cfg.q_longitudinal * n * dt / (cfg.q_longitudinal * (n * dt) ** 2 + cfg.r_longitudinal)
        )

    def profiles(self, ref: Reference) -> ReferenceProfiles:
        """The fitted profiles of `ref` (cached for the last reference, by identity)."""
        if ref is not self._ref or self._profiles is None:
            self._profiles = _fit_profiles(ref, self.cfg, self._speed_fits)
            self._ref = ref
        return self._profiles

    def _knot_accel(self, state: BicycleState, t_s: float, ref: Reference) -> tuple[float, float]:
        """A knot reference's longitudinal command and its speed now (for the stopping
        controller). The knots' acceleration is linear between knots (piecewise-constant jerk),
        so the step t -> t + dt should run at its mean, a(t + dt / 2), plus speed feedback; the
        command inverts the bicycle's first-order acceleration lag (its per-step gain
        `accel_gain`) so that the realised acceleration is that target: the executed jerk is the
        plan's own, not a lag transient."""
        assert ref.speed_mps is not None and ref.accel_mps2 is not None
        dt = self.cfg.discretization_s
        t = min(max(t_s, float(ref.t_s[0])), float(ref.t_s[-1]))
        v_ref = max(float(np.interp(t, ref.t_s, ref.speed_mps)), 0.0)
        mid = min(t_s + 0.5 * dt, float(ref.t_s[-1]))
        a_plan = float(np.interp(mid, ref.t_s, ref.accel_mps2)) if t_s < ref.t_s[-1] else 0.0
        target = a_plan + self.cfg.knot_speed_gain_per_s * (v_ref - state.speed_mps)
        gain = dt / (dt + self.bicycle.accel_time_constant_s)
        return state.accel_mps2 + (target - state.accel_mps2) / gain, v_ref

    def command(self, state: BicycleState, t_s: float, ref: Reference) -> tuple[float, float]:
        """(accel_cmd [m/s^2], steer_rate_cmd [rad/s]) for the step t_s -> t_s + dt: the
        acceleration within the bicycle's limits, the steering rate one whose realised road-wheel
        rate (`BicycleConfig.steer_gain` times it) is within its limit."""
        cfg, bike = self.cfg, self.bicycle
        prof = self.profiles(ref)
        n, dt = cfg.tracking_horizon, cfg.discretization_s

        t = min(max(t_s, float(prof.t_s[0])), float(prof.t_s[-1]))
        rx = float(np.interp(t, prof.t_s, prof.xy[:, 0]))
        ry = float(np.interp(t, prof.t_s, prof.xy[:, 1]))
        ryaw = float(np.interp(t, prof.t_s, prof.yaw))
        v0 = state.speed_mps
        knots = ref.speed_mps is not None and ref.accel_mps2 is not None
        if knots:
            accel, v_ref = self._knot_accel(state, t_s, ref)
        else:
            v_ref = max(float(np.interp(t_s + n * dt, prof.grid_t_s, prof.speed_mps)), 0.0)
            accel = self._lon_gain * (v_ref - v0)

        # knots plan their own stop (deceleration easing to 0): no stopping controller for them
        if not knots and v0 <= cfg.stopping_velocity and v_ref <= cfg.stopping_velocity:
            accel = -cfg.stopping_proportional_gain * (v0 - v_ref)
            return clip(accel, -bike.max_decel_mps2, bike.max_accel_mps2), 0.0

        accel = clip(accel, -bike.max_decel_mps2, bike.max_accel_mps2)
        curvature = np.interp(t_s + self._offsets_s, prof.grid_t_s, prof.curvature_per_m).tolist()

        dx, dy = state.x_m - rx, state.y_m - ry
        sin_r, cos_r = math.sin(ryaw), math.cos(ryaw)
        e_lat = -dx * sin_r + dy * cos_r
        e_head = math.remainder(state.yaw_rad - ryaw, 2.0 * math.pi)
        steer = state.steer_rad
        b_lat = b_head = b_steer = 0.0
        inv_l = 1.0 / bike.wheelbase_m
        for k in range(n):
            v = max(v0 + k * dt * accel, 0.0)
            vdt = v * dt
            e_lat += vdt * e_head
            e_head += vdt * (steer * inv_l - curvature[k])
            b_lat += vdt * b_head
            b_head += vdt * inv_l * b_steer
            b_steer += dt
        e_head = math.remainder(e_head, 2.0 * math.pi)
        q_lat, q_head, q_steer = cfg.q_lateral
        num = q_lat * b_lat * e_lat + q_head * b_head * e_head + q_steer * b_steer * steer
        den = q_lat * b_lat**2 + q_head * b_head**2 + q_steer * b_steer**2 + cfg.r_lateral
        rate = -num / den / (self._steer_gain if cfg.steer_delay_compensation else 1.0)
        limit = bike.max_steer_rate_rps / self._steer_gain
        return accel, clip(rate, -limit, limit)


def track(
    tracker: LqrTracker,
    state: BicycleState,
    ref: Reference,
    t0_s: float,
    steps: int,
    dt_s: float,
    cfg: BicycleConfig,
) -> list[BicycleState]:
    """Drive `state` along `ref` for `steps` steps of `dt_s` from time `t0_s` [s]: the
    steps + 1 states, the start included."""
    states = [state]
    for k in range(steps):
        accel, rate = tracker.command(states[-1], t0_s + k * dt_s, ref)
        states.append(propagate(states[-1], accel, rate, dt_s, cfg))
    return states
