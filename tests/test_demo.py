"""`ppad demo` end to end on the real demo preset (slow: ~2 minutes on 2 cores)."""

import json
from pathlib import Path

import pytest

from ppad_opt.demo import run_demo
from ppad_opt.world.presets import DEMO


@pytest.mark.slow
def test_demo_world_has_turns_and_interactions_that_matter(tmp_path: Path, capsys):
    assert run_demo(tmp_path, seed=0) == 0
    printed = capsys.readouterr().out
    assert "demo train" in printed and "demo val" in printed
    summary = json.loads((tmp_path / "summary.json").read_text())
    train, val = summary["train"], summary["val"]
    assert train["scenes"] == DEMO.num_train_scenes and val["scenes"] == DEMO.num_val_scenes
    samples = train["samples"] + val["samples"]
    turns = sum(s["commands"].get("LEFT", 0) + s["commands"].get("RIGHT", 0) for s in (train, val))
    assert turns / samples >= 0.20  # nuScenes has ~26%; the issue asks for >= 20%
    valid = train["fut_valid"] + val["fut_valid"]
    expert = (train["expert_collision_rate"] * train["fut_valid"]
              + val["expert_collision_rate"] * val["fut_valid"]) / valid  # fmt: skip
    straight = (train["straight_collision_rate"] * train["fut_valid"]
                + val["straight_collision_rate"] * val["fut_valid"]) / valid  # fmt: skip
    assert expert <= 0.005
    assert straight >= 0.02 and straight >= 4 * max(expert, 0.005)
    # a second run finds everything in place and reproduces the same summary
    assert run_demo(tmp_path, seed=0) == 0
    assert "up to date" in capsys.readouterr().out
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
