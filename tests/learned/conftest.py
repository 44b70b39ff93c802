"""Fixtures of the training tests: the `tiny` world's train/val caches and a tiny TrainConfig."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from learned.training.train_config import TrainConfig
from ppad_opt.config import load_config
from ppad_opt.data.converter import convert

REPO = Path(__file__).resolve().parents[2]
TINY_CONFIG = REPO / "configs" / "train" / "ego_mlp_tiny.yaml"


@pytest.fixture(scope="session")
def tiny_caches(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(train, val) caches of the `tiny` world (1 scene of 10 samples each), built once."""
    base = tmp_path_factory.mktemp("learned_caches")
    convert(tiny_world, "v1.0-mini", base / "train", split="mini_train", progress=False)
    convert(tiny_world, "v1.0-mini", base / "val", split="mini_val", progress=False)
    return base / "train", base / "val"


@pytest.fixture
def make_cfg(tiny_caches: tuple[Path, Path], tmp_path: Path):
    """`make_cfg(*overrides, out="run")`: configs/train/ego_mlp_tiny.yaml on the tiny caches,
    writing to tmp_path / out."""

    def make(*overrides: str, out: str = "run") -> TrainConfig:
        train, val = tiny_caches
        base = [
            f"data.train_cache={train}",
            f"data.val_cache={val}",
            f"output_dir={tmp_path / out}",
        ]
        return load_config(TINY_CONFIG, TrainConfig, [*base, *overrides])

    return make


@pytest.fixture(autouse=True)
def _restore_torch_threads():
    """Tests here may change torch's thread count (TrainConfig.cpu_threads); restore it."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)
