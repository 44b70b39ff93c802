"""`python -m learned.training.train`: runs a config, and reports bad input with status 2."""

from __future__ import annotations

import logging

from learned.training.checkpoint import load_checkpoint
from learned.training.train import main
from tests.learned.conftest import TINY_CONFIG


def test_main_trains_from_a_config_file_with_overrides(tiny_caches, tmp_path):
    train, val = tiny_caches
    out = tmp_path / "run"
    argv = ["--config", str(TINY_CONFIG), f"data.train_cache={train}", f"data.val_cache={val}",
            f"output_dir={out}", "schedule.max_steps=3"]  # fmt: skip
    assert main(argv) == 0
    assert load_checkpoint(out).step == 3
    assert main([*argv, "--resume", "schedule.max_steps=4"]) == 0
    assert load_checkpoint(out).step == 4


def test_main_names_an_unknown_override_and_returns_2(caplog, tmp_path):
    with caplog.at_level(logging.ERROR):
        assert main(["--config", str(TINY_CONFIG), "optimizer.learning_rate=1"]) == 2
    assert "optimizer.learning_rate" in caplog.text
