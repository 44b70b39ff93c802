"""Shared fixtures: the hand-built tiny dataroot and its converted cache (built once)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.data.converter import convert
from tests.data.tiny_dataroot import VERSION, write_tiny_dataroot


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Read-only tiny dataroot (copy it with `tiny_root_copy` before changing anything)."""
    return write_tiny_dataroot(tmp_path_factory.mktemp("tiny") / "root")


@pytest.fixture
def tiny_root_copy(tiny_root: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(tiny_root, tmp_path / "root"))


@pytest.fixture(scope="session")
def tiny_cache_path(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tiny_cache") / "cache"
    convert(tiny_root, VERSION, out, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_cache(tiny_cache_path: Path) -> Cache:
    return open_cache(tiny_cache_path)


@pytest.fixture(scope="session")
def named_cache(tmp_path_factory: pytest.TempPathFactory) -> Cache:
    """The exporter's named scenes (tests/fixtures/named_scenes.py), converted."""
    from tests.fixtures import named_scenes as named

    base = tmp_path_factory.mktemp("named")
    root = named.export_named_scenes(base / "root")
    convert(root, named.FIXTURE_VERSION, base / "cache", progress=False)
    return open_cache(base / "cache")
