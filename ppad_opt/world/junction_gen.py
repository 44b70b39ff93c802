"""Junction geometry: arm trims, lane connectors and their conflicts, outlines and corners."""

from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString, Polygon

from ppad_opt.world.polyline import Polyline, bezier, unit
from ppad_opt.world.road_map import Intersection, Lane, LaneKind, Road, Turn
from ppad_opt.world.world_config import RoadMapConfig

MAX_CORNER_RADIUS_M = 20.0
KERB_TOLERANCE_M = 0.1  # connector centrelines stay inside the junction outline + this
CONFLICT_DISTANCE_M = 2.6  # connector centrelines closer than this cannot be used together
STRAIGHT_MAX_DEG = 35.0  # |heading change| below this is a straight movement
UTURN_MIN_DEG = 150.0  # no U-turn connectors


@dataclass(frozen=True)
class Arm:
    """A road end at a junction: outward_yaw points from the junction into the road."""

    road_id: int
    at_end: bool
    outward_yaw: float
    half_width_m: float


def _corner_angle(arms: list[Arm], k: int) -> float:
    """Counter-clockwise angle (0, 2 pi] from arm k to arm k+1."""
    a = arms[(k + 1) % len(arms)].outward_yaw - arms[k].outward_yaw
    return float(a % (2 * np.pi)) or 2 * np.pi


def _curb_meeting(h_k: float, h_next: float, alpha: float) -> tuple[float, float] | None:
    """Distances along arm k and arm k+1 where the left kerb of k meets the right kerb of k+1.

    None when the kerbs are (nearly) parallel: the corner is then a straight kerb.
    """
    s = np.sin(alpha)
    if abs(s) < 0.5:
        return None
    c = np.cos(alpha)
    return (h_k * c + h_next) / s, (h_k + h_next * c) / s


def arm_trim_distances(arms: list[Arm], cfg: RoadMapConfig) -> list[float]:
    """Distance from the junction centre at which each arm's road segment starts [m]."""
    n = len(arms)
    need = [0.0] * n
    for k in range(n):
        meet = _curb_meeting(
            arms[k].half_width_m, arms[(k + 1) % n].half_width_m, _corner_angle(arms, k)
        )
        if meet is not None:
            need[k] = max(need[k], meet[0])
            need[(k + 1) % n] = max(need[(k + 1) % n], meet[1])
    return [max(x, 0.0) + cfg.corner_radius_m + 1.0 for x in need]


@dataclass(frozen=True)
class _Movement:
    """One connector to build: entry lane end (p0, h0) to exit lane start (p1, h1)."""

    src: int
    dst: int
    turn: Turn
    delta_deg: float
    p0: np.ndarray
    h0: float
    p1: np.ndarray
    h1: float


def build_junction(
    node: int,
    center: np.ndarray,
    arms: list[Arm],
    roads: list[Road],
    lanes: list[Lane],
    cfg: RoadMapConfig,
) -> Intersection:
    """Create the connectors (appended to `lanes`), conflicts, outline and corner walkways.

    A corner whose rounded kerb leaves no room for the turn around it is rounded more widely
    (up to MAX_CORNER_RADIUS_M, and never past the mouths), so connectors stay inside.
    """
    junction = Intersection(
        id=node,
        center=np.asarray(center, dtype=float),
        polygon=np.zeros((0, 2)),
        arms=[(a.road_id, a.at_end) for a in arms],
    )
    moves = [
        m
        for a_in in arms
        for a_out in arms
        if a_in is not a_out
        for m in _movements(roads[a_in.road_id], a_in.at_end, roads[a_out.road_id],
                            a_out.at_end, lanes, len(arms) == 2)
    ]  # fmt: skip
    radii = [cfg.corner_radius_m] * len(arms)
    for _ in range(6):
        junction.polygon, junction.corner_kerbs, junction.corner_walkways = _outline(
            arms, roads, radii, cfg.sidewalk_width_m
        )
        inside = Polygon(junction.polygon).buffer(KERB_TOLERANCE_M)
        paths = [_connector_path(m.p0, m.h0, m.p1, m.h1, m.delta_deg, inside) for m in moves]
        outside = [LineString(p) for p in paths if not inside.contains(LineString(p))]
        with np.errstate(invalid="ignore"):  # GEOS gives NaN for degenerate pieces: far
            tight = [
                k
                for k, kerb in enumerate(junction.corner_kerbs)
                if radii[k] < MAX_CORNER_RADIUS_M
                and any(line.distance(LineString(kerb)) < 0.5 for line in outside)
            ]
        if not tight:
            break
        for k in tight:
            radii[k] = min(MAX_CORNER_RADIUS_M, 1.4 * radii[k])
    for m, pts in zip(moves, paths, strict=True):
        src, dst = lanes[m.src], lanes[m.dst]
        conn = Lane(
            id=len(lanes),
            kind=LaneKind.CONNECTOR,
            centerline=Polyline.from_points(pts),
            width_m=min(src.width_m, dst.width_m),
            speed_limit_mps=min(src.speed_limit_mps, dst.speed_limit_mps),
            intersection_id=junction.id,
            turn=m.turn,
            successors=[dst.id],
            predecessors=[src.id],
        )
        lanes.append(conn)
        src.successors.append(conn.id)
        dst.predecessors.append(conn.id)
        junction.connectors.append(conn.id)
    junction.conflicts = _conflicts(junction.connectors, lanes)
    return junction


def _incoming(road: Road, at_end: bool) -> list[int]:
    return road.lanes_fwd if at_end else road.lanes_bwd


def _outgoing(road: Road, at_end: bool) -> list[int]:
    return road.lanes_bwd if at_end else road.lanes_fwd


def _movements(
    road_in: Road, in_at_end: bool, road_out: Road, out_at_end: bool, lanes: list[Lane],
    bend: bool,
) -> list[_Movement]:  # fmt: skip
    """The lane pairs joined from one arm to another: straight/bend movements keep the lane
    (curb side to curb side, forking onto extra exit lanes), right turns leave from the curb
    lane, left turns from the centre lane; no U-turns."""
    ins, outs = _incoming(road_in, in_at_end), _outgoing(road_out, out_at_end)
    h0 = float(lanes[ins[0]].centerline.heading(lanes[ins[0]].length))
    h1 = float(lanes[outs[0]].centerline.heading(0.0))
    delta = float(np.rad2deg(np.angle(np.exp(1j * (h1 - h0)))))
    if abs(delta) > UTURN_MIN_DEG:
        return []
    turn = (
        Turn.STRAIGHT if abs(delta) < STRAIGHT_MAX_DEG else (Turn.LEFT if delta > 0 else Turn.RIGHT)
    )
    if bend or turn is Turn.STRAIGHT:
        pairs = [(i, _map_index(i, len(ins), len(outs))) for i in range(len(ins))]
        covered = {o for _, o in pairs}
        pairs += [(min(o, len(ins) - 1), o) for o in range(len(outs)) if o not in covered]
    elif turn is Turn.RIGHT:
        pairs = [(0, 0)]
    else:
        pairs = [(len(ins) - 1, len(outs) - 1)]
    out = []
    for i, o in pairs:
        src, dst = lanes[ins[i]], lanes[outs[o]]
        p0, p1 = src.centerline.xy[-1], dst.centerline.xy[0]
        out.append(_Movement(src.id, dst.id, turn, delta, p0, h0, p1, h1))
    return out


def _connector_path(
    p0: np.ndarray, h0: float, p1: np.ndarray, h1: float, delta_deg: float, inside: Polygon
) -> np.ndarray:
    """Centreline (N, 2) from an entry lane end (p0, heading h0) to an exit lane start.

    Turns follow the lanes' own directions to near where they meet, with a fillet there
    (the widest one that stays inside the junction outline); straight movements and fillets
    that do not fit use a cubic Bezier whose handles shrink until it fits.
    """
    u0, u1 = unit(h0), unit(h1)
    candidates: list[np.ndarray] = []
    if abs(delta_deg) >= STRAIGHT_MAX_DEG:
        t0, t1 = np.linalg.solve(np.stack([u0, -u1], axis=1), p1 - p0)  # p0 + t0 u0 = p1 - t1 u1
        if t0 > 0.5 and t1 > 0.5:
            corner = p0 + t0 * u0
            for r in (min(t0, t1), 12.0, 9.0, 7.0, 5.0, 4.0, 3.0):
                if r <= min(t0, t1):
                    a, b = corner - r * u0, corner + r * u1
                    arc = bezier(a, a + 0.55 * r * u0, b - 0.55 * r * u1, b, 40)
                    candidates.append(np.concatenate([[p0], arc, [p1]]))
    chord = float(np.linalg.norm(p1 - p0))
    k = 1 / 3 + (0.39 - 1 / 3) * min(1.0, abs(np.deg2rad(delta_deg)) / (np.pi / 2))
    for shrink in (1.0, 0.85, 0.7, 0.55, 0.4):
        kk = k * shrink * chord
        candidates.append(bezier(p0, p0 + kk * u0, p1 - kk * u1, p1, 200))
    for pts in candidates:
        if inside.contains(LineString(pts)):
            return np.asarray(Polyline.from_points(pts).resample(0.5).xy)
    return np.asarray(Polyline.from_points(candidates[0]).resample(0.5).xy)


def _map_index(i: int, n_in: int, n_out: int) -> int:
    """Lane index on the exit for straight/bend movements (curb side maps to curb side)."""
    if n_out == 1 or n_in == 1:
        return 0 if n_in == 1 else min(i, n_out - 1)
    return round(i * (n_out - 1) / (n_in - 1))


def _conflicts(connectors: list[int], lanes: list[Lane]) -> dict[int, set[int]]:
    """Connectors from different entry lanes that cross, touch or merge into the same exit."""
    out: dict[int, set[int]] = {c: set() for c in connectors}
    for n, a in enumerate(connectors):
        for b in connectors[n + 1 :]:
            la, lb = lanes[a], lanes[b]
            if la.predecessors == lb.predecessors:
                continue
            merge = la.successors == lb.successors
            pa, pb = la.centerline.xy, lb.centerline.xy
            d = np.min(np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=-1))
            if merge or d < CONFLICT_DISTANCE_M:
                out[a].add(b)
                out[b].add(a)
    return out


def _mouth(arm: Arm, road: Road) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left kerb point, right kerb point, outward unit tangent), each (2,), of the road
    segment's end at this junction, looking out of it: the end edge of `RoadMap.road_polygon`
    and the road's own direction there (on a curved road not the arm's direction at the
    junction centre)."""
    ref = road.reference.slice(road.s_start, road.s_end)
    left, right = ref.offset(road.half_width_m).xy, ref.offset(-road.half_width_m).xy
    if arm.at_end:
        t = ref.xy[-2] - ref.xy[-1]
        return right[-1], left[-1], t / np.linalg.norm(t)
    t = ref.xy[1] - ref.xy[0]
    return left[0], right[0], t / np.linalg.norm(t)


def _corner_curve(p: np.ndarray, x: np.ndarray, q: np.ndarray, n: int = 12) -> np.ndarray:
    """Rounded kerb from p to q with the sharp corner at x -> (n, 2)."""
    return bezier(p, p + 0.55 * (x - p), q + 0.55 * (x - q), q, n)


def _outline(
    arms: list[Arm], roads: list[Road], radii: list[float], sidewalk_width_m: float
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Junction outline (counter-clockwise), the kerb line of each corner (from arm k's left
    kerb to arm k+1's right kerb, rounded with radii[k] [m]) and the walkway polygon behind
    it (sidewalk-wide)."""
    outline: list[np.ndarray] = []
    kerbs: list[np.ndarray] = []
    walkways: list[np.ndarray] = []
    n = len(arms)
    for k in range(n):
        a, b = arms[k], arms[(k + 1) % n]
        pa_l, pa_r, ua = _mouth(a, roads[a.road_id])
        _, pb_r, ub = _mouth(b, roads[b.road_id])
        outline += [pa_r, pa_l]
        if abs(ua[0] * ub[1] - ua[1] * ub[0]) < 0.5:  # (nearly) parallel kerbs, see _curb_meeting
            kerb = np.stack([pa_l, pb_r])
        else:
            # the kerb lines pa_l + t_a ua and pb_r + t_b ub meet at x (t < 0: junction side)
            t_a, t_b = np.linalg.solve(np.stack([ua, -ub], axis=1), pb_r - pa_l)
            x = pa_l + t_a * ua
            qa = pa_l + min(t_a + radii[k], 0.0) * ua
            qb = pb_r + min(t_b + radii[k], 0.0) * ub
            kerb = np.concatenate([[pa_l], _corner_curve(qa, x, qb), [pb_r]])
        outline += list(kerb[1:-1])
        kerbs.append(kerb)
        walkways.append(_walkway_behind(kerb, sidewalk_width_m))
    return np.asarray(outline), kerbs, walkways


def _walkway_behind(kerb: np.ndarray, width_m: float) -> np.ndarray:
    """(K, 2) polygon of the strip `width_m` wide on the right of a kerb line (the junction,
    traversed counter-clockwise, is on its left); robust for acute and reflex corners."""
    strip = LineString(kerb).buffer(-width_m, single_sided=True, join_style="mitre")
    if strip.geom_type != "Polygon":
        strip = max(strip.geoms, key=lambda g: g.area)
    return np.asarray(strip.exterior.coords)[:-1]
