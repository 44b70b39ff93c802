"""`pdm-closed`: NAVSIM's / tuplan_garage's PDM-Closed rule-based planner on a SampleRecord.

A privileged reference: it reads the ground-truth agent boxes and velocities of the record
(open loop also the recorded future, as the route). Proposals (`pdm_proposals`: IDM along the
route centreline at 5 target speeds x 3 lateral offsets, plus an emergency brake, 4 s at
0.1 s) are scored with the PDM-score parts and the best one is the plan: its positions at
0.5, 1.0, ..., 3.0 s.

Scores per proposal (source: NAVSIM `pdm_planner/scoring/pdm_scorer.py`; the parts are the
closed loop's own, `ppad_opt.closedloop.metrics`, applied to the proposal and the forecasts):
- NC: `find_collisions` / `no_at_fault_collisions` (SAT boxes, nuPlan's collision types,
  0 for an at-fault hit of a vehicle / VRU, 0.5 of an object). The lanes are not known from a
  record: the centreline proposals count as inside one lane, the offset ones as not (a lateral
  collision is then at fault, and TTC also watches agents beside the ego).
- DAC: 0 if the ego box, shrunk by nuPlan's 0.3 m DAC tolerance on every side, at any step
  after t0 intersects a BOUNDARY segment of the record's map (shapely; the open-loop curb
  test with the tolerance: a corner more than about 0.3 m over a kerb); segments that box
  already touches at t0 are ignored (no proposal avoids them), and so are the edges of cracks
  narrower than the tolerance (`kerb_segments`: no corner can be 0.3 m outside the drivable
  area there).
- TTC: `time_to_collision` (constant-velocity projection, within bound iff > 0.95 s).
- C: `ego_is_comfortable` (nuPlan's bounds and filters) on the proposal's own speed,
  acceleration and yaw, computed for all proposals at once (`_comfortable`, the same filters
  along the last axis; a test checks it against `comfort_values` track by track).
- EP: progress along the centreline, divided by the best progress among proposals with
  NC * DAC > 0; 1 for all when that best is below 5 m (NAVSIM).
- PDM score = NC * DAC * (5 TTC + 5 EP + 2 C) / 12 (CLOSEDLOOP.md).
The best proposal has the highest score; ties (and all-zero scores) are broken by NC, DAC,
the weighted part, the progress, then the proposal order (centreline first).

The route plays the part of NAVSIM's lane centreline; it is a rear-axle path. Open loop
(`ppad plan --planner pdm-closed`) it is the record's GT future path from the ego
(`route_from_future`), extended straight along its last direction to 60 m (straight ahead
without a valid future); in closed loop the runner passes the scenario route, the path the
expert drove, instead (`plan_route`). No traffic rules: the records have no signals, and the
world's junction grants are not in them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
import shapely

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack
from ppad_opt.metrics.curb import boundary_segments
from ppad_opt.planners.base import RecordPlanner
from ppad_opt.planners.pdm_proposals import (
    AgentForecast,
    CentrelinePath,
    EgoGeometry,
    PdmClosedConfig,
    Proposals,
    forecast_agents,
    unroll_proposals,
)
from ppad_opt.plans.format import PlanFlags, PlanRecord
from ppad_opt.types import SampleRecord

__all__ = [
    "PdmClosedConfig",
    "PdmClosedPlanner",
    "PdmDecision",
    "ProposalScores",
    "kerb_segments",
    "route_from_future",
    "score_proposals",
]

AGENT_MARGIN_M = 10.0  # [m] agents this far beyond the ego's reach are ignored (ours)
FUTURE_STEP_M = 0.5  # [m] spacing of the GT future points the open-loop route keeps
ANTIPARALLEL_COS = -0.9  # segment directions this opposed are the two edges of a crack


@dataclass(frozen=True)
class ProposalScores:
    """(P,) per proposal: the PDM-score parts (module docstring), progress_m along the
    centreline [m], weighted = (5 TTC + 5 EP + 2 C) / 12, score = NC * DAC * weighted."""

    no_ego_at_fault_collisions: np.ndarray
    drivable_area_compliance: np.ndarray
    time_to_collision_within_bound: np.ndarray
    ego_is_comfortable: np.ndarray
    progress_m: np.ndarray
    ego_progress: np.ndarray
    weighted: np.ndarray
    score: np.ndarray

    def best(self) -> int:
        """Index of the best proposal (module docstring: score, then the tie-breaks)."""
        order = -np.arange(len(self.score))
        keys = (order, self.progress_m, self.weighted, self.drivable_area_compliance,
                self.no_ego_at_fault_collisions, self.score)  # fmt: skip
        return int(np.lexsort(keys)[-1])


@dataclass(frozen=True)
class PdmDecision:
    """One planning call: route_xy (R, 2) the route given [m]; the proposals, their scores, the
    chosen index `best` and the plan (T, 2) [m] (its positions at dt_s, 2 dt_s, ...)."""

    route_xy: np.ndarray
    proposals: Proposals
    scores: ProposalScores
    best: int
    plan_xy: np.ndarray


def route_from_future(record: SampleRecord, length_m: float) -> np.ndarray:
    """(R, 2) [m] the open-loop route, a rear-axle path: the ego's rear axle, then the valid GT
    future LiDAR points moved back to the rear axle along their direction of travel, then
    straight on along the last direction to `length_m` of path; straight ahead (+y) when the
    future never leaves the origin by `FUTURE_STEP_M`. Future points closer than that to the
    previous kept one are dropped: at a crawl their directions are noise."""
    fut = record.ego_future
    pts = [np.zeros(2)]
    for q in np.asarray(fut.xy, dtype=np.float64)[np.asarray(fut.valid, dtype=bool)]:
        if np.isfinite(q).all() and np.hypot(*(q - pts[-1])) >= FUTURE_STEP_M:
            pts.append(q)
    if len(pts) == 1:
        pts.append(np.array([0.0, 1.0]))
    lidar = np.stack(pts)
    step = np.diff(lidar, axis=0)
    heading = np.vstack([[0.0, 1.0], step / np.hypot(*step.T)[:, None]])
    xy = lidar - float(record.lidar_to_ego[0, 3]) * heading
    done = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    if done < length_m:
        last = xy[-1] - xy[-2]
        xy = np.vstack([xy, xy[-1] + (length_m - done) * last / np.hypot(*last)])
    return xy


def kerb_segments(record: SampleRecord, crack_m: float) -> np.ndarray:
    """(S, 2, 2) [m] the record's BOUNDARY segments (`metrics.curb.boundary_segments`) without
    crack edges: a segment within `crack_m` of an antiparallel one bounds a gap narrower than
    the DAC tolerance (a hairline crack the map's polygon union can leave between a road and a
    junction), not a kerb."""
    segs = boundary_segments(record)
    d = segs[:, 1] - segs[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    keep = np.isfinite(segs).all(axis=(1, 2)) & (length > 1e-6)
    segs, d = segs[keep], d[keep] / length[keep, None]
    if len(segs) == 0:
        return segs
    lines = shapely.linestrings(segs)
    i, j = shapely.STRtree(lines).query(lines, predicate="dwithin", distance=crack_m)
    anti = (d[i] * d[j]).sum(-1) < ANTIPARALLEL_COS
    crack = np.zeros(len(segs), dtype=bool)
    crack[i[anti]] = True
    return segs[~crack]


def _drivable(corners: np.ndarray, corners_t0: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(P,) DAC of box corners (P, K + 1, 4, 2) against kerb segments (S, 2, 2) (module
    docstring); corners_t0 (4, 2) the ego box now."""
    dac = np.ones(corners.shape[0])
    if len(segments) == 0 or corners.shape[1] < 2:
        return dac
    tree = shapely.STRtree(shapely.linestrings(segments))
    touched = tree.query(shapely.polygons(corners_t0), predicate="intersects")
    later = corners[:, 1:]
    box, line = tree.query(shapely.polygons(later.reshape(-1, 4, 2)), predicate="intersects")
    hit = ~np.isin(line, touched)
    dac[np.unique(box[hit] // later.shape[1])] = 0.0
    return dac


def _tracks(agents: AgentForecast) -> AgentTracks:
    n, k = agents.xy.shape[:2]
    return AgentTracks(
        category=agents.category,
        size_wlh_m=agents.size_wlh_m,
        xy=agents.xy,
        yaw=np.repeat(agents.yaw[:, None], k, axis=1),
        speed_mps=np.repeat(agents.speed_mps[:, None], k, axis=1),
        present=np.repeat(agents.present[:, None], k, axis=1),
        static=np.zeros(n, dtype=bool),
    )


def _savgol(y: np.ndarray, window: int, order: int, deriv: int = 0, dt: float = 1.0) -> np.ndarray:
    """`comfort._savgol` along the last axis of (P, N) arrays."""
    from scipy.signal import savgol_filter  # not at import: see `pdm_proposals._metrics_config`

    w = min(window, y.shape[-1])
    if w <= order:
        return y.copy() if deriv == 0 else np.zeros_like(y)
    return np.asarray(savgol_filter(y, w, order, deriv=deriv, delta=dt, axis=-1))


def comfort_values_batch(proposals: Proposals, dt_s: float) -> dict[str, np.ndarray]:
    """Quantity -> (P, N) values of `comfort.comfort_values` for every proposal at once."""
    from ppad_opt.closedloop.metrics import comfort as c

    yaw = np.unwrap(proposals.yaw_rad, axis=-1)
    acc, speed = proposals.accel_mps2, proposals.speed_mps
    lon = _savgol(acc, c.ACCEL_WINDOW, c.ACCEL_ORDER)
    yaw_rate = _savgol(yaw, c.YAW_WINDOW, c.YAW_RATE_ORDER, 1, dt_s)
    centripetal = speed * yaw_rate
    magnitude = _savgol(np.hypot(acc, centripetal), c.ACCEL_WINDOW, c.ACCEL_ORDER)
    return {
        "lon_accel": lon,
        "lat_accel": _savgol(centripetal, c.ACCEL_WINDOW, c.ACCEL_ORDER),
        "yaw_rate": yaw_rate,
        "yaw_accel": _savgol(yaw, c.YAW_WINDOW, c.YAW_ACCEL_ORDER, 2, dt_s),
        "lon_jerk": _savgol(lon, c.JERK_WINDOW, c.JERK_ORDER, 1, dt_s),
        "jerk": _savgol(magnitude, c.JERK_WINDOW, c.JERK_ORDER, 1, dt_s),
    }


def _comfortable(proposals: Proposals, cfg: PdmClosedConfig) -> np.ndarray:
    """(P,) C in {0, 1}: every quantity strictly within nuPlan's bounds at every step."""
    m = cfg.metrics
    bounds = {
        "lon_accel": (m.min_lon_accel_mps2, m.max_lon_accel_mps2),
        "lat_accel": (-m.max_abs_lat_accel_mps2, m.max_abs_lat_accel_mps2),
        "yaw_rate": (-m.max_abs_yaw_rate_rps, m.max_abs_yaw_rate_rps),
        "yaw_accel": (-m.max_abs_yaw_accel_rps2, m.max_abs_yaw_accel_rps2),
        "lon_jerk": (-m.max_abs_lon_jerk_mps3, m.max_abs_lon_jerk_mps3),
        "jerk": (-m.max_abs_jerk_mps3, m.max_abs_jerk_mps3),
    }
    values = comfort_values_batch(proposals, cfg.step_s)
    ok = np.ones(len(proposals), dtype=bool)
    for q, (lo, hi) in bounds.items():
        ok &= np.all((values[q] > lo) & (values[q] < hi), axis=-1)
    return ok.astype(np.float64)


def score_proposals(
    proposals: Proposals,
    agents: AgentForecast,
    kerbs: np.ndarray,
    ego: EgoGeometry,
    cfg: PdmClosedConfig,
) -> ProposalScores:
    """The PDM-score parts and score of every proposal (module docstring)."""
    from ppad_opt.closedloop.metrics.collisions import find_collisions, no_at_fault_collisions
    from ppad_opt.closedloop.metrics.ttc import time_to_collision

    mcfg, n = cfg.metrics, proposals.t_s.size
    tracks = _tracks(agents)
    nc, ttc = np.ones(len(proposals)), np.ones(len(proposals))
    no_junction = np.zeros(n, dtype=bool)
    for p in range(len(proposals)):
        yaw = proposals.yaw_rad[p]
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        track = EgoTrack(
            xy=proposals.xy_m[p] - ego.lidar_ahead_m * heading,
            yaw=yaw,
            speed_mps=proposals.speed_mps[p],
            accel_mps2=proposals.accel_mps2[p],
            steer_rad=np.zeros(n),
            dt_s=cfg.step_s,
            length_m=ego.length_m,
            width_m=ego.width_m,
            rear_axle_to_center_m=ego.rear_to_center_m,
        )
        single_lane = np.full(n, proposals.lateral_offset_m[p] == 0.0)
        collisions = find_collisions(track, tracks, single_lane, mcfg)
        nc[p] = no_at_fault_collisions(collisions, mcfg)
        ttc[p] = time_to_collision(track, tracks, collisions, single_lane, no_junction, mcfg)[0]
    comfort = _comfortable(proposals, cfg)
    tol = mcfg.dac_max_violation_m
    corners = ego.corners(proposals.xy_m, proposals.yaw_rad, shrink_m=tol)
    corners_t0 = ego.corners(np.zeros(2), np.array(np.pi / 2), shrink_m=tol)
    dac = _drivable(corners, corners_t0, kerbs)
    progress = np.maximum(proposals.s_m[:, -1] - proposals.s_m[:, 0], 0.0)
    best_progress = float(np.max(progress * nc * dac))
    if best_progress > cfg.progress_distance_threshold_m:
        ep = np.clip(progress / best_progress, 0.0, 1.0)
    else:
        ep = np.ones(len(proposals))
    w = cfg.ttc_weight * ttc + cfg.progress_weight * ep + cfg.comfort_weight * comfort
    weighted = w / (cfg.ttc_weight + cfg.progress_weight + cfg.comfort_weight)
    return ProposalScores(nc, dac, ttc, comfort, progress, ep, weighted, nc * dac * weighted)


def _overlapping_now(agents: AgentForecast, ego: EgoGeometry) -> np.ndarray:
    """(A,) bool: agent boxes the ego box overlaps at t0."""
    if len(agents) == 0:
        return np.zeros(0, dtype=bool)
    ego_c = ego.corners(np.zeros(2), np.array(np.pi / 2))
    size = agents.size_wlh_m
    agent_c = rect_corners(agents.xy[:, 0], size[:, 1], size[:, 0], agents.yaw)
    return np.asarray(sat_overlap(ego_c[None], agent_c) > 0)


@dataclass(frozen=True)
class PdmClosedPlanner(RecordPlanner):
    """PDM-Closed (module docstring). Privileged: it reads the GT agents, and open loop the GT
    future as its route; it ignores the command (it follows the route)."""

    name: ClassVar[str] = "pdm-closed"
    flags: ClassVar[PlanFlags] = PlanFlags(
        ego_status_in_bev=False, ego_status_in_planner=True, command_source="none"
    )

    config: PdmClosedConfig = field(default_factory=PdmClosedConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        ratio = self.dt_s / self.config.step_s
        if (
            self.steps * self.dt_s > self.config.horizon_s + 1e-9
            or abs(ratio - round(ratio)) > 1e-9
        ):
            raise ValueError(
                f"{self.name}: the plan ({self.steps} x {self.dt_s} s) must lie on the proposal "
                f"grid ({self.config.step_s} s to {self.config.horizon_s} s)"
            )

    def plan(self, record: SampleRecord) -> PlanRecord:
        """Open loop: along the GT future path (module docstring)."""
        return self.plan_route(record, route_from_future(record, self.config.route_length_m))

    def plan_route(self, record: SampleRecord, route_xy: np.ndarray) -> PlanRecord:
        """The plan (T, 2) [m] along route_xy (R, 2) [m] (planning frame)."""
        return PlanRecord(
            record.sample_token, record.command, self.propose(record, route_xy).plan_xy
        )

    def propose(self, record: SampleRecord, route_xy: np.ndarray) -> PdmDecision:
        """Every proposal along route_xy (R, 2) [m], scored, and the chosen one."""
        cfg = self.config
        es = record.ego_state
        ego = EgoGeometry(
            float(es.length_m), float(es.width_m), float(record.lidar_to_ego[0, 3]),
            cfg.ego_center_ahead_of_lidar_m,
        )  # fmt: skip
        speed = max(float(np.nan_to_num(es.velocity_mps[1])), 0.0)
        v_max = max(speed, cfg.target_speed_mps * max(cfg.speed_fractions))
        reach = v_max * cfg.horizon_s + AGENT_MARGIN_M
        agents = forecast_agents(record, reach, cfg)
        agents = replace(agents, present=~_overlapping_now(agents, ego))
        kerbs = kerb_segments(record, cfg.metrics.dac_max_violation_m)
        path = CentrelinePath(route_xy, reach + cfg.leader_lookahead_m, cfg)
        proposals = unroll_proposals(path, agents, speed, ego, cfg)
        scores = score_proposals(proposals, agents, kerbs, ego, cfg)
        best = scores.best()
        idx = np.rint(self.dt_s * np.arange(1, self.steps + 1) / cfg.step_s).astype(int)
        plan = np.array(proposals.xy_m[best, idx], dtype=np.float64)
        return PdmDecision(np.asarray(route_xy, dtype=np.float64), proposals, scores, best, plan)
