"""Deterministic tokens, the official static tables and split-aware scene names."""

import re
from pathlib import Path

import pytest
from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.utils.splits import create_splits_scenes

from ppad_opt.world.scene_log import ATTRIBUTE_NAMES
from ppad_opt.world.scene_names import CAN_BLACKLIST, CAN_WARNING_IDS, pick_scene_names
from ppad_opt.world.tokens import (
    ATTRIBUTE_TABLE,
    CATEGORY_TABLE,
    SENSOR_TABLE,
    VISIBILITY_TABLE,
    make_token,
    make_uuid_token,
)


def test_tokens_are_deterministic_hex_and_namespaced() -> None:
    a = make_token("world-a", "sample", "scene-0061", 3)
    assert a == make_token("world-a", "sample", "scene-0061", 3)
    assert re.fullmatch(r"[0-9a-f]{32}", a)
    assert a != make_token("world-b", "sample", "scene-0061", 3)
    assert a != make_token("world-a", "sample", "scene-0061", 4)
    uuid = make_uuid_token("world-a", "lane", 7)
    assert re.fullmatch(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}", uuid)
    assert uuid.replace("-", "") == make_token("world-a", "lane", 7)
    with pytest.raises(ValueError, match="namespace"):
        make_token("", "x")


def test_static_tables_are_the_official_ones() -> None:
    assert len(CATEGORY_TABLE) == 23 and len({t for _, t, _ in CATEGORY_TABLE}) == 23
    assert dict((n, t) for n, t, _ in CATEGORY_TABLE)["vehicle.car"] == (
        "fd69059b62a3469fbaef25340c0eab7f"
    )
    assert tuple(n for n, _, _ in ATTRIBUTE_TABLE) == ATTRIBUTE_NAMES
    assert [t for t, _, _ in VISIBILITY_TABLE] == ["1", "2", "3", "4"]
    assert len(SENSOR_TABLE) == 12
    assert {m for _, m, _ in SENSOR_TABLE} == {"camera", "lidar", "radar"}


def test_scene_names_follow_the_devkit_splits() -> None:
    splits = create_splits_scenes()
    train, val = pick_scene_names("v1.0-trainval", 5, 3)
    assert train == splits["train"][:5] and val == splits["val"][:3]
    mini_train, mini_val = pick_scene_names("v1.0-mini", 8, 2)
    assert mini_train == splits["mini_train"] and mini_val == splits["mini_val"]


def test_scene_names_skip_can_bus_blacklist() -> None:
    train, val = pick_scene_names("v1.0-trainval", 700 - 120, 150 - 30)
    ids = {int(n[-4:]) for n in train + val}
    assert not ids & CAN_BLACKLIST
    assert not ids & CAN_WARNING_IDS
    assert len(set(train)) == len(train)


def test_too_many_scene_names_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="mini_val"):
        pick_scene_names("v1.0-mini", 1, 3)
    with pytest.raises(ValueError, match="version"):
        pick_scene_names("v1.0-test", 1, 1)
    with pytest.raises(ValueError, match=">= 0"):
        pick_scene_names("v1.0-mini", -1, 0)


def test_blacklists_match_the_devkit(tmp_path: Path) -> None:
    (tmp_path / "can_bus").mkdir()
    can = NuScenesCanBus(dataroot=str(tmp_path))
    assert set(can.can_blacklist) == CAN_BLACKLIST
    assert set(can.route_blacklist) <= CAN_WARNING_IDS
