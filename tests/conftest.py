"""Session fixtures shared across test packages: worlds written by `ppad world`."""

from pathlib import Path

import pytest

from ppad_opt.world.generate import generate_world
from ppad_opt.world.presets import TINY


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The `tiny` preset, seed 0, written once per session (read-only for tests)."""
    out = tmp_path_factory.mktemp("tiny_world") / "dataroot"
    generate_world(TINY, 0, out, progress=False)
    return out
