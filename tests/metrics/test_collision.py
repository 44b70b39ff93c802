"""Collision detectors on named scenes (answers derived by hand) and their fast paths."""

import numpy as np

from ppad_opt.boxes import sat_overlap
from ppad_opt.metrics import MetricsConfig, evaluate_sample
from ppad_opt.metrics.collision import (
    detect_collisions,
    detector_boxes,
    ego_footprints,
    ego_headings,
    occupancy,
    record_collisions,
)
from ppad_opt.metrics.grid import grid_hits
from tests.metrics.records import (
    CAR_LENGTH,
    Agent,
    make_record,
    pedestrian_ahead,
    stopped_car_10m_ahead,
    straight_plan,
)

CFG = MetricsConfig()


def first_hit(hits: np.ndarray) -> int | None:
    """1-based first True step, or None."""
    idx = np.nonzero(hits)[0]
    return int(idx[0]) + 1 if idx.size else None


def test_driving_into_a_stopped_car_hits_at_the_predicted_step_in_every_detector():
    record = stopped_car_10m_ahead()
    plan = straight_plan(4.0)  # y_k = 2 k
    # ego front = y_k + 0.5 (centre ahead) + 4.084 / 2 = 2 k + 2.542; car rear = 10 - 4.5/2 = 7.75
    # k = 2: 6.542 < 7.75 (1.21 m clear, > 2 cells); k = 3: 8.542 > 7.75 (0.79 m deep)
    assert 10 - CAR_LENGTH / 2 == 7.75
    m = evaluate_sample(record, plan, CFG)
    for det in ("grid", "grid_uniad", "box"):
        assert first_hit(m.collision[det]) == 3, det
        assert m.collision[det][2:].all(), det  # the car stays where it is
        assert not m.gt_collision[det].any(), det  # the expert stands still, 5.2 m behind it


def test_stopping_short_of_the_car_never_collides():
    m = evaluate_sample(stopped_car_10m_ahead(), straight_plan(0.8), CFG)  # y_6 = 2.4, front 4.94
    assert not any(m.collision[d].any() for d in m.collision)


def test_passing_the_car_one_lane_over_is_clear():
    # car spans x in [-0.95, 0.95]; ego at x = 3.0 spans [2.075, 3.925]: 1.125 m apart
    m = evaluate_sample(stopped_car_10m_ahead(), straight_plan(6.0, x_m=3.0), CFG)
    assert not any(m.collision[d].any() for d in m.collision)


def test_uniad_grid_ignores_pedestrians():
    record = pedestrian_ahead()  # 0.7 m pedestrian at y = 8: spans y in [7.65, 8.35]
    plan = straight_plan(4.0)  # ego spans [2 k - 1.542, 2 k + 2.542]
    # k = 2: front 6.542, 1.108 m short; k = 3: [4.458, 8.542] covers the pedestrian
    m = evaluate_sample(record, plan, CFG)
    assert first_hit(m.collision["grid"]) == 3
    assert first_hit(m.collision["box"]) == 3
    assert not m.collision["grid_uniad"].any()


def test_grid_drops_agents_outside_the_perception_range_but_uniad_keeps_them():
    # a car 35 m ahead at t0 (|y| > 30) that stays there: only the +-50 m UniAD grid sees it
    record = make_record(agents=[Agent(xy=(0.0, 35.0))])
    plan = straight_plan(12.0)  # y_6 = 36
    hits = record_collisions(record, plan[None], CFG)
    assert not hits["grid"].any()
    assert hits["grid_uniad"][0, -1] and hits["box"][0, -1]


def test_grid_uses_agent_futures_only_where_valid():
    valid = np.array([1, 1, 0, 0, 1, 1], bool)
    record = make_record(agents=[Agent(xy=(0.0, 10.0), future_valid=valid)])
    hits = record_collisions(record, np.tile([[0.0, 8.0]], (6, 1))[None], CFG)
    for det in ("grid", "grid_uniad", "box"):
        assert (hits[det][0] == valid).all(), det


def test_grid_needs_lidar_points_and_a_detection_class():
    for agent in (
        Agent(xy=(0.0, 10.0), num_lidar_pts=0),
        Agent(xy=(0.0, 10.0), category="vehicle.emergency.police", label=-1),  # type: ignore[arg-type]
        Agent(xy=(0.0, 10.0), category="movable_object.barrier", label=9),  # type: ignore[arg-type]
    ):
        hits = record_collisions(
            make_record(agents=[agent]), np.tile([[0, 8.0]], (6, 1))[None], CFG
        )
        assert not hits["grid"].any(), agent.category
        # box: vehicles and humans by name, whatever their class or lidar points
        assert hits["box"].all() == agent.category.startswith("vehicle."), agent.category


def test_segment_headings_hold_short_steps_and_start_forward():
    xy = np.array([[0.0, 0.5], [0.0, 0.9], [1.0, 1.9], [1.2, 1.9], [1.2, 0.0], [1.2, 0.0]])
    yaw = ego_headings(xy, 1.0)
    # < 1 m: held at +y; (1, 1) -> 45 deg; 0.2 m: held; 1.9 m backwards -> -90 deg; 0: held
    expected = [np.pi / 2, np.pi / 2, np.pi / 4, np.pi / 4, -np.pi / 2, -np.pi / 2]
    assert np.allclose(yaw, expected)


def test_oriented_footprint_is_centred_half_a_metre_ahead():
    fp = ego_footprints(np.array([[0.0, 0.0], [2.0, 0.0]]), CFG)  # heading +y, then +x
    # first step < 1 m: held at +y, centre 0.5 m ahead along +y; second heads +x
    assert np.allclose(fp[0].mean(0), [0.0, 0.5]) and np.allclose(fp[1].mean(0), [2.5, 0.0])
    # second segment (0,0)->(2,0) heads +x: the length axis lies along x
    assert np.isclose(np.ptp(fp[1][:, 0]), 4.084) and np.isclose(np.ptp(fp[1][:, 1]), 1.85)


def test_fast_detectors_equal_the_reference_implementations():
    """Pre-filtering and windowed rasterisation change nothing: compare with the full grid
    (`occupancy` + `grid_hits`) and with SAT on every (footprint, box) pair."""
    rng = np.random.default_rng(5)
    hits = 0
    kinds = [("vehicle.car", 0), ("human.pedestrian.adult", 5), ("vehicle.truck", 1)]
    for i in range(60):
        agents = []
        for _ in range(12):
            cat, label = kinds[int(rng.integers(3))]
            xy = rng.uniform([-8, -5], [8, 25])
            agents.append(
                Agent(
                    xy=tuple(xy),
                    length=float(rng.uniform(0.5, 8)),
                    width=float(rng.uniform(0.5, 2.5)),
                    yaw=float(rng.uniform(-3, 3)),
                    category=cat,
                    label=label,  # type: ignore[arg-type]
                    future_xy=xy + np.cumsum(rng.normal(0, 1, (6, 2)), axis=0),
                    future_yaw=rng.uniform(-3, 3, 6),
                )
            )
        record = make_record(f"r{i}", agents=agents)
        trajs = np.cumsum(rng.normal([0, 3], 1.5, (3, 6, 2)), axis=1)
        fps = ego_footprints(trajs, CFG)
        boxes = detector_boxes(record, CFG)
        fast = detect_collisions(boxes, trajs, fps, CFG)
        for det in ("grid", "grid_uniad"):
            ref = grid_hits(occupancy(boxes.of(det), CFG), trajs, CFG)
            assert (fast[det] == ref).all(), (i, det)
        b = boxes.of("box")
        ref = np.zeros((3, 6), bool)
        for k in range(len(b)):
            ref[:, b.step[k]] |= sat_overlap(fps[:, b.step[k]], b.corners(np.array([k]))[0]) > 0
        assert (fast["box"] == ref).all(), i
        hits += sum(int(fast[d].sum()) for d in fast)
    assert hits > 100  # the scenes are dense enough to test both outcomes
