"""The caches of the plans tests: the tiny world's train split and, as another dataset, its
val split (module scope: converted once per test module)."""

from pathlib import Path

import pytest

from ppad_opt.data.cache import Cache
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("plans") / "cache")


@pytest.fixture(scope="module")
def val_cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    """Another dataset: the val split of the same world."""
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("val") / "c", "mini_val")
