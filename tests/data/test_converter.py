"""End-to-end conversion of the hand-built tiny dataroot (tests/data/tiny_dataroot.py)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.types import Command, DetectionClass, SampleRecord
from tests.data.tiny_dataroot import (
    EGO_SPEED,
    GAP_KEYFRAME,
    KEYFRAMES,
    LEAD_SPEED,
    LIDAR_T,
    SCENES,
    VERSION,
)


def scene(cache: Cache, name: str) -> list[SampleRecord]:
    j = next(i for i, s in enumerate(cache.scenes) if s["name"] == name)
    return cache.scene_records(j)


def agent(record: SampleRecord, instance_name: str, scene_name: str) -> int:
    from tests.data.tiny_dataroot import tok

    return record.agents.instance_token.index(tok("inst", scene_name, instance_name))


def test_counts_and_order(tiny_cache: Cache) -> None:
    assert len(tiny_cache) == len(SCENES) * KEYFRAMES
    assert [s["name"] for s in tiny_cache.scenes] == list(SCENES)
    records = scene(tiny_cache, "scene-0061")
    assert [r.frame_index for r in records] == list(range(KEYFRAMES))
    assert records[0].prev_token == "" and records[-1].next_token == ""
    assert all(a.next_token == b.sample_token for a, b in itertools.pairwise(records))


def test_ego_future_is_the_lidar_origin_in_the_current_frame(tiny_cache: Cache) -> None:
    records = scene(tiny_cache, "scene-0061")
    for r in records:
        n_valid = min(6, KEYFRAMES - 1 - r.frame_index)
        steps = np.arange(1, 7)
        want = np.stack([0 * steps, EGO_SPEED * 0.5 * np.minimum(steps, max(n_valid, 0))], -1)
        np.testing.assert_allclose(r.ego_future.xy, want, atol=1e-6)
        np.testing.assert_array_equal(r.ego_future.valid, steps <= n_valid)
        assert r.command is Command.STRAIGHT
        assert r.fut_valid == (r.frame_index < KEYFRAMES - 6)
    np.testing.assert_allclose(records[5].ego_past.xy, [[0, -5.0], [0, -2.5]], atol=1e-6)
    np.testing.assert_array_equal(records[0].ego_past.valid, [False, False])
    np.testing.assert_array_equal(records[1].ego_past.valid, [False, True])


def test_ego_status_from_can_and_from_poses(tiny_cache: Cache) -> None:
    with_can = scene(tiny_cache, "scene-0061")
    for r in with_can:
        assert r.ego_state.source == "can_bus"
        np.testing.assert_allclose(r.ego_state.velocity_mps, [0.0, EGO_SPEED], atol=1e-9)
        assert r.ego_state.can_speed_mps == pytest.approx(EGO_SPEED)
        np.testing.assert_allclose(r.can_bus[13:16], [EGO_SPEED, 0, 0])
    no_can = scene(tiny_cache, "scene-0161")  # in the devkit's CAN blacklist: no files
    assert all(r.ego_state.source == "poses" for r in no_can)
    np.testing.assert_array_equal(no_can[0].ego_state.velocity_mps, [0.0, 0.0])
    assert no_can[0].ego_state.can_speed_mps == 0.0
    for r in no_can[1:]:
        np.testing.assert_allclose(r.ego_state.velocity_mps, [0.0, EGO_SPEED], atol=1e-6)
        np.testing.assert_allclose(r.ego_state.accel_mps2, [0.0, 0.0], atol=1e-6)
        np.testing.assert_array_equal(r.can_bus[7:16], np.zeros(9))


def test_agents_are_in_the_planning_frame_with_devkit_velocities(tiny_cache: Cache) -> None:
    r = scene(tiny_cache, "scene-0553")[2]
    assert "animal" not in r.agents.category  # outside the 10 detection classes
    i = agent(r, "lead", "scene-0553")
    lead_y = 15.0 + (LEAD_SPEED - EGO_SPEED) * 1.0 - LIDAR_T[0]
    np.testing.assert_allclose(r.agents.center_m[i, :2], [0.0, lead_y], atol=1e-6)
    np.testing.assert_allclose(r.agents.velocity_mps[i], [0.0, LEAD_SPEED], atol=1e-6)
    assert r.agents.yaw_rad[i] == pytest.approx(np.pi / 2)
    assert r.agents.label[i] == DetectionClass.CAR
    assert r.agents.attribute[i] == "vehicle.moving" and r.agents.visibility[i] == 4
    w = agent(r, "walker", "scene-0553")
    np.testing.assert_allclose(r.agents.velocity_mps[w], [-1.2, 0.0], atol=1e-6)  # north = left
    assert r.agents.yaw_rad[w] == pytest.approx(np.pi)
    np.testing.assert_allclose(
        r.agent_futures.xy[i, :, 1] - lead_y, 2.0 * np.arange(1, 7), atol=1e-6
    )
    cone = agent(scene(tiny_cache, "scene-0553")[0], "cone", "scene-0553")
    assert np.isnan(scene(tiny_cache, "scene-0553")[0].agents.velocity_mps[cone]).all()


def test_agent_future_steps_follow_the_keyframe_chain_not_the_count(tiny_cache: Cache) -> None:
    r = scene(tiny_cache, "scene-0061")[GAP_KEYFRAME - 1]  # keyframe t+1 lacks `gappy`
    g = agent(r, "gappy", "scene-0061")
    np.testing.assert_array_equal(r.agent_futures.valid[g], [False, True, True, True, True, True])
    y0 = r.agents.center_m[g, 1]
    # `gappy` moves at EGO_SPEED: 2.5 m per step in the *current* frame; the missing step 1
    # holds the current position
    np.testing.assert_allclose(r.agent_futures.xy[g, 1:, 1] - y0, 2.5 * np.arange(2, 7), atol=1e-6)
    np.testing.assert_allclose(r.agent_futures.xy[g, 0, 1], y0)


def test_future_boxes_hold_every_annotation_of_the_next_keyframes(tiny_cache: Cache) -> None:
    records = scene(tiny_cache, "scene-0061")
    r = records[0]
    fb = r.future_boxes
    assert set(fb.step.tolist()) == set(range(1, 7))
    for k in range(1, 7):
        assert (fb.step == k).sum() == len(records[k].agents)
    lead = [i for i, t in enumerate(fb.boxes.instance_token) if t == r.agents.instance_token[0]]
    np.testing.assert_allclose(fb.boxes.center_m[lead, :2], r.agent_futures.xy[0], atol=1e-9)
    assert len(records[-1].future_boxes.boxes) == 0


def test_cameras_use_their_own_ego_pose(tiny_cache: Cache) -> None:
    r = scene(tiny_cache, "scene-0061")[4]
    assert [c.channel for c in r.cameras][:2] == ["CAM_FRONT", "CAM_FRONT_RIGHT"]
    front = r.cameras[0]
    # CAM_FRONT fires 10 ms after the LiDAR: 5 cm further forward; mounted 1.0 m, LiDAR 0.94 m
    np.testing.assert_allclose(
        front.sensor_to_lidar[:3, 3], [0.0, 0.06 + 0.05, 1.5 - 1.84], atol=1e-9
    )
    np.testing.assert_allclose(front.sensor_to_lidar[:3, 2], [0.0, 1.0, 0.0], atol=1e-9)  # z fwd
    assert front.width == 32 and front.height == 18


def test_map_vectors_see_the_road(tiny_cache: Cache) -> None:
    r = scene(tiny_cache, "scene-0061")[0]
    dividers = r.map_vectors.points_m[r.map_vectors.label == 0]
    np.testing.assert_allclose(np.sort(dividers[:, 0, 0]), [-1.75, 1.75], atol=1e-6)
    assert r.map_vectors.points_m.shape[1:] == (20, 2)
    assert (np.abs(r.map_vectors.points_m[..., 0]) <= 15).all()


def test_status_does_not_change_when_only_the_future_changes(
    tiny_root_copy: Path, tmp_path: Path
) -> None:
    """Rewrite CAN messages and ego poses after keyframe 4 of two scenes: keyframes <= 4 keep
    their ego status and can_bus vector."""
    before = tmp_path / "before"
    convert(tiny_root_copy, VERSION, before, progress=False)
    t_cut = scene(open_cache(before), "scene-0061")[4].timestamp_us
    can = tiny_root_copy / "can_bus" / "scene-0061_pose.json"
    msgs = json.loads(can.read_text())
    for m in msgs:
        if m["utime"] > t_cut:
            m["vel"], m["accel"] = [30.0, 1.0, 0.0], [3.0, 3.0, 3.0]
    can.write_text(json.dumps(msgs))
    poses_path = tiny_root_copy / VERSION / "ego_pose.json"
    poses = json.loads(poses_path.read_text())
    t0_no_can = scene(open_cache(before), "scene-0161")[4].timestamp_us
    for p in poses:
        if p["timestamp"] > t0_no_can and p["timestamp"] < t0_no_can + 10_000_000:
            p["translation"][1] += 3.0
    poses_path.write_text(json.dumps(poses))
    after = tmp_path / "after"
    convert(tiny_root_copy, VERSION, after, progress=False)
    for name in ("scene-0061", "scene-0161"):
        a, b = scene(open_cache(before), name), scene(open_cache(after), name)
        for ra, rb in zip(a[:5], b[:5], strict=True):
            np.testing.assert_array_equal(ra.ego_state.as_vector(), rb.ego_state.as_vector())
            np.testing.assert_array_equal(ra.can_bus, rb.can_bus)
        assert not np.array_equal(a[5].ego_state.as_vector(), b[5].ego_state.as_vector())


def test_split_selects_scenes_by_name(tiny_root: Path, tmp_path: Path) -> None:
    stats = convert(tiny_root, VERSION, tmp_path / "val", split="mini_val", progress=False)
    assert (stats.scenes, stats.samples) == (1, KEYFRAMES)
    assert [s["name"] for s in open_cache(tmp_path / "val").scenes] == ["scene-0103"]
    with pytest.raises(ValueError, match="unknown split 'nope'"):
        convert(tiny_root, VERSION, tmp_path / "x", split="nope", progress=False)
    with pytest.raises(ValueError, match="selects none"):
        convert(tiny_root, VERSION, tmp_path / "x", split="test", progress=False)


def test_existing_output_needs_overwrite(tiny_root: Path, tiny_cache_path: Path) -> None:
    with pytest.raises(FileExistsError):
        convert(tiny_root, VERSION, tiny_cache_path, progress=False)
