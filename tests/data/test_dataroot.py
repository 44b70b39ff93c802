"""Dataroot layout checks: every missing or wrong piece is named in the DatarootError."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from nuscenes.can_bus.can_bus_api import NuScenesCanBus

from ppad_opt.data.converter import convert
from ppad_opt.data.dataroot import (
    CAN_BLACKLIST,
    TABLE_NAMES,
    DatarootError,
    check_dataroot,
    open_dataroot,
)
from tests.data.tiny_dataroot import LOCATION, VERSION


def test_blacklist_matches_the_devkit(tiny_root: Path) -> None:
    assert CAN_BLACKLIST == frozenset(NuScenesCanBus(dataroot=str(tiny_root)).can_blacklist)


def test_opens_a_complete_dataroot(tiny_root: Path) -> None:
    nusc, maps, can = open_dataroot(tiny_root, VERSION)
    assert len(nusc.scene) == 4 and set(maps) == {LOCATION} and can is not None


def test_wrong_version_lists_the_versions_present(tiny_root_copy: Path) -> None:
    (tiny_root_copy / VERSION).rename(tiny_root_copy / "v1.0-trainval")
    with pytest.raises(DatarootError, match=r"v1.0-mini not found.*present .*: v1.0-trainval"):
        open_dataroot(tiny_root_copy, VERSION)


@pytest.mark.parametrize("table", TABLE_NAMES)
def test_missing_table(tiny_root_copy: Path, table: str) -> None:
    (tiny_root_copy / VERSION / f"{table}.json").unlink()
    with pytest.raises(DatarootError, match=rf"table .*{VERSION}/{table}.json is missing"):
        open_dataroot(tiny_root_copy, VERSION)


def test_missing_map_expansion(tiny_root_copy: Path) -> None:
    (tiny_root_copy / "maps" / "expansion" / f"{LOCATION}.json").unlink()
    with pytest.raises(DatarootError, match=rf"map expansion .*expansion/{LOCATION}.json"):
        open_dataroot(tiny_root_copy, VERSION)


def test_missing_map_mask_png(tiny_root_copy: Path) -> None:
    (tiny_root_copy / "maps" / "mask.png").unlink()
    with pytest.raises(DatarootError, match=r"map mask .*maps/mask.png"):
        open_dataroot(tiny_root_copy, VERSION)


def test_broken_map_expansion_is_named(tiny_root_copy: Path) -> None:
    path = tiny_root_copy / "maps" / "expansion" / f"{LOCATION}.json"
    data = json.loads(path.read_text())
    del data["lane"]
    path.write_text(json.dumps(data))
    with pytest.raises(DatarootError, match=rf"cannot load map .*{LOCATION}.json: KeyError"):
        open_dataroot(tiny_root_copy, VERSION)


def test_missing_can_file_is_named(tiny_root_copy: Path, tmp_path: Path) -> None:
    (tiny_root_copy / "can_bus" / "scene-0553_pose.json").unlink()
    with pytest.raises(DatarootError, match=r"CAN bus file .*can_bus/scene-0553_pose.json"):
        convert(tiny_root_copy, VERSION, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    # a split without that scene converts
    convert(tiny_root_copy, VERSION, tmp_path / "val", split="mini_val", progress=False)


def test_missing_can_directory(tiny_root_copy: Path) -> None:
    for f in (tiny_root_copy / "can_bus").iterdir():
        f.unlink()
    (tiny_root_copy / "can_bus").rmdir()
    with pytest.raises(DatarootError, match=r"CAN bus directory .*can_bus is missing"):
        check_dataroot(tiny_root_copy, VERSION)
    # a blacklisted scene alone needs no CAN bus directory
    assert check_dataroot(tiny_root_copy, VERSION, scenes=["scene-0161"]) is False
    _, _, can = open_dataroot(tiny_root_copy, VERSION, scenes=["scene-0161"])
    assert can is None


def test_unknown_location(tiny_root_copy: Path) -> None:
    path = tiny_root_copy / VERSION / "log.json"
    logs = json.loads(path.read_text())
    logs[0]["location"] = "atlantis"
    path.write_text(json.dumps(logs))
    with pytest.raises(DatarootError, match=r"location 'atlantis'"):
        open_dataroot(tiny_root_copy, VERSION)


def test_not_a_directory(tmp_path: Path) -> None:
    with pytest.raises(DatarootError, match=r"is not a directory"):
        open_dataroot(tmp_path / "nothing", VERSION)


@pytest.mark.parametrize("table", TABLE_NAMES)
def test_empty_table_is_named(tiny_root_copy: Path, table: str) -> None:
    (tiny_root_copy / VERSION / f"{table}.json").write_text("")
    with pytest.raises(DatarootError, match=rf"{VERSION}/{table}.json: empty file$"):
        open_dataroot(tiny_root_copy, VERSION)


def _cut_after_first(text: str, char: str) -> str:
    return text[: text.index(char) + 1]


# (table, damage, the error after "<dataroot>/<version>/<table>.json: "); the column is that of
# the file's last character, or where the parser stopped.
DAMAGED_TABLES = [
    pytest.param("sample", lambda t: t[:40], "truncated JSON at line 1 col 40, where the file ends",
                 id="cut-in-a-string"),
    # Cut right after the first ']' (the "translation" list): it still looks like a list, so
    # only the devkit's load (through table_json.read_table) sees it.
    pytest.param("sample_annotation", lambda t: _cut_after_first(t, "]"), None, id="cut-after-]"),
    pytest.param("sample", lambda t: t.replace("{", "{{", 1),
                 "invalid JSON at line 1 col 3: Expecting property name", id="invalid"),
    pytest.param("sample", lambda t: '{"sample": []}', "not a JSON list of objects, but an object",
                 id="object"),
    pytest.param("sample", lambda t: "[1, 2]", "not a JSON list of objects, item 0 is a number",
                 id="list-of-numbers"),
]  # fmt: skip


@pytest.mark.parametrize(("table", "damage", "error"), DAMAGED_TABLES)
def test_damaged_table_is_named_with_line_and_column(
    tiny_root_copy: Path, table: str, damage: Callable[[str], str], error: str | None
) -> None:
    path = tiny_root_copy / VERSION / f"{table}.json"
    text = path.read_text()
    path.write_text(damage(text))
    if error is None:  # a one-line file cut after its first ']': col = that ']'s position
        error = rf"truncated JSON at line 1 col {text.index(']') + 1}, where the file ends"
    with pytest.raises(DatarootError, match=rf"^{path}: {error}"):
        open_dataroot(tiny_root_copy, VERSION)


def test_table_truncated_in_a_pretty_printed_file_names_line_and_column(
    tiny_root_copy: Path,
) -> None:
    path = tiny_root_copy / VERSION / "sample.json"
    pretty = json.dumps(json.loads(path.read_text()), indent=1)
    # Cut after line 3, `  "token": "...",` of width w: the file ends at line 3 col w.
    lines = pretty.split("\n")
    path.write_text("\n".join(lines[:3]))
    with pytest.raises(
        DatarootError, match=rf"sample.json: truncated JSON at line 3 col {len(lines[2])},"
    ):
        check_dataroot(tiny_root_copy, VERSION)
