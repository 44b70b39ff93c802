"""Whether a collision with the predicted agents is one no plan can avoid
(`STATUS_COLLISION_UNAVOIDABLE`), and the first escape that avoids it.

An accepted answer that still overlaps a forecast box is "collision unavoidable" when every
escape of the ego also overlaps a considered, valid box at some knot 0..K-1; when one is
clear, the overlap is the refiner's failure ("collision not avoided", e.g. a pair left out of
the collision slots), and that escape (`clear_escape`) is a collision-free start for another
pass. The escapes, in the order they are tried:

- straight: brake as hard as the limits allow, hold the speed, accelerate as hard as they
  allow, along the ego's current heading (a lateral a_0 is released). They cover a box on the
  ego at t = 0 (every escape starts there), one closing faster than the ego can brake and a
  queue (braking is hit from behind, accelerating runs into the car ahead). The road
  boundaries are not tested (a stop on a boundary is still a stop);
- steering: the same three longitudinal targets and a soft brake (half the deceleration
  limit), each turning left and right as hard as the car may at its speed, a_lat =
  min(max_lat_accel, max_curvature v^2, max_yaw_rate v); then the same with the lateral
  target 0 from `_STRAIGHTEN_S` on (a swerve that straightens). A steering escape must also
  keep its footprint off every road boundary segment: a swerve off the road is no escape;
- when none of those is clear, the grid family (`cfg.escape_grid` = n >= 2): every
  longitudinal share and every lateral share of the bound in linspace(-1, 1, n), turning
  throughout or straightening from 0.5, 1, 1.5 or 2 s (5 n^2 escapes: 405 at n = 9). A gap in
  a queue that half the acceleration limit reaches, or a swerve at half the lateral bound,
  is found there: on the bench's inputs 4 of the 11 answers the named escapes called
  unavoidable had a clear grid escape.

Each escape starts at the QP's knot 0 (position (0, 0), v_0 = the ego velocity, a_0 =
`initial_accel`) and moves its acceleration vector towards its target (longitudinal, lateral
in the velocity frame) by one jerk per knot interval, |jerk| <= max_jerk, as the QP does. The
longitudinal target is released so that the car comes to rest without reversing (a^2 / 2j <=
v, as `initial_accel`) and stays under max_speed; a braking escape's lateral target is the
bound `_LOOKAHEAD_S` ahead (the bound falls with the speed, the acceleration lags). Each knot's
acceleration is clipped into that knot's limits in its own velocity frame (held below 0.5
m/s), so the knot states pass `check_kinematics`; an escape whose clipped acceleration would
need more jerk is left out. The limits are the QP rows' (times 1 - cfg.row_margin): an escape
is a plan the refiner could have returned. Speed and heading are integrated at the knots,
positions in `_FINE_STEPS` steps per knot interval. Planning frame [m]; knots every
knot_dt_s. The agent and boundary tests are `refine.checks.agent_overlap` (first_knot 0) and
`boundary_crossing_knots`, batched over the escapes in their numba kernels.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ppad_opt.boxes import rect_corners
from ppad_opt.kinematics import MIN_SPEED_FOR_HEADING_MPS
from refine.agents import AgentKnots
from refine.boundary_rows import Segments
from refine.checks import _escape_crossings, _overlap_batch
from refine.config import RefineConfig
from refine.inputs import RefineInput
from refine.reference import held_heading, initial_accel

__all__ = ["Escape", "clear_escape", "escapes", "no_escape"]

_FINE_STEPS = 10  # position integration steps per knot interval
_RELEASE_JERK_SHARE = 0.8  # [-] of the jerk limit assumed to release a_lon at rest / max speed
_LOOKAHEAD_S = 0.5  # [s] a braking escape's lateral target is the bound this far ahead
_STRAIGHTEN_S = 1.0  # [s] the straightening escapes' lateral target is 0 from here on
_GRID_STRAIGHTEN_S = (np.inf, 0.5, 1.0, 1.5, 2.0)  # [s] the grid family's straightening times
# (longitudinal target as a share of max_decel (< 0) / max_accel (> 0), name)
_LONGITUDINAL: tuple[tuple[float, str], ...] = (
    (-1.0, "brake"),
    (0.0, "hold"),
    (1.0, "accelerate"),
    (-0.5, "soft-brake"),
)


@dataclass(frozen=True)
class Escape:
    """One escape's states at the K knots (planning frame, knots every knot_dt_s).

    name: e.g. "brake", "hold+left", "soft-brake+right+straight"; steers: whether it turns
    (then it must stay off the road boundaries); xy: (K, 2) [m], xy[0] = (0, 0); velocity:
    (K, 2) [m/s], velocity[0] = the ego's; accel: (K, 2) [m/s^2], accel[0] =
    `initial_accel`; heading: (K,) [rad] the velocity direction, held below 0.5 m/s (the
    ego's before it moves): the footprints' heading.
    """

    name: str
    steers: bool
    xy: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    heading: np.ndarray


@dataclass(frozen=True)
class _Batch:
    """The escapes that stay within the limits, stacked: names (E,), steers (E,) bool, xy,
    velocity, accel (E, K, 2) [m, m/s, m/s^2], heading (E, K) [rad]."""

    names: tuple[str, ...]
    steers: np.ndarray
    xy: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    heading: np.ndarray

    def escape(self, i: int) -> Escape:
        """Escape i."""
        return Escape(self.names[i], bool(self.steers[i]), self.xy[i], self.velocity[i],
                      self.accel[i], self.heading[i])  # fmt: skip


@functools.lru_cache(maxsize=4)
def _targets(grid: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """(E,) longitudinal share, side (+1 left, -1 right, 0 straight; a share of the lateral
    bound) and straightening time [s] of the escapes, and their names, in the order they
    are tried: the named ones, or with grid >= 2 the grid family (module docstring). The
    arrays are read-only (cached)."""
    if grid >= 2:
        axis = np.linspace(-1.0, 1.0, grid)
        rows = [(share, side, t_end, f"grid lon {share:+.2f} lat {side:+.2f}"
                 + ("" if t_end == np.inf else f" straight at {t_end:g} s"))
                for t_end in _GRID_STRAIGHTEN_S for share in axis for side in axis]  # fmt: skip
    else:
        rows = [(share, 0.0, np.inf, name) for share, name in _LONGITUDINAL[:3]]
        rows += [
            (share, side, t_end, f"{name}+{side_name}{suffix}")
            for t_end, suffix in ((np.inf, ""), (_STRAIGHTEN_S, "+straight"))
            for share, name in _LONGITUDINAL
            for side, side_name in ((1.0, "left"), (-1.0, "right"))
        ]
    share, side, until, names = zip(*rows, strict=True)
    out = np.array(share), np.array(side), np.array(until)
    for arr in out:
        arr.setflags(write=False)
    return (*out, names)


@dataclass(frozen=True)
class _Limits:
    """The QP rows' limits (cfg.limits times 1 - cfg.row_margin) as (E,) arrays: numpy is
    about twice as fast on two small arrays as on an array and a float. dec: -max_decel,
    acc: max_accel, lat: max_lat_accel [m/s^2]; kappa [1/m]; yaw [rad/s]; step: the most a
    may change in a knot interval, max_jerk dt [m/s^2]; release: twice the jerk a release
    of a_lon assumes [m/s^3]; cap: the speed cap (max_speed, or v_0 above it) [m/s]."""

    dec: np.ndarray
    acc: np.ndarray
    lat: np.ndarray
    kappa: np.ndarray
    yaw: np.ndarray
    step: np.ndarray
    release: np.ndarray
    cap: np.ndarray

    @classmethod
    def of(cls, cfg: RefineConfig, e: int, speed0: float) -> _Limits:
        """The limits of `cfg` for E escapes from speed speed0 [m/s]."""
        lim, scale = cfg.limits, 1.0 - cfg.row_margin

        def full(value: float) -> np.ndarray:
            return np.full(e, value)

        return cls(
            dec=full(-scale * lim.max_decel_mps2),
            acc=full(scale * lim.max_accel_mps2),
            lat=full(scale * lim.max_lat_accel_mps2),
            kappa=full(scale * lim.max_curvature_per_m),
            yaw=full(scale * lim.max_yaw_rate_rps),
            step=full(scale * lim.max_jerk_mps3 * cfg.knot_dt_s),
            release=full(2.0 * _RELEASE_JERK_SHARE * scale * lim.max_jerk_mps3),
            cap=full(max(scale * lim.max_speed_mps, speed0)),
        )

    def lat_bound(self, speed: np.ndarray) -> np.ndarray:
        """(E,) [m/s^2] min(max_lat_accel, max_curvature v^2, max_yaw_rate v) at speeds (E,)."""
        return np.minimum(np.minimum(self.kappa * speed, self.yaw) * speed, self.lat)


def _integrate(inp: RefineInput, cfg: RefineConfig, grid: int = 0) -> _Batch:
    """Every escape (module docstring; grid >= 2: of the grid family), those that stay within
    the limits kept."""
    share, side, until, names = _targets(grid)
    v0 = inp.ego_velocity_mps
    s0 = float(np.hypot(v0[0], v0[1]))
    th0 = float(held_heading(v0[None], np.array([np.pi / 2]))[0])
    a0 = initial_accel(inp, cfg)
    lim = _Limits.of(cfg, share.shape[0], s0)
    lon_target = np.where(share < 0, -share * lim.dec, share * lim.acc)
    side_k = np.where(cfg.knot_dt_s * np.arange(cfg.num_knots)[:, None] < until, side, 0.0)
    lon0 = a0[0] * np.cos(th0) + a0[1] * np.sin(th0)
    lat0 = a0[1] * np.cos(th0) - a0[0] * np.sin(th0)
    speed, heading, frame, lon, lat, ok = _knots(s0, th0, lon0, lat0, lon_target, side_k, lim,
                                                 cfg.knot_dt_s)  # fmt: skip
    keep = np.flatnonzero(ok)
    speed, heading, frame, lon, lat = (x[:, keep] for x in (speed, heading, frame, lon, lat))
    c, n = np.cos(frame), np.sin(frame)
    accel = np.stack([lon * c - lat * n, lon * n + lat * c], axis=-1)
    accel[0] = a0
    vel = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=-1)
    vel[0] = v0
    xy = _positions(speed, heading, lon, float(lim.cap[0]), cfg.knot_dt_s)
    return _Batch(tuple(names[i] for i in keep), side[keep] != 0, xy.swapaxes(0, 1),
                  vel.swapaxes(0, 1), accel.swapaxes(0, 1), _held(vel, th0).T)  # fmt: skip


def _knots(
    s0: float,
    th0: float,
    lon0: float,
    lat0: float,
    lon_target: np.ndarray,
    side_k: np.ndarray,
    lim: _Limits,
    dt: float,
) -> tuple[np.ndarray, ...]:
    """The escapes knot by knot from speed s0 [m/s], heading th0 [rad] and acceleration
    (lon0, lat0) [m/s^2] in that heading's frame, towards lon_target (E,) and side_k (K, E)
    times the lateral bound (module docstring). Returns (K, E) speed, heading (held below
    0.5 m/s), frame (the heading lon / lat refer to: the velocity's, or at a knot below 0.5
    m/s one knot's turn past the held heading, where the checks have no curvature and 3% of
    margin cover the turn), lon and lat accelerations, and (E,) whether each kept within
    the limits (a jerk step reached the limits' box every knot)."""
    k_n, e = side_k.shape
    zero, one, tiny = np.zeros(e), np.ones(e), np.full(e, 1e-12)
    slow, dt_e, half_dt = np.full(e, MIN_SPEED_FOR_HEADING_MPS), np.full(e, dt), np.full(e, dt / 2)
    ahead = np.full(e, _LOOKAHEAD_S)
    speed, heading, frame = np.full((k_n, e), s0), np.full((k_n, e), th0), np.full((k_n, e), th0)
    lon, lat = np.full((k_n, e), lon0), np.full((k_n, e), lat0)
    ok = np.ones(e, dtype=bool)
    for k in range(1, k_n):
        s, th, lon_p, lat_p = speed[k - 1], heading[k - 1], lon[k - 1], lat[k - 1]
        fr = th + lat_p * (dt_e / np.maximum(s, slow))  # turned by a_lat / v
        turn = fr - frame[k - 1]
        cd, sd = np.cos(turn), np.sin(turn)
        p_lon, p_lat = lon_p * cd + lat_p * sd, lat_p * cd - lon_p * sd  # a_{k-1} in fr
        s_lo = np.maximum(s + half_dt * (lon_p + np.maximum(p_lon - lim.step, lim.dec)), zero)
        b_k = lim.lat_bound(s_lo)  # holds at every speed one jerk step can give
        q_lon = np.minimum(np.maximum(p_lon, lim.dec), lim.acc)  # the nearest a in the limits
        q_lat = np.minimum(np.maximum(p_lat, -b_k), b_k)
        gap = np.hypot(q_lon - p_lon, q_lat - p_lat)
        ok &= gap <= lim.step
        t_lon = np.minimum(np.maximum(lon_target, -np.sqrt(lim.release * s)),
                           np.sqrt(lim.release * (lim.cap - s)))  # fmt: skip
        s_ahead = np.maximum(s + ahead * np.minimum(lon_p, zero), zero)
        t_lat = side_k[k] * np.minimum(lim.lat_bound(s_ahead), b_k)
        d_lon, d_lat = t_lon - q_lon, t_lat - q_lat
        g = np.minimum((lim.step - gap) / np.maximum(np.hypot(d_lon, d_lat), tiny), one)
        lon[k], lat[k] = q_lon + g * d_lon, q_lat + g * d_lat  # |a - p| <= gap + g |d| <= step
        speed[k] = np.minimum(np.maximum(s + half_dt * (lon_p + lon[k]), zero), lim.cap)
        frame[k] = fr
        heading[k] = np.where(speed[k] >= slow, fr, th)
    return speed, heading, frame, lon, lat, ok


def _held(velocity: np.ndarray, first: float) -> np.ndarray:
    """(K, E) [rad] `held_heading` of velocities (K, E, 2) [m/s], `first` before any motion:
    the knots' heading, but decided on |v| as the checks do (the same up to rounding)."""
    raw = np.arctan2(velocity[..., 1], velocity[..., 0])
    moving = np.hypot(velocity[..., 0], velocity[..., 1]) >= MIN_SPEED_FOR_HEADING_MPS
    last = np.maximum.accumulate(np.where(moving, np.arange(raw.shape[0])[:, None], -1), axis=0)
    return np.where(last >= 0, np.take_along_axis(raw, np.maximum(last, 0), axis=0), first)


def _positions(
    speed: np.ndarray, heading: np.ndarray, lon: np.ndarray, cap: float, dt: float
) -> np.ndarray:
    """(K, E, 2) [m] positions of knot speeds, headings and longitudinal accelerations (K, E)
    each: between knots the speed is quadratic (a_lon linear, kept in [0, cap]) and the
    heading linear, summed over `_FINE_STEPS` midpoints."""
    tau = (np.arange(_FINE_STEPS) + 0.5) / _FINE_STEPS
    dl = (lon[1:] - lon[:-1])[..., None]
    fine = speed[:-1, :, None] + dt * tau * (lon[:-1, :, None] + 0.5 * tau * dl)
    fine = np.minimum(np.maximum(fine, 0.0), cap) * (dt / _FINE_STEPS)
    ang = heading[:-1, :, None] + tau * (heading[1:] - heading[:-1])[..., None]
    xy = np.zeros((*speed.shape, 2))
    np.cumsum((fine * np.cos(ang)).sum(-1), axis=0, out=xy[1:, :, 0])
    np.cumsum((fine * np.sin(ang)).sum(-1), axis=0, out=xy[1:, :, 1])
    return xy


def escapes(inp: RefineInput, cfg: RefineConfig) -> tuple[Escape, ...]:
    """Every escape of the ego (module docstring) that stays within the limits, in the
    order they are tried."""
    batch = _integrate(inp, cfg)
    return tuple(batch.escape(i) for i in range(len(batch.names)))


def _agent_hits(
    centre: np.ndarray, heading: np.ndarray, agents: AgentKnots, cfg: RefineConfig
) -> np.ndarray:
    """(E,) whether footprints with centres (E, K, 2) [m] and headings (E, K) [rad] overlap
    a considered, valid agent box at a knot 0..K-1 (`agent_overlap`, first_knot 0, batched:
    the agent points near the knot's bounding box of all escapes, then the boxes whose
    bounding circles touch the footprint's are SAT-tested)."""
    return _overlap_batch(centre, heading, agents, cfg, 0)[0] > 0


def _boundary_hits(footprints: np.ndarray, segments: Segments) -> np.ndarray:
    """(E,) whether a footprint (E, K, 4, 2) [m] at a knot 1..K-1 meets a boundary segment
    (`boundary_crossing_knots`: separating axes = the footprint's two and the segment
    normal), tested where their bounding boxes meet."""
    return _escape_crossings(footprints, segments[0], segments[1])


def clear_escape(inp: RefineInput, agents: AgentKnots, cfg: RefineConfig) -> Escape | None:
    """The first escape (module docstring) whose footprints overlap no considered, valid
    agent box at knots 0..K-1 and, if it steers, meet no road boundary: of the named ones,
    else of the grid family (cfg.escape_grid); None when none."""
    found = _first_clear(_integrate(inp, cfg), inp, agents, cfg)
    if found is None and cfg.escape_grid >= 2:
        found = _first_clear(_integrate(inp, cfg, cfg.escape_grid), inp, agents, cfg)
    return found


def _first_clear(
    batch: _Batch, inp: RefineInput, agents: AgentKnots, cfg: RefineConfig
) -> Escape | None:
    """The first escape of `batch` that `clear_escape` accepts, the straight ones first."""
    t = np.stack([np.cos(batch.heading), np.sin(batch.heading)], axis=-1)
    clear = ~_agent_hits(batch.xy + cfg.ego_center_ahead_m * t, batch.heading, agents, cfg)
    first = np.flatnonzero(clear & ~batch.steers)
    if first.size:
        return batch.escape(int(first[0]))
    turn = np.flatnonzero(clear & batch.steers)
    segments = inp.boundary_segments
    if turn.size and segments[0].shape[0]:
        fp = rect_corners(batch.xy[turn] + cfg.ego_center_ahead_m * t[turn], cfg.ego_length_m,
                          cfg.ego_width_m, batch.heading[turn])  # fmt: skip
        turn = turn[~_boundary_hits(fp, segments)]
    return batch.escape(int(turn[0])) if turn.size else None


def no_escape(inp: RefineInput, agents: AgentKnots, cfg: RefineConfig) -> bool:
    """Whether every escape (module docstring) collides: `clear_escape` finds none."""
    return clear_escape(inp, agents, cfg) is None
