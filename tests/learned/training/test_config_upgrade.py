"""Configs stored before a field existed are read with the value that rebuilds their network."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from learned.models.build import build_model
from learned.training.checkpoint import CheckpointError, load_checkpoint, load_model_state
from learned.training.config_upgrade import ADDED_FIELDS, upgrade_stored_config
from learned.training.train_config import TrainConfig
from ppad_opt.config import from_dict, load_config, to_dict

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = ROOT / "checkpoints" / "ppad_tiny_ego_status.pt"  # stored before agent_agent
AGENT_AGENT = "model.ppad.prediction_planning.interactions.agent_agent"


def _drop(tree: dict, dotted: str) -> dict:
    node = tree
    *parents, leaf = dotted.split(".")
    for part in parents:
        node = node[part]
    del node[leaf]
    return tree


def _ppad() -> TrainConfig:
    return load_config(ROOT / "configs/train/ppad_oracle_tiny.yaml", TrainConfig)


def test_an_absent_added_field_reads_as_its_earlier_value_and_nothing_else_changes():
    new = _ppad()
    tree = _drop(to_dict(new), AGENT_AGENT)
    cfg = from_dict(TrainConfig, upgrade_stored_config(tree, "test"))
    assert cfg.model.ppad.prediction_planning.interactions.agent_agent is False
    assert new.model.ppad.prediction_planning.interactions.agent_agent is True
    on = dataclasses.replace(
        cfg.model.ppad.prediction_planning,
        interactions=new.model.ppad.prediction_planning.interactions,
    )
    assert on == new.model.ppad.prediction_planning
    assert "agent_agent" not in tree["model"]["ppad"]["prediction_planning"]["interactions"]


def test_a_present_field_is_kept_and_a_missing_section_is_not_created():
    assert from_dict(TrainConfig, upgrade_stored_config(to_dict(_ppad()), "t")) == _ppad()
    no_ppad = to_dict(TrainConfig())
    assert no_ppad["model"]["ppad"] is None
    assert upgrade_stored_config(no_ppad, "t")["model"]["ppad"] is None
    assert [key for key, _ in ADDED_FIELDS] == [AGENT_AGENT]


def test_the_shipped_checkpoint_builds_its_own_network_strictly():
    ck = load_checkpoint(SHIPPED)
    pp = ck.config.model.ppad.prediction_planning
    assert pp.interactions.agent_agent is False
    model = build_model(ck.config.model)
    load_model_state(model, ck.model_state, str(SHIPPED))  # strict: every key fits
    on = dataclasses.replace(
        pp, interactions=dataclasses.replace(pp.interactions, agent_agent=True)
    )
    model_cfg = dataclasses.replace(
        ck.config.model, ppad=dataclasses.replace(ck.config.model.ppad, prediction_planning=on)
    )
    with pytest.raises(CheckpointError, match=r"self_attn.*missing from the checkpoint"):
        load_model_state(build_model(model_cfg), ck.model_state, str(SHIPPED))
