"""Open a nuScenes dataroot with the devkit, after checking its layout file by file.

The devkit fails late and vaguely on an incomplete dataroot (an `AssertionError` on a folder,
a `KeyError` deep in a loader, a `JSONDecodeError` naming no file); `check_dataroot` names the
missing or wrong thing first, and the tables are loaded through `table_json.read_table`, so a
table that is empty, truncated or not a list of objects is named with line and column.
Layout (nuscenes-devkit 1.2.0, ../shared/research/data.md §1):

    <dataroot>/<version>/{13 tables}.json
    <dataroot>/<map.filename>                    (the `map` table's PNG masks)
    <dataroot>/maps/expansion/<location>.json    (one per log location)
    <dataroot>/can_bus/<scene>_pose.json, <scene>_steeranglefeedback.json
"""

from __future__ import annotations

import re
from collections.abc import Collection
from pathlib import Path
from typing import Any

from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes

from ppad_opt.data import table_json

__all__ = [
    "CAN_BLACKLIST",
    "CAN_MESSAGES",
    "MAP_LOCATIONS",
    "TABLE_NAMES",
    "DatarootError",
    "check_dataroot",
    "has_can_bus",
    "open_dataroot",
]

# `NuScenes.table_names` in nuscenes-devkit 1.2.0: all 13 are loaded unconditionally.
TABLE_NAMES: tuple[str, ...] = (
    "category",
    "attribute",
    "visibility",
    "instance",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "log",
    "scene",
    "sample",
    "sample_data",
    "sample_annotation",
    "map",
)
# `map_expansion.map_api.locations`.
MAP_LOCATIONS: tuple[str, ...] = (
    "singapore-onenorth",
    "singapore-hollandvillage",
    "singapore-queenstown",
    "boston-seaport",
)
# The CAN messages the converter reads per scene.
CAN_MESSAGES: tuple[str, ...] = ("pose", "steeranglefeedback")
# `NuScenesCanBus(...).can_blacklist` of devkit 1.2.0 (set in its __init__, which needs a
# can_bus/ directory, so it is copied here; tests/data/test_dataroot.py compares the two).
CAN_BLACKLIST: frozenset[int] = frozenset((*range(161, 169), *range(170, 177), *range(309, 315)))
_SCENE_NAME = re.compile(r"^scene-\d{4}$")


class DatarootError(ValueError):
    """A dataroot that the devkit cannot load, or that lacks a file the converter needs."""


def _read_table(path: Path) -> list[dict[str, Any]]:
    try:
        return table_json.read_table(path)
    except table_json.TableError as exc:
        raise DatarootError(str(exc)) from exc


class _CheckedNuScenes(NuScenes):
    """`NuScenes` whose tables are read by `table_json.read_table` (errors name the file)."""

    def __load_table__(self, table_name: str) -> list[dict[str, Any]]:
        return _read_table(Path(self.table_root) / f"{table_name}.json")


def has_can_bus(scene_name: str) -> bool:
    """False for scenes the devkit blacklists as having no CAN bus data."""
    if not _SCENE_NAME.match(scene_name):
        return False
    return int(scene_name[-4:]) not in CAN_BLACKLIST


def check_dataroot(
    dataroot: str | Path, version: str, scenes: Collection[str] | None = None
) -> bool:
    """Check the layout of a nuScenes dataroot; raise DatarootError naming what is wrong.

    ``scenes`` limits the CAN-bus check to these scene names (default: every scene). Returns
    whether the CAN bus directory is needed (False only if every checked scene is blacklisted).
    """
    root = Path(dataroot)
    if not root.is_dir():
        raise DatarootError(f"dataroot {root} is not a directory")
    table_root = root / version
    if not table_root.is_dir():
        present = sorted(p.name for p in root.iterdir() if p.is_dir() and p.name.startswith("v"))
        raise DatarootError(
            f"version folder {table_root} not found; versions present in {root}: "
            f"{', '.join(present) or 'none'}"
        )
    for name in TABLE_NAMES:
        table = table_root / f"{name}.json"
        if not table.is_file():
            raise DatarootError(f"table {table} is missing")
        try:
            table_json.check_table_file(table)
        except table_json.TableError as exc:
            raise DatarootError(str(exc)) from exc

    for record in _read_table(table_root / "map.json"):
        png = root / str(record.get("filename", ""))
        if not record.get("filename") or not png.is_file():
            raise DatarootError(
                f"map mask {png} (map table record {record.get('token')}) is missing"
            )
    for log in _read_table(table_root / "log.json"):
        location = log.get("location")
        if location not in MAP_LOCATIONS:
            raise DatarootError(
                f"log {log.get('token')} has location {location!r}, not one of {MAP_LOCATIONS}"
            )
        expansion = root / "maps" / "expansion" / f"{location}.json"
        if not expansion.is_file():
            raise DatarootError(
                f"map expansion {expansion} (location of log {log['token']}) is missing"
            )

    names = [str(s.get("name")) for s in _read_table(table_root / "scene.json")]
    if scenes is not None:
        wanted = set(scenes)
        names = [n for n in names if n in wanted]
    for name in names:
        if not _SCENE_NAME.match(name):
            raise DatarootError(
                f"scene name {name!r} is not scene-NNNN (the devkit CAN API needs it)"
            )
    needs_can = [n for n in names if has_can_bus(n)]
    can_dir = root / "can_bus"
    if not needs_can:
        return False
    if not can_dir.is_dir():
        raise DatarootError(f"CAN bus directory {can_dir} is missing")
    for name in needs_can:
        for message in CAN_MESSAGES:
            path = can_dir / f"{name}_{message}.json"
            if not path.is_file():
                raise DatarootError(
                    f"CAN bus file {path} is missing (scene {name} is not in the devkit's "
                    "CAN blacklist)"
                )
    return True


def open_dataroot(
    dataroot: str | Path, version: str, scenes: Collection[str] | None = None
) -> tuple[NuScenes, dict[str, NuScenesMap], NuScenesCanBus | None]:
    """Check the layout (`check_dataroot`), then load the devkit objects.

    Returns the NuScenes database, one NuScenesMap per log location, and the CAN bus API (None
    when the `can_bus/` directory is absent and every scene in ``scenes`` is blacklisted).
    Loader failures are re-raised as DatarootError naming the file.
    """
    root = Path(dataroot)
    needs_can = check_dataroot(root, version, scenes)
    try:
        nusc: NuScenes = _CheckedNuScenes(version=version, dataroot=str(root), verbose=False)
    except DatarootError:
        raise
    except Exception as exc:  # the devkit raises bare Exceptions, KeyErrors, ...
        raise DatarootError(f"nuscenes-devkit cannot load {root / version}: {exc!r}") from exc
    maps: dict[str, NuScenesMap] = {}
    for location in sorted({log["location"] for log in nusc.log}):
        path = root / "maps" / "expansion" / f"{location}.json"
        try:
            maps[location] = NuScenesMap(dataroot=str(root), map_name=location)
        except Exception as exc:
            raise DatarootError(f"nuscenes-devkit cannot load map {path}: {exc!r}") from exc
    can: NuScenesCanBus | None = None
    if needs_can or (root / "can_bus").is_dir():
        can = NuScenesCanBus(dataroot=str(root))
    return nusc, maps, can
