"""VAD's two-stage (progressive) schedule as shipped YAMLs: stage 1 trains perception and
motion only, stage 2 starts from stage 1's weights; each stage differs from its e2e config only
in the switches the schedule names."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from learned.training.checkpoint import load_checkpoint
from learned.training.train_config import TrainConfig
from learned.training.trainer import train
from ppad_opt.config import load_config, to_dict
from tests.learned.conftest import REPO
from tests.learned.training.test_ppad_training import _cfg

CONFIGS = REPO / "configs" / "train"
STAGE1_CHANGES = {"model.ppad.weights.plan", "model.ppad.weights.noisy",
                  "model.ppad.noisy_trajectory.enabled", "output_dir"}  # fmt: skip
STAGE2_CHANGES = {"model.ppad.weights.agent", "model.ppad.weights.map", "init_from", "output_dir"}
SCHEDULE = {"schedule.max_steps", "schedule.max_epochs", "schedule.warmup_steps"}


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _load(name: str) -> dict[str, Any]:
    return _flat(to_dict(load_config(CONFIGS / f"{name}.yaml", TrainConfig)))


@pytest.mark.parametrize("name", ["ppad_tiny", "ppad_paper"])
def test_stage_configs_change_only_the_schedule_switches(name: str) -> None:
    e2e, s1, s2 = _load(name), _load(f"{name}_stage1"), _load(f"{name}_stage2")
    assert set(s1) == set(e2e) == set(s2)
    assert {k for k in e2e if s1[k] != e2e[k]} - SCHEDULE == STAGE1_CHANGES
    assert {k for k in e2e if s2[k] != e2e[k]} - SCHEDULE == STAGE2_CHANGES
    assert s1["model.ppad.weights.plan"] == s1["model.ppad.weights.noisy"] == 0.0
    assert not s1["model.ppad.noisy_trajectory.enabled"]
    assert s2["init_from"] == s1["output_dir"]
    assert s2["model.ppad.weights.plan"] == e2e["model.ppad.weights.plan"] > 0
    # VAD's stage 2: detection and map x 0.4, motion as in stage 1
    assert s2["model.ppad.weights.agent"] == s2["model.ppad.weights.map"] == 0.4
    assert s2["model.ppad.weights.motion"] == e2e["model.ppad.weights.motion"] == 1.0


def test_the_papers_best_schedule_is_60_epochs_then_12_with_noisy_trajectories() -> None:
    """Table 1's second PPAD row: the whole network without the noisy branch for 60 epochs,
    then 12 epochs with it, from that run's weights; nothing else differs from ppad_paper."""
    e2e, first, tune = _load("ppad_paper"), _load("ppad_paper_e2e60"), _load("ppad_paper_noisy12")
    assert set(first) == set(e2e) == set(tune)
    assert {k for k in e2e if first[k] != e2e[k]} == {
        "model.ppad.weights.noisy",
        "model.ppad.noisy_trajectory.enabled",
        "output_dir",
    }
    assert {k for k in e2e if tune[k] != e2e[k]} == {
        "schedule.max_epochs", "init_from", "output_dir"}  # fmt: skip
    assert first["schedule.max_epochs"] == 60 and tune["schedule.max_epochs"] == 12
    assert first["model.ppad.weights.noisy"] == 0.0 < tune["model.ppad.weights.noisy"]
    assert not first["model.ppad.noisy_trajectory.enabled"]
    assert tune["model.ppad.noisy_trajectory.enabled"] and tune["init_from"] == first["output_dir"]


def test_stage_two_starts_from_the_weights_stage_one_trained(tiny_caches, tmp_path) -> None:
    quiet = ["logging.val_every=0", "logging.log_every=1", "logging.checkpoint_every=0"]
    first = train(_cfg(CONFIGS / "ppad_tiny_stage1.yaml", tiny_caches, tmp_path / "s1",
                       "schedule.max_steps=2", "schedule.warmup_steps=0", *quiet))  # fmt: skip
    for step in first.history:  # perception and motion train; the planning terms weigh 0
        assert all(v == 0 for k, v in step.terms.items() if k.startswith(("plan_", "noisy_")))
        assert step.terms["det_cls"] > 0 and step.terms["motion_traj"] > 0
    # lr ~ 0: the one stage-2 step leaves the weights where they started
    second = train(_cfg(CONFIGS / "ppad_tiny_stage2.yaml", tiny_caches, tmp_path / "s2",
                        f"init_from={tmp_path / 's1'}", "schedule.max_steps=1",
                        "optimizer.lr=1e-12", "optimizer.weight_decay=0", *quiet))  # fmt: skip
    assert any(v > 0 for k, v in second.history[0].terms.items() if k.startswith("plan_"))
    before = load_checkpoint(first.checkpoint).model_state
    after = load_checkpoint(second.checkpoint).model_state
    assert before.keys() == after.keys()
    for key, value in before.items():
        if "running_" in key or key.endswith("num_batches_tracked"):
            continue  # batch-norm statistics move in any training step, whatever the lr
        torch.testing.assert_close(after[key], value, rtol=0, atol=1e-6, msg=key)
