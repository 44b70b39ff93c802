"""`ppad demo` end to end on the real demo preset with the shipped PPAD checkpoint (slow: ~3
minutes on 2 cores)."""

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
    # the baseline table on the val split: GT floor 0 here, the constant-velocity plan
    # (ego status only) collides with ground-truth agents, the ego-MLP beats it on L2
    assert "collision, box" in printed and "GT floor" in printed and "ego-mlp" in printed
    ev = {
        name: json.loads((tmp_path / "eval" / name / "metrics.json").read_text())
        for name in ("gt", "constant-velocity", "go-straight", "ego-mlp")
    }
    stp3 = {name: m["convention"]["stp3"]["raw"] for name, m in ev.items()}
    assert stp3["gt"]["l2"]["avg"] == 0.0
    for detector in ("collision_grid", "collision_box"):
        assert stp3["gt"][detector]["avg"] == 0.0
        assert stp3["constant-velocity"][detector]["avg"] > 0.002  # > 0.2 %: several samples
    assert stp3["ego-mlp"]["l2"]["avg"] < stp3["constant-velocity"]["l2"]["avg"]
    # the shipped PPAD checkpoint: better L2 than both baselines; its refined plans meet every
    # kinematic limit wherever the refinement was accepted; the report is written
    ppad = json.loads((tmp_path / "report" / "eval" / "metrics.json").read_text())
    for other in ("constant-velocity", "go-straight"):
        assert ppad["convention"]["stp3"]["raw"]["l2"]["avg"] < stp3[other]["l2"]["avg"]
    assert ppad["refine"]["kinematics_accepted"]["violating"] == 0
    assert ppad["refine"]["accepted"] > 0.8 * ppad["refine"]["samples"]
    assert "ppad (refined)" in printed and "refinement of ppad" in printed
    for name in ("summary.md", "summary.html", "samples.csv", "histograms.png"):
        assert (tmp_path / "report" / name).stat().st_size > 0, name
    pictures = list((tmp_path / "report").glob("worst_*.png"))
    assert len(pictures) == 12 and sum(p.stem.endswith("_cam") for p in pictures) == 6
    # a second run finds everything in place and reproduces the same summary and metrics
    assert run_demo(tmp_path, seed=0) == 0
    assert "up to date" in capsys.readouterr().out
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    again = json.loads((tmp_path / "eval" / "ego-mlp" / "metrics.json").read_text())
    assert again == ev["ego-mlp"]
    assert json.loads((tmp_path / "report" / "eval" / "metrics.json").read_text()) == ppad
