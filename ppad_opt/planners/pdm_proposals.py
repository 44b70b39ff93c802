"""The proposals of `pdm-closed`: IDM along the route centreline at several target speeds and
lateral offsets, unrolled against constant-velocity forecasts of the agents.

Facts from NAVSIM's PDM-Closed (`navsim/planning/simulation/planner/pdm_planner/proposal/
pdm_generator.py`, `batch_idm_policy.py`, `pdm_closed_planner.yaml` of tuplan_garage): each
proposal is one (lateral offset, fraction of the speed limit) pair; the centreline comes first;
the IDM leader is the nearest object, among those whose forecast at that step overlaps the
proposal's corridor (its path ahead widened by the ego width) and lies ahead of the ego, at
its bumper gap, moving at its velocity projected on the path; with no leader the IDM drives
freely. Here, unlike NAVSIM:

- the IDM is the world's own driver (`ppad_opt.world.idm`: exponent 4, s* = s0 + max(0, v T +
  v dv / (2 sqrt(a b))), the gap floored at 0.05 m) with the values of `DriverConfig` (T =
  1.5 s, the middle of its range), clipped to [-4, a] m/s^2 (NAVSIM clips at -3: inside
  nuPlan's comfort bound -4.05), and its desired speed is also capped on curves, v <=
  sqrt(a_lat / kappa), reached at the comfort deceleration (as the world's drivers do);
- the speed limit is not known from a record: `target_speed_mps` (11.2 m/s, the world's
  lowest lane limit) stands for it;
- NAVSIM tracks each proposal with an LQR and a kinematic bicycle; here the ego moves along
  the path in Frenet coordinates of the centreline: arc length s from the IDM (trapezoidal
  step, v >= 0), lateral offset d from its current value to the proposal's offset along a
  minimum-jerk quintic over `lane_change_duration_s` of travel (at least
  `min_lane_change_m`), heading = path heading + atan(dd/ds). The point on the path is the
  rear axle, as in NAVSIM (the route is a rear-axle path); the plan is made of the LiDAR
  origin's positions, `lidar_ahead_m` ahead of it along the heading;
- one extra proposal brakes at `max_decel_mps2` along the centreline (NAVSIM's emergency
  brake, there a fallback outside the proposals).

Frames: the planning frame (x right, y forward [m], yaw CCW from +x [rad]); d is positive to
the left of the route's direction of travel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import shapely

from ppad_opt.boxes import rect_corners
from ppad_opt.types import SampleRecord
from ppad_opt.world.polyline import Polyline
from ppad_opt.world.world_config import DriverConfig

if TYPE_CHECKING:
    from ppad_opt.closedloop.metrics.config import MetricsConfig

__all__ = [
    "AgentForecast",
    "CentrelinePath",
    "EgoGeometry",
    "PdmClosedConfig",
    "Proposals",
    "forecast_agents",
    "unroll_proposals",
]

_DRIVER = DriverConfig()
IDM_DELTA = 4.0  # acceleration exponent of the world's IDM (`ppad_opt.world.idm.IdmParams`)
IDM_MIN_GAP_FLOOR_M = 0.05  # [m] the world's IDM floors the gap here (`idm_follow`)
MIN_DESIRED_SPEED_MPS = 0.1  # [m/s] the world's IDM floors v0 here (`idm_free`)
ROUTE_BACK_M = 20.0  # [m] the route is extended this far behind its start
MIN_ROUTE_STEP_M = 0.05  # [m] closer route points are dropped


def _metrics_config() -> MetricsConfig:
    """The closed loop's thresholds, 1 s TTC horizon. Imported late: the closed-loop metrics
    import scipy.signal, which fails where torch is blocked as `sys.modules["torch"] = None`."""
    from ppad_opt.closedloop.metrics.config import MetricsConfig

    return MetricsConfig(ttc_horizon_s=1.0)


@dataclass(frozen=True)
class EgoGeometry:
    """The ego box: length_m, width_m [m]; lidar_ahead_m: LiDAR origin ahead of the rear axle;
    center_ahead_m: box centre ahead of the LiDAR origin [m]."""

    length_m: float
    width_m: float
    lidar_ahead_m: float
    center_ahead_m: float

    @property
    def rear_to_center_m(self) -> float:
        """Box centre ahead of the rear axle [m]."""
        return self.lidar_ahead_m + self.center_ahead_m

    def corners(self, xy: np.ndarray, yaw: np.ndarray, shrink_m: float = 0.0) -> np.ndarray:
        """(..., 4, 2) box corners of LiDAR positions xy (..., 2) [m] heading yaw (...), the
        box shrunk by shrink_m on every side."""
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        center = xy + self.center_ahead_m * heading
        length, width = self.length_m - 2 * shrink_m, self.width_m - 2 * shrink_m
        return rect_corners(center, length, width, yaw)


@dataclass(frozen=True)
class PdmClosedConfig:
    """Every parameter of `pdm-closed` (module docstrings of `pdm_proposals` / `pdm_closed`)."""

    target_speed_mps: float = 11.2  # [m/s] stands for the speed limit (world's lowest lane limit)
    speed_fractions: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)  # of it (NAVSIM)
    lateral_offsets_m: tuple[float, ...] = (0.0, -1.0, 1.0)  # [m] left positive, centre first
    emergency_brake: bool = True  # add the braking proposal
    horizon_s: float = 4.0  # [s] proposal horizon (NAVSIM proposal_sampling 40 x 0.1 s)
    step_s: float = 0.1  # [s] proposal step
    headway_s: float = float(np.mean(_DRIVER.headway_s))  # IDM T [s]
    min_gap_m: float = _DRIVER.min_gap_m  # IDM s0 [m]
    max_accel_mps2: float = _DRIVER.max_accel_mps2  # IDM a [m/s^2]
    comfort_decel_mps2: float = _DRIVER.comfort_decel_mps2  # IDM b [m/s^2]
    idm_max_decel_mps2: float = 4.0  # [m/s^2] IDM clip: within nuPlan's comfort (NAVSIM 3.0)
    max_decel_mps2: float = _DRIVER.max_decel_mps2  # [m/s^2] the emergency brake
    max_lateral_accel_mps2: float = _DRIVER.max_lateral_accel_mps2  # [m/s^2] curve speed
    lane_change_duration_s: float = _DRIVER.lane_change_duration_s  # [s] lateral transition
    min_lane_change_m: float = 8.0  # [m] shortest lateral transition (ours)
    leader_lookahead_m: float = 60.0  # [m] IDM corridor length ahead of the ego (ours)
    route_length_m: float = 60.0  # [m] the open-loop route, extended to this length
    path_step_m: float = 0.5  # [m] centreline resampling
    heading_window_m: float = 3.0  # [m] centreline heading smoothing window (ours)
    ego_center_ahead_of_lidar_m: float = 0.5  # [m] box centre ahead of the LiDAR (VAD)
    progress_weight: float = 5.0  # PDM score weights (NAVSIM PDMScorerConfig)
    ttc_weight: float = 5.0
    comfort_weight: float = 2.0
    progress_distance_threshold_m: float = 5.0  # [m] below it every proposal has EP 1 (NAVSIM)
    # the closed loop's thresholds; a 1 s TTC horizon decides "TTC > 0.95 s" exactly as 3 s
    metrics: MetricsConfig = field(default_factory=_metrics_config)

    def __post_init__(self) -> None:
        for name in ("target_speed_mps", "horizon_s", "step_s", "path_step_m", "max_decel_mps2",
                     "idm_max_decel_mps2"):  # fmt: skip
            if not getattr(self, name) > 0:
                raise ValueError(f"PdmClosedConfig.{name}: expected > 0, got {getattr(self, name)}")
        if not self.speed_fractions or not all(f > 0 for f in self.speed_fractions):
            raise ValueError(f"PdmClosedConfig.speed_fractions: expected > 0, got "
                             f"{self.speed_fractions}")  # fmt: skip
        if not self.lateral_offsets_m:
            raise ValueError("PdmClosedConfig.lateral_offsets_m: expected at least one offset")

    @property
    def num_steps(self) -> int:
        """K: proposal steps after t0 (states 0..K)."""
        return round(self.horizon_s / self.step_s)


class CentrelinePath:
    """The route as a Frenet frame: resampled points, smoothed heading, curve-speed cap.

    route_xy: (R, 2) [m] a rear-axle path in the planning frame, ahead of the ego; extended
    straight ROUTE_BACK_M behind its start and to `ahead_m` past the ego's projection; fewer
    than 2 distinct points: straight ahead (+y) from its first point (or the origin).
    """

    def __init__(self, route_xy: np.ndarray, ahead_m: float, cfg: PdmClosedConfig) -> None:
        pts = np.asarray(route_xy, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        kept = [pts[0]] if len(pts) else []
        for q in pts[1:]:
            if np.hypot(*(q - kept[-1])) >= MIN_ROUTE_STEP_M:
                kept.append(q)
        if len(kept) < 2:
            start = kept[0] if kept else np.zeros(2)
            kept = [start, start + np.array([0.0, 1.0])]
        pts = np.stack(kept)
        line = Polyline.from_points(pts)
        first = _unit(line.xy[1] - line.xy[0])
        line = Polyline.from_points(np.vstack([line.xy[0] - ROUTE_BACK_M * first, line.xy]))
        s_ego = float(line.project(np.zeros((1, 2)))[0][0])
        missing = s_ego + ahead_m - line.length
        if missing > 0:
            last = _unit(line.xy[-1] - line.xy[-2])
            line = Polyline.from_points(np.vstack([line.xy, line.xy[-1] + missing * last]))
        self.line = line.resample(cfg.path_step_m)
        self._shape = shapely.LineString(self.line.xy)
        tangent = np.gradient(self.line.xy, axis=0)
        theta = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        n = max(1, round(cfg.heading_window_m / cfg.path_step_m))
        padded = np.pad(theta, (n // 2, n - 1 - n // 2), mode="edge")
        self.theta = np.convolve(padded, np.ones(n) / n, mode="valid")
        kappa = np.abs(np.gradient(self.theta, self.line.s))
        v2 = cfg.max_lateral_accel_mps2 / np.maximum(kappa, 1e-6)
        ds = np.diff(self.line.s)
        for i in range(len(v2) - 2, -1, -1):  # reachable at the comfort deceleration
            v2[i] = min(v2[i], v2[i + 1] + 2.0 * cfg.comfort_decel_mps2 * ds[i])
        self.speed_cap_mps = np.sqrt(v2)

    def heading(self, s: np.ndarray) -> np.ndarray:
        """(...) smoothed heading [rad] at arc lengths s (...)."""
        return np.interp(s, self.line.s, self.theta)

    def speed_cap(self, s: np.ndarray) -> np.ndarray:
        """(...) curve speed cap [m/s] at arc lengths s (...)."""
        return np.interp(s, self.line.s, self.speed_cap_mps)

    def to_xy(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(..., 2) [m] the point at arc length s and lateral offset d (left positive)."""
        base = self.line.interpolate(s)
        th = self.heading(s)
        return base + d[..., None] * np.stack([-np.sin(th), np.cos(th)], axis=-1)

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) of points (..., 2) [m]: arc length of the nearest point of the path and the
        offset from it along the left normal."""
        s = shapely.line_locate_point(self._shape, shapely.points(xy))
        th = self.heading(s)
        rel = xy - self.line.interpolate(s)
        return s, rel[..., 1] * np.cos(th) - rel[..., 0] * np.sin(th)


@dataclass(frozen=True)
class AgentForecast:
    """The record's agents moved at constant velocity over the proposal horizon (K + 1 steps).

    category: (A,) nuScenes names; size_wlh_m: (A, 3); xy: (A, K + 1, 2) box centres [m];
    yaw: (A,) [rad] (kept); velocity_mps: (A, 2) (NaN in the record -> 0); speed_mps: (A,)
    the velocity along the yaw; present: (A,) False for an agent the ego box already overlaps
    at t0 (NAVSIM's `collided_track_ids`: no proposal can avoid it).
    """

    category: tuple[str, ...]
    size_wlh_m: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    velocity_mps: np.ndarray
    speed_mps: np.ndarray
    present: np.ndarray

    def __len__(self) -> int:
        return len(self.category)


def forecast_agents(record: SampleRecord, reach_m: float, cfg: PdmClosedConfig) -> AgentForecast:
    """The agents whose centre, at constant velocity, comes within `reach_m` [m] of the LiDAR
    origin during the horizon, forecast at constant velocity (AgentForecast)."""
    a = record.agents
    center = np.asarray(a.center_m, dtype=np.float64)[:, :2]
    vel = np.nan_to_num(np.asarray(a.velocity_mps, dtype=np.float64), nan=0.0)
    ok = np.isfinite(center).all(axis=1) & np.isfinite(a.yaw_rad) & np.isfinite(a.size_wlh_m).all(1)
    v2 = (vel**2).sum(-1)
    t_min = np.clip(-(center * vel).sum(-1) / np.maximum(v2, 1e-12), 0.0, cfg.horizon_s)
    closest = np.hypot(*(center + vel * t_min[:, None]).T)
    keep = np.flatnonzero(ok & (closest <= reach_m))
    t = cfg.step_s * np.arange(cfg.num_steps + 1)
    xy = center[keep, None] + vel[keep, None] * t[None, :, None]
    yaw = np.asarray(a.yaw_rad, dtype=np.float64)[keep]
    speed = vel[keep, 0] * np.cos(yaw) + vel[keep, 1] * np.sin(yaw)
    return AgentForecast(
        category=tuple(a.category[i] for i in keep),
        size_wlh_m=np.asarray(a.size_wlh_m, dtype=np.float64)[keep],
        xy=xy,
        yaw=yaw,
        velocity_mps=vel[keep],
        speed_mps=speed,
        present=np.ones(len(keep), dtype=bool),
    )


@dataclass(frozen=True)
class Proposals:
    """P proposals over K + 1 states (t0 first) at `t_s` (K + 1,) [s].

    lateral_offset_m: (P,) target offset; target_speed_mps: (P,) IDM desired speed (NaN for the
    emergency brake); emergency: (P,) bool; s_m, d_m: (P, K + 1) Frenet coordinates of the
    rear axle [m]; xy_m: (P, K + 1, 2) the LiDAR origin, planning frame [m]; yaw_rad,
    speed_mps, accel_mps2: (P, K + 1) heading [rad], speed along it [m/s], its rate [m/s^2].
    """

    lateral_offset_m: np.ndarray
    target_speed_mps: np.ndarray
    emergency: np.ndarray
    t_s: np.ndarray
    s_m: np.ndarray
    d_m: np.ndarray
    xy_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray

    def __len__(self) -> int:
        return int(self.s_m.shape[0])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 1e-9 else np.array([0.0, 1.0])


def _quintic(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk share of a lateral shift done at progress p (`world.idm.lane_change_offset`)
    and its derivative d/dp."""
    p = np.clip(p, 0.0, 1.0)
    return p**3 * (10.0 - 15.0 * p + 6.0 * p * p), 30.0 * p * p * (1.0 - p) ** 2


class _Lateral:
    """d(s) of every proposal: from d0 at s0 to its offset over `length_m` of travel."""

    def __init__(self, s0: float, d0: float, offsets: np.ndarray, length_m: float) -> None:
        self.s0, self.d0, self.offsets, self.length_m = s0, d0, offsets, length_m

    def __call__(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d, dd/ds) at s (P, ...) (offsets broadcast over the first axis)."""
        shift = (self.offsets - self.d0).reshape(-1, *([1] * (s.ndim - 1)))
        q, dq = _quintic((s - self.s0) / self.length_m)
        return self.d0 + shift * q, shift * dq / self.length_m


def _agent_frenet(path: CentrelinePath, agents: AgentForecast) -> tuple[np.ndarray, ...]:
    """Per agent and step (A, K + 1): centre s, box s-range and d-range [m], and the velocity
    along the path at the centre [m/s] (corners in the path's frame at the centre)."""
    s_c, d_c = path.project(agents.xy)
    th = path.heading(s_c)
    t = np.stack([np.cos(th), np.sin(th)], axis=-1)  # (A, K+1, 2)
    n = np.stack([-np.sin(th), np.cos(th)], axis=-1)
    size = agents.size_wlh_m
    rel = rect_corners(np.zeros((len(agents), 2)), size[:, 1], size[:, 0], agents.yaw)  # (A, 4, 2)
    cs = np.einsum("akc,ajc->akj", t, rel)  # (A, K+1, 4)
    cd = np.einsum("akc,ajc->akj", n, rel)
    v_along = np.einsum("akc,ac->ak", t, agents.velocity_mps)
    return s_c, s_c + cs.min(-1), d_c + cd.min(-1), d_c + cd.max(-1), v_along


def _idm_accel(
    v: np.ndarray, v0: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, cfg: PdmClosedConfig
) -> np.ndarray:
    """(P,) the world's IDM acceleration [m/s^2] (module docstring); gap inf: free road."""
    v0 = np.maximum(v0, MIN_DESIRED_SPEED_MPS)
    free = cfg.max_accel_mps2 * (1.0 - (v / v0) ** IDM_DELTA)
    root = 2.0 * np.sqrt(cfg.max_accel_mps2 * cfg.comfort_decel_mps2)
    s_star = cfg.min_gap_m + np.maximum(0.0, v * cfg.headway_s + v * (v - v_lead) / root)
    follow = free - cfg.max_accel_mps2 * (s_star / np.maximum(gap, IDM_MIN_GAP_FLOOR_M)) ** 2
    acc = np.where(np.isfinite(gap), follow, free)
    return np.clip(acc, -cfg.idm_max_decel_mps2, cfg.max_accel_mps2)


def unroll_proposals(
    path: CentrelinePath,
    agents: AgentForecast,
    speed_mps: float,
    ego: EgoGeometry,
    cfg: PdmClosedConfig,
) -> Proposals:
    """Every proposal (offsets x fractions, centreline first, then the emergency brake) from the
    ego (LiDAR at the planning-frame origin, heading +y) moving at `speed_mps` (module
    docstring)."""
    offsets = np.repeat(np.asarray(cfg.lateral_offsets_m, float), len(cfg.speed_fractions))
    targets = np.tile(cfg.target_speed_mps * np.asarray(cfg.speed_fractions, float),
                      len(cfg.lateral_offsets_m))  # fmt: skip
    emergency = np.zeros(len(offsets), dtype=bool)
    if cfg.emergency_brake:
        offsets, targets = np.append(offsets, 0.0), np.append(targets, np.nan)
        emergency = np.append(emergency, True)
    p, k_steps, dt = len(offsets), cfg.num_steps, cfg.step_s
    s0, d0 = (float(x[0]) for x in path.project(np.array([[0.0, -ego.lidar_ahead_m]])))
    transition_m = max(cfg.min_lane_change_m, speed_mps * cfg.lane_change_duration_s)
    lateral = _Lateral(s0, d0, offsets, transition_m)
    a_s, a_smin, a_dmin, a_dmax, a_v = _agent_frenet(path, agents)
    center_ahead, half_w = ego.rear_to_center_m, 0.5 * ego.width_m
    s = np.full((p, k_steps + 1), s0)
    v = np.full((p, k_steps + 1), max(speed_mps, 0.0))
    acc = np.zeros((p, k_steps + 1))
    for k in range(k_steps):
        d_k, _ = lateral(s[:, k])
        lo, hi = np.minimum(d_k, offsets) - half_w, np.maximum(d_k, offsets) + half_w
        ahead = a_s[None, :, k] > s[:, k, None] + center_ahead
        near = a_smin[None, :, k] < s[:, k, None] + cfg.leader_lookahead_m
        band = (a_dmax[None, :, k] >= lo[:, None]) & (a_dmin[None, :, k] <= hi[:, None])
        gap = a_smin[None, :, k] - (s[:, k, None] + center_ahead + 0.5 * ego.length_m)
        gap = np.where(ahead & near & band & agents.present[None, :], gap, np.inf)  # (P, A)
        if gap.shape[1]:
            lead = np.argmin(gap, axis=1)
            g, v_lead = gap[np.arange(p), lead], a_v[lead, k]
        else:
            g, v_lead = np.full(p, np.inf), np.zeros(p)
        v0 = np.minimum(np.nan_to_num(targets, nan=0.0), path.speed_cap(s[:, k]))
        a_k = _idm_accel(v[:, k], v0, g, v_lead, cfg)
        a_k = np.where(emergency, -cfg.max_decel_mps2, a_k)
        v[:, k + 1] = np.maximum(v[:, k] + a_k * dt, 0.0)
        acc[:, k] = (v[:, k + 1] - v[:, k]) / dt
        s[:, k + 1] = s[:, k] + 0.5 * (v[:, k] + v[:, k + 1]) * dt
    acc[:, -1] = acc[:, -2] if k_steps > 0 else 0.0
    d, dd_ds = lateral(s)
    yaw = path.heading(s) + np.arctan(dd_ds)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    return Proposals(
        lateral_offset_m=offsets,
        target_speed_mps=targets,
        emergency=emergency,
        t_s=dt * np.arange(k_steps + 1),
        s_m=s,
        d_m=d,
        xy_m=path.to_xy(s, d) + ego.lidar_ahead_m * heading,
        yaw_rad=yaw,
        speed_mps=v,
        accel_mps2=acc,
    )
