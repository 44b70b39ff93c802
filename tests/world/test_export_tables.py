"""Table-building rules without sensors: annotation radius and gap filling, visibility bins,
sweep timing, log names, sample_data chains."""

import itertools

import numpy as np
import pytest

from ppad_opt.world.export_tables import (
    ANNOTATION_RADIUS_M,
    KeyframeObservation,
    box_set,
    log_identity,
    scene_tables,
    static_tables,
    sweep_steps,
    validate_scene,
    visibility_token,
)
from ppad_opt.world.scene_log import AgentLog, EgoLog, SceneLog
from ppad_opt.world.sensor_rig import build_rig
from ppad_opt.world.world_config import SensorConfig
from tests.fixtures.named_scenes import T0_US

NS = "tables-test"
RIG = build_rig(SensorConfig(image_width=160))
K, EVERY = 6, 5  # keyframes, steps per keyframe
T = (K - 1) * EVERY + 1


def _scene_with_distances(distances: np.ndarray, present: np.ndarray) -> SceneLog:
    """Ego parked at the origin; agent a at (distances[a, step], 0) when present."""
    a = len(distances)
    zeros = np.zeros(T)
    ego = EgoLog(np.zeros((T, 2)), zeros, zeros, zeros, zeros, zeros)
    xy = np.stack([distances, np.zeros_like(distances)], axis=-1)
    agents = AgentLog(
        category=("vehicle.car",) * (a - 1) + ("movable_object.barrier",),
        size_wlh_m=np.tile([1.9, 4.6, 1.7], (a, 1)),
        xy=xy,
        z_m=np.full(a, 0.85),
        yaw=np.zeros((a, T)),
        speed_mps=np.zeros((a, T)),
        present=present,
        attribute=np.array([[2] * T] * (a - 1) + [[-1] * T], dtype=np.int8),
    )
    return SceneLog("scene-0061", "rules", "singapore-onenorth", T0_US, 0.1, EVERY, ego, agents)


def _fake_observations(scene: SceneLog) -> list[KeyframeObservation]:
    obs = []
    for k in scene.keyframe_steps:
        ids = box_set(scene, int(k)).instance_id
        obs.append(KeyframeObservation(ids, 10 + ids, np.full(len(ids), 0.7)))
    return obs


def _annotated_keyframes(tables: dict, instance_token: str) -> list[int]:
    sample_index = {s["token"]: i for i, s in enumerate(tables["sample"])}
    return [
        sample_index[a["sample_token"]]
        for a in tables["sample_annotation"]
        if a["instance_token"] == instance_token
    ]


def test_radius_gap_filling_and_presence_runs() -> None:
    per_kf = np.array(
        [
            [10, 70, 80, 20, 90, 95],  # in, out, out, in, out, out -> keyframes 0..3
            [61, 65, 70, 80, 90, 99],  # never within 60 m -> not annotated
            [30, 30, 30, 30, 30, 30],  # present only at keyframes 2..4
            [5, 5, 5, 5, 5, 5],  # present 0-1 and 3-5: two instances
        ],
        dtype=float,
    )
    present_kf = np.ones_like(per_kf, dtype=bool)
    present_kf[2] = [False, False, True, True, True, False]
    present_kf[3, 2] = False
    distances = np.repeat(per_kf, EVERY, axis=1)[:, :T]
    present = np.repeat(present_kf, EVERY, axis=1)[:, :T]
    scene = _scene_with_distances(distances, present)
    tables = scene_tables(NS, scene, RIG, _fake_observations(scene), [])
    by_count = sorted(_annotated_keyframes(tables, inst["token"]) for inst in tables["instance"])
    assert by_count == [[0, 1], [0, 1, 2, 3], [2, 3, 4], [3, 4, 5]]
    assert ANNOTATION_RADIUS_M == 60.0
    for inst in tables["instance"]:
        chain = [a for a in tables["sample_annotation"] if a["instance_token"] == inst["token"]]
        assert inst["nbr_annotations"] == len(chain)
        assert inst["first_annotation_token"] == chain[0]["token"] and chain[0]["prev"] == ""
        assert inst["last_annotation_token"] == chain[-1]["token"] and chain[-1]["next"] == ""
        for a, b in itertools.pairwise(chain):
            assert a["next"] == b["token"] and b["prev"] == a["token"]


def test_annotation_fields() -> None:
    distances = np.full((2, T), 12.0)
    scene = _scene_with_distances(distances, np.ones((2, T), dtype=bool))
    tables = scene_tables(NS, scene, RIG, _fake_observations(scene), [])
    car, barrier = tables["sample_annotation"][0], tables["sample_annotation"][-1]
    assert car["attribute_tokens"] == ["58aa28b1c2a54dc88e169808c07331e3"]  # vehicle.parked
    assert barrier["attribute_tokens"] == []
    assert car["num_lidar_pts"] == 10 and barrier["num_lidar_pts"] == 11
    assert car["num_radar_pts"] == 0 and car["visibility_token"] == "3"
    assert car["translation"] == [12.0, 0.0, 0.85] and car["size"] == [1.9, 4.6, 1.7]
    assert car["rotation"] == [1.0, 0.0, 0.0, 0.0]


def test_visibility_bins() -> None:
    assert [visibility_token(v) for v in (0.0, 0.39, 0.4, 0.59, 0.6, 0.79, 0.8, 1.0)] == list(
        "11223344"
    )


def test_sweeps_lie_between_keyframes_on_steps() -> None:
    scene = _scene_with_distances(np.zeros((1, T)), np.ones((1, T), dtype=bool))
    assert sweep_steps(scene, 0) == []
    assert sweep_steps(scene, 1)[:2] == [2, 7]
    assert sweep_steps(scene, 4)[:4] == [1, 2, 3, 4] and len(sweep_steps(scene, 4)) == 4 * (K - 1)
    with pytest.raises(ValueError, match="lidar_sweeps_per_keyframe"):
        sweep_steps(scene, 5)


def test_sample_data_chains_and_sweeps_belong_to_the_next_sample() -> None:
    scene = _scene_with_distances(np.full((1, T), 12.0), np.ones((1, T), dtype=bool))
    sweeps = sweep_steps(scene, 2)
    tables = scene_tables(NS, scene, RIG, _fake_observations(scene), sweeps)
    sd = tables["sample_data"]
    assert len(sd) == K * 7 + len(sweeps) == len(tables["ego_pose"])
    sample_ts = {s["token"]: s["timestamp"] for s in tables["sample"]}
    lidar = [r for r in sd if "LIDAR_TOP" in r["filename"]]
    assert [r["timestamp"] for r in lidar] == sorted(r["timestamp"] for r in lidar)
    for prev, rec in itertools.pairwise(lidar):
        assert prev["next"] == rec["token"] and rec["prev"] == prev["token"]
    for rec in sd:
        if rec["is_key_frame"]:
            assert rec["timestamp"] == sample_ts[rec["sample_token"]]
            assert rec["filename"].startswith("samples/")
        else:
            assert 0 < sample_ts[rec["sample_token"]] - rec["timestamp"] < 500_000
            assert rec["filename"].startswith("sweeps/LIDAR_TOP/")
        assert rec["ego_pose_token"] == rec["token"]


def test_log_identity_uses_local_time() -> None:
    scene = _scene_with_distances(np.zeros((1, T)), np.ones((1, T), dtype=bool))
    assert log_identity(scene) == ("n015-2018-08-02-03-26-40+0800", "2018-08-02")
    boston = SceneLog(**{**scene.__dict__, "location": "boston-seaport"})
    assert log_identity(boston) == ("n015-2018-08-01-15-26-40-0400", "2018-08-01")


def test_static_tables_have_full_fields() -> None:
    tables = static_tables()
    assert set(tables["category"][0]) == {"token", "name", "description"}
    assert set(tables["visibility"][0]) == {"token", "level", "description"}
    assert set(tables["sensor"][0]) == {"token", "channel", "modality"}


@pytest.mark.parametrize(
    ("category", "attribute", "match"),
    [
        ("vehicle.bicycle", 0, "expected cycle"),  # vehicle.moving on a bicycle
        ("vehicle.car", -1, "expected vehicle"),  # a car without an attribute
        ("movable_object.trafficcone", 7, "expected none"),  # a moving cone
        ("vehicle.spaceship", 0, "unknown category"),
    ],
)
def test_attributes_must_fit_their_category(category: str, attribute: int, match: str) -> None:
    scene = _scene_with_distances(np.full((2, T), 12.0), np.ones((2, T), dtype=bool))
    agents = AgentLog(
        **{
            **scene.agents.__dict__,
            "category": (category, "movable_object.barrier"),
            "attribute": np.array([[attribute] * T, [-1] * T], dtype=np.int8),
        }
    )
    bad = SceneLog(**{**scene.__dict__, "agents": agents})
    with pytest.raises(ValueError, match=match):
        validate_scene(bad)


def test_shape_mismatch_is_reported() -> None:
    scene = _scene_with_distances(np.full((2, T), 12.0), np.ones((2, T), dtype=bool))
    agents = AgentLog(**{**scene.agents.__dict__, "yaw": np.zeros((2, T - 1))})
    with pytest.raises(ValueError, match=r"agents\.yaw"):
        validate_scene(SceneLog(**{**scene.__dict__, "agents": agents}))
