"""The tiny world converted once, and its devkit tables, for the perception-metric tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from nuscenes.nuscenes import NuScenes

from ppad_opt.data.cache import Cache
from ppad_opt.metrics.detection_eval import load_nuscenes
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="session")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("perception") / "cache")


@pytest.fixture(scope="session")
def nusc(cache: Cache) -> NuScenes:
    return load_nuscenes(cache.manifest["dataroot"], cache.manifest["version"])
