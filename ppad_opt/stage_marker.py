"""Completion markers of resumable stages: a small JSON file written last, checked on resume.

A stage (a world, a cache, a training run) is reused only when its marker exists and records
the same inputs (`key`) as the rerun would use; an interrupted stage has no marker (it is
removed before the stage starts and written only after its output is complete), so it is
redone instead of being mistaken for a finished one. Writes are atomic (`ppad_opt.atomic`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_json

__all__ = ["FORMAT", "clear_marker", "marker_matches", "read_marker", "write_marker"]

FORMAT = "ppad-opt-stage-done"


def write_marker(path: Path, key: Mapping[str, Any], info: Mapping[str, Any] | None = None) -> Path:
    """Record that the stage whose inputs are `key` finished (`info`: what it produced)."""
    return atomic_write_json(
        path, {"format": FORMAT, "key": dict(key), "info": dict(info or {})}, indent=1
    )


def read_marker(path: Path) -> dict[str, Any] | None:
    """The marker at `path` ({"key", "info"}), or None when it is missing or not a marker."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        return None
    if not isinstance(data.get("key"), dict) or not isinstance(data.get("info"), dict):
        return None
    return data


def marker_matches(path: Path, key: Mapping[str, Any]) -> bool:
    """Whether the marker at `path` exists and records exactly the inputs `key`."""
    data = read_marker(path)
    return data is not None and data["key"] == json.loads(json.dumps(dict(key)))


def clear_marker(path: Path) -> None:
    """Remove the marker before its stage (re)starts."""
    path.unlink(missing_ok=True)
