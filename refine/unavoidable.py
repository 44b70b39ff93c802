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
  unavoidable had a clear grid escape;
- when the grid has none clear either but some escape tried stayed clear of the agents for
  cfg.escape_fine_after_s, the same family on a finer grid (cfg.escape_grid_fine: 2205
  escapes at 21). Of the bench's seven samples with no clear grid escape it runs for the
  two whose latest grid escape is hit at 2.8 and 2.9 s and finds one for the first; the
  other five have every escape hit by 1.7 s (a forecast mode of the car alongside cuts
  into the ego standing or creeping at 0-1.3 m/s).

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
positions in `_FINE_STEPS` steps per knot interval, in one numba kernel (`_states`).
Planning frame [m]; knots every knot_dt_s. The agent and boundary tests are
`refine.checks.agent_overlap` (first_knot 0; batched: `first_overlaps`, each escape up to
its first overlap) and `boundary_crossing_knots`, batched over the escapes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from ppad_opt.boxes import rect_corners
from ppad_opt.kinematics import MIN_SPEED_FOR_HEADING_MPS
from refine.agents import AgentKnots
from refine.boundary_rows import Segments
from refine.checks import _escape_crossings, first_overlaps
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
    """The escapes that stay within the limits, stacked: index (E,) their places in
    `_targets` (names: all the family's names), steers (E,) bool, xy, velocity, accel
    (E, K, 2) [m, m/s, m/s^2], heading (E, K) [rad]."""

    index: np.ndarray
    names: tuple[str, ...]
    steers: np.ndarray
    xy: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    heading: np.ndarray

    def escape(self, i: int) -> Escape:
        """Escape i."""
        return Escape(self.names[self.index[i]], bool(self.steers[i]), self.xy[i],
                      self.velocity[i], self.accel[i], self.heading[i])  # fmt: skip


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


_Lim = tuple[float, float, float, float, float, float, float, float]


def _limits(cfg: RefineConfig, speed0: float) -> _Lim:
    """The QP rows' limits (cfg.limits times 1 - cfg.row_margin) from speed speed0 [m/s]:
    (-max_decel, max_accel, max_lat_accel [m/s^2], max_curvature [1/m], max_yaw_rate
    [rad/s], the most a may change in a knot interval max_jerk dt [m/s^2], twice the jerk a
    release of a_lon assumes [m/s^3], the speed cap (max_speed, or v_0 above it) [m/s])."""
    lim, scale = cfg.limits, 1.0 - cfg.row_margin
    return (
        -scale * lim.max_decel_mps2,
        scale * lim.max_accel_mps2,
        scale * lim.max_lat_accel_mps2,
        scale * lim.max_curvature_per_m,
        scale * lim.max_yaw_rate_rps,
        scale * lim.max_jerk_mps3 * cfg.knot_dt_s,
        2.0 * _RELEASE_JERK_SHARE * scale * lim.max_jerk_mps3,
        max(scale * lim.max_speed_mps, speed0),
    )


def _integrate(inp: RefineInput, cfg: RefineConfig, grid: int = 0) -> _Batch:
    """Every escape (module docstring; grid >= 2: of the grid family), those that stay within
    the limits kept."""
    share, side, until, names = _targets(grid)
    v0 = np.asarray(inp.ego_velocity_mps, dtype=np.float64)
    s0 = float(np.hypot(v0[0], v0[1]))
    th0 = float(held_heading(v0[None], np.array([np.pi / 2]))[0])
    a0 = initial_accel(inp, cfg)
    lim = _limits(cfg, s0)
    lon_target = np.where(share < 0, -share * lim[0], share * lim[1])
    side_k = np.where(cfg.knot_dt_s * np.arange(cfg.num_knots)[:, None] < until, side, 0.0)
    c0, n0 = np.cos(th0), np.sin(th0)
    start = (s0, th0, a0[0] * c0 + a0[1] * n0, a0[1] * c0 - a0[0] * n0)
    xy, vel, accel, heading, ok = _states(start, v0, a0, lon_target, side_k, lim, cfg.knot_dt_s)
    keep = np.flatnonzero(ok)
    return _Batch(keep, names, side[keep] != 0, xy[keep], vel[keep], accel[keep],
                  heading[keep])  # fmt: skip


@numba.njit(cache=True)
def _lat_bound(speed: float, lim: _Lim) -> float:
    """[m/s^2] min(max_lat_accel, max_curvature v^2, max_yaw_rate v) at speed [m/s]; lim as
    in `_states`."""
    return min(min(lim[3] * speed, lim[4]) * speed, lim[2])


@numba.njit(cache=True)
def _advance(
    x: float, y: float, s: float, th: float, lon: float, th1: float, lon1: float, cap: float,
    dt: float,
) -> tuple[float, float]:  # fmt: skip
    """(x, y) [m] one knot interval on from (x, y): the speed quadratic from s [m/s] (a_lon
    linear from lon to lon1 [m/s^2], kept in [0, cap] [m/s]), the heading linear from th to
    th1 [rad], summed over `_FINE_STEPS` midpoints (their directions by one rotation per step
    from the first)."""
    turn = (th1 - th) / _FINE_STEPS
    c, n = math.cos(th + 0.5 * turn), math.sin(th + 0.5 * turn)
    rc, rn = math.cos(turn), math.sin(turn)
    for i in range(_FINE_STEPS):
        tau = (i + 0.5) / _FINE_STEPS
        v = s + dt * tau * (lon + 0.5 * tau * (lon1 - lon))
        step = min(max(v, 0.0), cap) * (dt / _FINE_STEPS)
        x, y = x + step * c, y + step * n
        c, n = c * rc - n * rn, n * rc + c * rn
    return x, y


@numba.njit(cache=True)
def _states(
    start: tuple[float, float, float, float],
    v0: np.ndarray,
    a0: np.ndarray,
    lon_target: np.ndarray,
    side_k: np.ndarray,
    lim: _Lim,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The escapes knot by knot from start = (speed [m/s], heading [rad], lon and lat
    acceleration [m/s^2] in that heading's frame), towards lon_target (E,) and side_k (K, E)
    times the lateral bound (module docstring); v0, a0 (2,): knot 0's velocity and
    acceleration; lim: `_limits`. Each knot turns by a_lat / v into its frame `fr` (the
    heading lon / lat refer to: the velocity's, or at a knot below 0.5 m/s one knot's turn
    past the held heading, where the checks have no curvature and 3% of margin cover the
    turn). Returns xy, velocity, accel (E, K, 2), heading (E, K) (the velocity's direction,
    held below 0.5 m/s) and (E,) whether each kept within the limits (a jerk step reached
    the limits' box every knot)."""
    dec, acc, _, _, _, step, release, cap = lim
    k_n, n_e = side_k.shape
    xy, vel, accel = np.zeros((n_e, k_n, 2)), np.empty((n_e, k_n, 2)), np.empty((n_e, k_n, 2))
    heading, ok = np.empty((n_e, k_n)), np.ones(n_e, np.bool_)
    for e in range(n_e):
        s, th, lon_p, lat_p = start
        frame, x, y = th, 0.0, 0.0
        vel[e, 0], accel[e, 0], heading[e, 0] = v0, a0, th
        for k in range(1, k_n):
            fr = th + lat_p * (dt / max(s, MIN_SPEED_FOR_HEADING_MPS))  # turned by a_lat / v
            cd, sd = math.cos(fr - frame), math.sin(fr - frame)
            p_lon, p_lat = lon_p * cd + lat_p * sd, lat_p * cd - lon_p * sd  # a_{k-1} in fr
            s_lo = max(s + 0.5 * dt * (lon_p + max(p_lon - step, dec)), 0.0)
            b_k = _lat_bound(s_lo, lim)  # holds at every speed one jerk step can give
            q_lon = min(max(p_lon, dec), acc)  # the nearest a in the limits
            q_lat = min(max(p_lat, -b_k), b_k)
            gap = math.hypot(q_lon - p_lon, q_lat - p_lat)
            ok[e] &= gap <= step
            t_lon = min(max(lon_target[e], -math.sqrt(release * s)),
                        math.sqrt(release * (cap - s)))  # fmt: skip
            s_ahead = max(s + _LOOKAHEAD_S * min(lon_p, 0.0), 0.0)
            t_lat = side_k[k, e] * min(_lat_bound(s_ahead, lim), b_k)
            d_lon, d_lat = t_lon - q_lon, t_lat - q_lat
            g = min((step - gap) / max(math.hypot(d_lon, d_lat), 1e-12), 1.0)
            lon, lat = q_lon + g * d_lon, q_lat + g * d_lat  # |a - p| <= gap + g |d| <= step
            s1 = min(max(s + 0.5 * dt * (lon_p + lon), 0.0), cap)
            th1 = fr if s1 >= MIN_SPEED_FOR_HEADING_MPS else th
            x, y = _advance(x, y, s, th, lon_p, th1, lon, cap, dt)
            c, n = math.cos(fr), math.sin(fr)
            xy[e, k, 0], xy[e, k, 1] = x, y
            accel[e, k, 0], accel[e, k, 1] = lon * c - lat * n, lon * n + lat * c
            vel[e, k, 0], vel[e, k, 1] = s1 * math.cos(th1), s1 * math.sin(th1)
            moving = math.hypot(vel[e, k, 0], vel[e, k, 1]) >= MIN_SPEED_FOR_HEADING_MPS
            heading[e, k] = math.atan2(vel[e, k, 1], vel[e, k, 0]) if moving else heading[e, k - 1]
            s, th, frame, lon_p, lat_p = s1, th1, fr, lon, lat
    return xy, vel, accel, heading, ok


def escapes(inp: RefineInput, cfg: RefineConfig) -> tuple[Escape, ...]:
    """Every escape of the ego (module docstring) that stays within the limits, in the
    order they are tried."""
    batch = _integrate(inp, cfg)
    return tuple(batch.escape(i) for i in range(len(batch.names)))


def _boundary_hits(footprints: np.ndarray, segments: Segments) -> np.ndarray:
    """(E,) whether a footprint (E, K, 4, 2) [m] at a knot 1..K-1 meets a boundary segment
    (`boundary_crossing_knots`: separating axes = the footprint's two and the segment
    normal), tested where their bounding boxes meet."""
    return _escape_crossings(footprints, segments[0], segments[1])


def clear_escape(inp: RefineInput, agents: AgentKnots, cfg: RefineConfig) -> Escape | None:
    """The first escape (module docstring) whose footprints overlap no considered, valid
    agent box at knots 0..K-1 and, if it steers, meet no road boundary: of the named ones,
    else of the grid family (cfg.escape_grid), else of the fine grid (cfg.escape_grid_fine)
    when some escape tried stayed clear of the agents for cfg.escape_fine_after_s; None when
    none."""
    found, latest = _first_clear(_integrate(inp, cfg), inp, agents, cfg)
    if found is not None or cfg.escape_grid < 2:
        return found
    found, grid_latest = _first_clear(_integrate(inp, cfg, cfg.escape_grid), inp, agents, cfg)
    late = max(latest, grid_latest) * cfg.knot_dt_s >= cfg.escape_fine_after_s
    if found is None and cfg.escape_grid_fine >= 2 and late:
        found = _first_clear(_integrate(inp, cfg, cfg.escape_grid_fine), inp, agents, cfg)[0]
    return found


def _first_clear(
    batch: _Batch, inp: RefineInput, agents: AgentKnots, cfg: RefineConfig
) -> tuple[Escape | None, int]:
    """(the first escape of `batch` that `clear_escape` accepts, the straight ones first;
    the latest knot at which one of them first overlaps an agent box, 0 when none does)."""
    t = np.stack([np.cos(batch.heading), np.sin(batch.heading)], axis=-1)
    first = first_overlaps(batch.xy + cfg.ego_center_ahead_m * t, batch.heading, agents, cfg)
    clear = first == cfg.num_knots
    latest = int(first[~clear].max(initial=0))
    straight = np.flatnonzero(clear & ~batch.steers)
    if straight.size:
        return batch.escape(int(straight[0])), latest
    turn = np.flatnonzero(clear & batch.steers)
    segments = inp.boundary_segments
    if turn.size and segments[0].shape[0]:
        fp = rect_corners(batch.xy[turn] + cfg.ego_center_ahead_m * t[turn], cfg.ego_length_m,
                          cfg.ego_width_m, batch.heading[turn])  # fmt: skip
        turn = turn[~_boundary_hits(fp, segments)]
    return (batch.escape(int(turn[0])) if turn.size else None), latest


def no_escape(inp: RefineInput, agents: AgentKnots, cfg: RefineConfig) -> bool:
    """Whether every escape (module docstring) collides: `clear_escape` finds none."""
    return clear_escape(inp, agents, cfg) is None
