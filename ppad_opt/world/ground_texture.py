"""A top-down colour texture of a RoadMap: what the cameras see of the ground plane z = 0.

The texture is painted once per map (`paint_ground_texture`) and sampled by homographies in
`camera_renderer` (and by `lidar` for ground intensity). Channel order is **BGR** uint8, as
OpenCV reads and writes it.

Texture <-> map transform (OpenCV convention: integer pixel coordinates are pixel centres):
    u = (x - x_min) * px_per_m - 0.5        (column, east)
    v = (y_max - y) * px_per_m - 0.5        (row, north is up: row 0 is the northern edge)
with (x_min, y_max) the map coordinates [m] of the texture's top-left corner, i.e.
`road_map.bounds()` grown by `margin_m`. `GroundTexture.pixel_from_map` is this as a 3 x 3 matrix.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from ppad_opt.world.road_map import Road, RoadMap

# BGR colours of the ground materials
GRASS_BGR = (60, 110, 85)
ASPHALT_BGR = (88, 88, 92)
PARKING_BGR = (112, 112, 116)
SIDEWALK_BGR = (168, 172, 174)
KERB_BGR = (215, 220, 222)
WHITE_BGR = (232, 234, 236)
YELLOW_BGR = (30, 180, 225)

# painted line geometry [m]: nuScenes-like urban markings
LANE_LINE_WIDTH_M = 0.15
LANE_DASH_M = (3.0, 6.0)  # dash, gap
DIVIDER_LINE_WIDTH_M = 0.12
DIVIDER_GAP_M = 0.12  # between the two yellow lines
KERB_WIDTH_M = 0.2
ZEBRA_STRIPE_M = (0.5, 0.5)  # stripe, gap (across the road)
TICK_WIDTH_M = 0.12
PARKING_PITCH_M = 6.5  # spot length along the kerb (road_features.PARKING_PITCH_M)

_SHIFT = 4  # fixed-point bits of OpenCV drawing coordinates
_NOISE_CELL_PX = 24  # size of the low-frequency noise blotches [px]


@dataclass(frozen=True)
class GroundTexture:
    """Top-down ground image of a map.

    image: (H, W, 3) uint8 BGR; px_per_m: resolution [px/m]; origin_xy: map (x_min, y_max) [m]
    of the image's top-left corner (see the module docstring for the transform).
    """

    image: np.ndarray
    px_per_m: float
    origin_xy: tuple[float, float]

    @property
    def pixel_from_map(self) -> np.ndarray:
        """(3, 3) homography: homogeneous map (x, y, 1) [m] -> texture (u, v, 1) [px]."""
        k = self.px_per_m
        x0, y1 = self.origin_xy
        return np.array([[k, 0.0, -x0 * k - 0.5], [0.0, -k, y1 * k - 0.5], [0.0, 0.0, 1.0]])

    def map_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) map points [m] -> (..., 2) texture (u, v) [px], pixel centres at integers."""
        xy = np.asarray(xy, dtype=np.float64)
        x0, y1 = self.origin_xy
        k = self.px_per_m
        return np.stack([(xy[..., 0] - x0) * k - 0.5, (y1 - xy[..., 1]) * k - 0.5], axis=-1)

    def sample(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) map points [m] -> (..., 3) uint8 BGR of the nearest texel (outside: grass)."""
        uv = np.rint(self.map_to_pixel(xy)).astype(np.int64)
        h, w = self.image.shape[:2]
        inside = (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)
        out = np.empty((*uv.shape[:-1], 3), dtype=np.uint8)
        out[...] = GRASS_BGR
        out[inside] = self.image[uv[..., 1][inside], uv[..., 0][inside]]
        return out


def paint_ground_texture(
    road_map: RoadMap, px_per_m: float = 10.0, margin_m: float = 30.0, seed: int = 0
) -> GroundTexture:
    """Paint the map's ground: grass, asphalt, parking strips, sidewalks, kerbs and markings.

    px_per_m: texture resolution [px/m]; margin_m: grass border around `road_map.bounds()`;
    seed: of the (deterministic) surface noise. Memory is 3 bytes per texel, e.g. ~60 MB for
    the default 4 x 4 grid map at 10 px/m.
    """
    if px_per_m <= 0 or margin_m < 0:
        raise ValueError(
            f"paint_ground_texture: need px_per_m > 0, margin_m >= 0, got {px_per_m}, {margin_m}"
        )
    x_min, y_min, x_max, y_max = road_map.bounds()
    x0, y1 = x_min - margin_m, y_max + margin_m
    width = int(np.ceil((x_max - x_min + 2 * margin_m) * px_per_m))
    height = int(np.ceil((y_max - y_min + 2 * margin_m) * px_per_m))
    tex = GroundTexture(np.empty((height, width, 3), np.uint8), px_per_m, (x0, y1))
    img = tex.image
    img[...] = GRASS_BGR
    painter = _Painter(tex)

    for sidewalk in road_map.sidewalks:
        painter.fill(sidewalk, SIDEWALK_BGR)
    for road in road_map.roads:
        painter.fill(road_map.road_polygon(road), ASPHALT_BGR)
    for junction in road_map.intersections:
        painter.fill(junction.polygon, ASPHALT_BGR)
    for road in road_map.roads:
        _paint_parking_strips(painter, road)
    for sidewalk in road_map.sidewalks:
        painter.stroke(sidewalk[: len(sidewalk) // 2], KERB_WIDTH_M, KERB_BGR)  # inner = kerb
    for marking in road_map.markings:
        if marking.kind == "lane_divider":
            _paint_dashes(painter, marking.line.xy, marking.line.s, LANE_LINE_WIDTH_M, WHITE_BGR)
        elif marking.kind == "road_divider":
            off = (DIVIDER_GAP_M + DIVIDER_LINE_WIDTH_M) / 2
            for side in (1.0, -1.0):
                painter.stroke(marking.line.offset(side * off).xy, DIVIDER_LINE_WIDTH_M, YELLOW_BGR)
        else:
            raise ValueError(f"paint_ground_texture: unknown marking kind {marking.kind!r}")
    for crossing in road_map.crossings:  # dividers and parking strips stop at a zebra
        painter.fill(crossing.polygon, ASPHALT_BGR)
        _paint_zebra(painter, crossing.polygon)
    for stop in road_map.stop_lines:
        painter.fill(stop.polygon, WHITE_BGR)
    for spot in road_map.parking_spots:
        road = road_map.roads[spot.road_id]
        along = np.array([np.cos(spot.yaw), np.sin(spot.yaw)])
        across = np.array([-along[1], along[0]]) * road.parking_width_m / 2
        for end in (-0.5, 0.5):
            mid = spot.center + end * PARKING_PITCH_M * along
            painter.stroke(np.stack([mid - across, mid + across]), TICK_WIDTH_M, WHITE_BGR)

    _add_surface_noise(img, np.random.default_rng(seed))
    return tex


class _Painter:
    """Anti-aliased polygon fills and constant-width strokes in map coordinates."""

    def __init__(self, tex: GroundTexture) -> None:
        self.tex = tex

    def _fixed(self, xy: np.ndarray) -> np.ndarray:
        return np.rint(self.tex.map_to_pixel(xy) * (1 << _SHIFT)).astype(np.int32)

    def fill(self, polygon_xy: np.ndarray, color: tuple[int, int, int]) -> None:
        """Fill a (K, 2) map-frame polygon [m] (any simple polygon)."""
        cv2.fillPoly(self.tex.image, [self._fixed(polygon_xy)], color, cv2.LINE_AA, _SHIFT)

    def stroke(self, line_xy: np.ndarray, width_m: float, color: tuple[int, int, int]) -> None:
        """Paint a (N, 2) polyline [m] as a band of width_m, butt ends, mitred at vertices."""
        line_xy = np.asarray(line_xy, dtype=np.float64)
        if len(line_xy) < 2:
            return
        t = np.gradient(line_xy, axis=0)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        n = np.stack([-t[:, 1], t[:, 0]], axis=1) * (width_m / 2)
        band = np.concatenate([line_xy + n, (line_xy - n)[::-1]])
        self.fill(band, color)


def _paint_dashes(
    painter: _Painter, xy: np.ndarray, s: np.ndarray, width_m: float, color: tuple[int, int, int]
) -> None:
    """Dashed line along a polyline with vertices xy (N, 2) at arc lengths s (N,) [m]."""
    dash, gap = LANE_DASH_M
    for s0 in np.arange(gap / 2, s[-1], dash + gap):
        s1 = min(s0 + dash, s[-1])
        ss = np.concatenate([[s0], s[(s > s0) & (s < s1)], [s1]])
        pts = np.stack([np.interp(ss, s, xy[:, 0]), np.interp(ss, s, xy[:, 1])], axis=1)
        painter.stroke(pts, width_m, color)


def _paint_parking_strips(painter: _Painter, road: Road) -> None:
    """The lighter kerb-side parking strips of a road, on both sides."""
    if road.parking_width_m <= 0:
        return
    ref = road.reference.slice(road.s_start, road.s_end)
    lanes = road.lanes_per_direction * road.lane_width_m
    for side in (1.0, -1.0):
        inner, outer = ref.offset(side * lanes).xy, ref.offset(side * road.half_width_m).xy
        painter.fill(np.concatenate([inner, outer[::-1]]), PARKING_BGR)


def _paint_zebra(painter: _Painter, polygon: np.ndarray) -> None:
    """Zebra stripes, parallel to the road, across a (4, 2) crossing polygon.

    Corner order as `road_features._cross_section`: p0 -> p1 runs along the road, p0 -> p3
    across it (kerb to kerb).
    """
    p0, p1, _, p3 = np.asarray(polygon, dtype=np.float64)
    along, across = p1 - p0, p3 - p0
    span = float(np.linalg.norm(across))
    stripe, gap = ZEBRA_STRIPE_M
    n = max(1, int((span - gap) // (stripe + gap)))
    start = (span - (n * stripe + (n - 1) * gap)) / 2
    for k in range(n):
        b0 = (start + k * (stripe + gap)) / span
        b1 = b0 + stripe / span
        quad = np.stack(
            [p0 + b0 * across, p0 + along + b0 * across, p0 + along + b1 * across, p0 + b1 * across]
        )
        painter.fill(quad, WHITE_BGR)


def _add_surface_noise(img: np.ndarray, rng: np.random.Generator) -> None:
    """In place: low-frequency blotches (+-7) plus fine grain (+-3) on every channel alike."""
    h, w = img.shape[:2]
    coarse = rng.uniform(-7.0, 7.0, (h // _NOISE_CELL_PX + 2, w // _NOISE_CELL_PX + 2))
    blotch = cv2.resize(coarse.astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    grain = rng.integers(-3, 4, (h, w), dtype=np.int16)
    noise = (np.rint(blotch).astype(np.int16) + grain)[..., None]
    img[...] = np.clip(img.astype(np.int16) + noise, 0, 255)
