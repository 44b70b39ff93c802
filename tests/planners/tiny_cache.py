"""The tiny procedural world converted to a cache, shared by the plans/planner/eval tests."""

from __future__ import annotations

from pathlib import Path

from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.world.presets import TINY


def convert_tiny_world(dataroot: Path, out: Path, split: str | None = None) -> Cache:
    """Convert the `tiny_world` dataroot (all scenes, or the devkit `split`) into `out`."""
    if not out.exists():
        convert(dataroot, TINY.version, out, split=split, progress=False)
    return open_cache(out)
