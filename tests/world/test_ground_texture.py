"""The painted ground texture: layers where the road map puts them, transform, determinism."""

import numpy as np
import pytest

from ppad_opt.world import ground_texture as gt
from ppad_opt.world.ground_texture import GroundTexture, paint_ground_texture
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.world_config import RoadMapConfig

NOISE = 14  # surface noise amplitude (+-7 blotches, +-3 grain) plus anti-aliasing slack


@pytest.fixture(scope="module")
def road_map() -> RoadMap:
    return generate_road_map(
        RoadMapConfig(grid=(2, 2), curve_prob=0.0), "boston-seaport", np.random.default_rng(0)
    )


@pytest.fixture(scope="module")
def texture(road_map: RoadMap) -> GroundTexture:
    return paint_ground_texture(road_map)


def _two_lane_road(road_map: RoadMap) -> int:
    return next(
        r.id for r in road_map.roads if r.lanes_per_direction == 2 and r.parking_width_m > 0
    )


def _close(texel: np.ndarray, color: tuple[int, int, int], tol: int = NOISE) -> bool:
    return bool(np.abs(texel.astype(int) - np.asarray(color)).max() <= tol)


def test_pixel_from_map_matches_map_to_pixel(texture: GroundTexture) -> None:
    xy = np.array([[140.0, 150.0], [290.0, 270.0], [200.5, 201.25]])
    h = np.concatenate([xy, np.ones((3, 1))], axis=1) @ texture.pixel_from_map.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], texture.map_to_pixel(xy))
    # the top-left corner of the image is (x_min, y_max): pixel (0, 0) centre is half a texel in
    x0, y1 = texture.origin_xy
    centre = np.array([x0 + 0.5 / texture.px_per_m, y1 - 0.5 / texture.px_per_m])
    np.testing.assert_allclose(texture.map_to_pixel(centre), [0.0, 0.0], atol=1e-9)


def test_texture_covers_bounds_plus_margin(road_map: RoadMap, texture: GroundTexture) -> None:
    x_min, y_min, x_max, y_max = road_map.bounds()
    h, w = texture.image.shape[:2]
    assert texture.image.dtype == np.uint8 and texture.image.shape[2] == 3
    assert w == int(np.ceil((x_max - x_min + 60.0) * 10.0))
    assert h == int(np.ceil((y_max - y_min + 60.0) * 10.0))


def test_straight_road_cross_section_layers(road_map: RoadMap, texture: GroundTexture) -> None:
    road = road_map.roads[_two_lane_road(road_map)]
    ref = road.reference
    s = 0.5 * (road.s_start + road.s_end) + 1.5  # mid-road, not on a parking tick
    p, n = ref.interpolate(s), ref.normal(s)
    lanes = road.lanes_per_direction * road.lane_width_m
    yellow_off = (gt.DIVIDER_GAP_M + gt.DIVIDER_LINE_WIDTH_M) / 2
    cases = [
        (road.lane_offset_m(0, 1), gt.ASPHALT_BGR),  # a lane centre
        (yellow_off, gt.YELLOW_BGR),  # double yellow (its 0.12 m gap is ~1 texel)
        (-yellow_off, gt.YELLOW_BGR),
        (lanes + road.parking_width_m / 2, gt.PARKING_BGR),
        (road.half_width_m + gt.KERB_WIDTH_M / 4, gt.KERB_BGR),
        (-(road.half_width_m + road.sidewalk_width_m / 2), gt.SIDEWALK_BGR),
        (road.half_width_m + road.sidewalk_width_m + 5.0, gt.GRASS_BGR),
    ]
    for offset, color in cases:
        texel = texture.sample(p + offset * n)
        assert _close(texel, color), (offset, texel, color)


def test_lane_divider_is_dashed(road_map: RoadMap, texture: GroundTexture) -> None:
    midblock = {c.road_id for c in road_map.crossings if c.intersection_id < 0}
    marking = next(
        m for m in road_map.markings if m.kind == "lane_divider" and m.road_id not in midblock
    )
    dash, gap = gt.LANE_DASH_M
    k0 = int(marking.line.length / 2 / (dash + gap))  # mid-road: clear of end-of-road zebras
    for k in range(k0, k0 + 3):
        s_dash = gap / 2 + dash / 2 + k * (dash + gap)
        assert _close(texture.sample(marking.line.interpolate(s_dash)), gt.WHITE_BGR)
        assert _close(
            texture.sample(marking.line.interpolate(s_dash + (dash + gap) / 2)), gt.ASPHALT_BGR
        )


def test_zebra_stripes_run_along_the_road(road_map: RoadMap, texture: GroundTexture) -> None:
    """Stripes parallel to the road; the gaps are plain asphalt (dividers and parking strip
    stop at the crossing)."""
    crossing = road_map.crossings[0]
    p0, p1, _, p3 = crossing.polygon
    along, across = p1 - p0, p3 - p0
    span = float(np.linalg.norm(across))
    stripe, gap = gt.ZEBRA_STRIPE_M
    n = int((span - gap) // (stripe + gap))
    start = (span - (n * stripe + (n - 1) * gap)) / 2
    for k in range(n - 1):
        b_stripe = (start + k * (stripe + gap) + stripe / 2) / span
        b_gap = b_stripe + (stripe + gap) / 2 / span
        for a in (0.2, 0.5, 0.8):  # the same stripe all along the road direction
            assert _close(texture.sample(p0 + a * along + b_stripe * across), gt.WHITE_BGR)
            assert _close(texture.sample(p0 + a * along + b_gap * across), gt.ASPHALT_BGR)


def test_stop_lines_are_white(road_map: RoadMap, texture: GroundTexture) -> None:
    for stop in road_map.stop_lines:
        assert _close(texture.sample(stop.polygon.mean(axis=0)), gt.WHITE_BGR)


def test_painting_is_deterministic_and_seeded(road_map: RoadMap, texture: GroundTexture) -> None:
    again = paint_ground_texture(road_map)
    assert again.image.tobytes() == texture.image.tobytes()
    other = paint_ground_texture(road_map, seed=1)
    assert other.image.tobytes() != texture.image.tobytes()


def test_bad_resolution_is_refused(road_map: RoadMap) -> None:
    with pytest.raises(ValueError, match="px_per_m"):
        paint_ground_texture(road_map, px_per_m=0.0)
