"""The shipped checkpoints are what `checkpoints/README.md` says: the one `ppad demo` plans with
perceives from the cameras and reads no ego status anywhere; the labelled second one feeds the
ego status to the planner. Both load strictly into the network their stored config builds."""

from __future__ import annotations

from pathlib import Path

import pytest

from learned.models.build import build_model
from learned.training.checkpoint import load_checkpoint, load_model_state
from ppad_opt.jobs.demo import SHIPPED_CHECKPOINT

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"


def test_the_demo_checkpoint_is_camera_only_and_reads_no_ego_status():
    assert SHIPPED_CHECKPOINT == CHECKPOINTS / "ppad_tiny_demo.pt"
    ck = load_checkpoint(SHIPPED_CHECKPOINT)  # verifies its sha256 file
    ppad = ck.config.model.ppad
    assert ck.config.model.name == "ppad" and ppad.perception == "camera"
    assert ppad.camera.bev.ego_status_in_bev is False
    assert ppad.prediction_planning.ego_status_in_planner is False
    assert ppad.prediction_planning.interactions.agent_agent is True
    assert ck.config.data.data.perception == "camera"


def test_the_second_checkpoint_is_the_ego_status_one():
    ck = load_checkpoint(CHECKPOINTS / "ppad_tiny_ego_status.pt")
    assert ck.config.model.ppad.prediction_planning.ego_status_in_planner is True


@pytest.mark.parametrize("name", ["ppad_tiny_demo.pt", "ppad_tiny_ego_status.pt"])
def test_a_shipped_checkpoint_loads_strictly(name):
    ck = load_checkpoint(CHECKPOINTS / name)
    load_model_state(build_model(ck.config.model), ck.model_state, name)  # every key fits
