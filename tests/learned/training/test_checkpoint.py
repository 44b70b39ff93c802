"""Checkpoint format, and the named errors for configs/shapes/files that do not fit."""

from __future__ import annotations

import io

import pytest
import torch

from learned.models.ego_mlp import EgoMLP, EgoMLPConfig
from learned.training.checkpoint import (
    FORMAT,
    FORMAT_VERSION,
    CheckpointError,
    check_config_matches,
    config_differences,
    latest_checkpoint,
    load_checkpoint,
    load_model_state,
)
from learned.training.checkpoint_checksum import write_checksum
from learned.training.train_config import RESUME_MUST_MATCH
from learned.training.trainer import train
from ppad_opt.config import apply_overrides, config_hash, to_dict


@pytest.fixture
def trained(make_cfg):
    cfg = make_cfg("schedule.max_steps=5")
    return cfg, train(cfg)


def test_checkpoint_holds_state_config_normalisation_and_position(trained):
    cfg, result = trained
    raw = torch.load(result.checkpoint, weights_only=True)  # loads without unpickling code
    assert raw["format"] == FORMAT and raw["format_version"] == FORMAT_VERSION
    assert {"model", "optimizer", "scheduler", "rng", "metrics", "versions"} <= set(raw)
    assert raw["config"] == to_dict(cfg) and raw["config_hash"] == config_hash(cfg)
    assert raw["model_name"] == "ego_mlp" and raw["world_size"] == 1
    norm = raw["normalisation"]
    assert norm["image_size"] == [90, 160] and norm["mean_rgb"] == [0.485, 0.456, 0.406]
    assert len(norm["model"]["status_mean"]) == 9
    assert set(raw["rng"][0]) >= {"python", "numpy", "torch"}
    ck = load_checkpoint(result.checkpoint)
    assert (ck.step, ck.epoch, ck.step_in_epoch) == (5, 1, 0)  # 5 steps = one full epoch
    assert ck.config == cfg
    torch.testing.assert_close(
        ck.model_state["status_mean"], torch.tensor(norm["model"]["status_mean"])
    )


def test_a_run_directory_resolves_to_its_newest_checkpoint(trained, tmp_path):
    _, result = trained
    assert latest_checkpoint(tmp_path / "run") == result.checkpoint
    assert latest_checkpoint(tmp_path / "run" / "checkpoints") == result.checkpoint
    assert latest_checkpoint(tmp_path / "nothing") is None
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_checkpoint(tmp_path / "nothing")


def test_another_model_config_is_named_with_both_values(trained):
    cfg, result = trained
    ck = load_checkpoint(result.checkpoint)
    other = apply_overrides(cfg, ["model.ego_mlp.use_past=false", "logging.log_every=1"])
    with pytest.raises(
        CheckpointError, match=r"'model\.ego_mlp\.use_past': checkpoint True, config False"
    ):
        check_config_matches(ck, other, RESUME_MUST_MATCH)
    relaxed = check_config_matches(
        ck, apply_overrides(cfg, ["logging.log_every=1"]), RESUME_MUST_MATCH
    )
    assert relaxed == [("logging.log_every", 5, 1)]


def test_config_differences_lists_nested_leaves():
    a = {"x": 1, "s": {"a": [1, 2], "b": "k"}}
    b = {"x": 1, "s": {"a": [1, 3], "b": "k"}, "new": 2}
    assert config_differences(a, b) == [("new", None, 2), ("s.a", [1, 2], [1, 3])]


def test_mismatching_shapes_name_the_parameter_and_both_shapes(trained):
    _, result = trained
    ck = load_checkpoint(result.checkpoint)
    wider = EgoMLP(EgoMLPConfig(hidden_dims=(48, 32)))
    with pytest.raises(
        CheckpointError,
        match=r"parameter 'mlp\.0\.weight': checkpoint \(32, 18\), model \(48, 18\)",
    ):
        load_model_state(wider, ck.model_state, "checkpoint X")


def test_missing_and_unexpected_keys_are_named_when_strict(trained):
    _, result = trained
    state = dict(load_checkpoint(result.checkpoint).model_state)
    state.pop("head.bias")
    state["extra.weight"] = torch.zeros(1)
    model = EgoMLP(EgoMLPConfig(hidden_dims=(32, 32)))
    with pytest.raises(
        CheckpointError, match=r"'head\.bias' missing.*'extra\.weight' not in the model"
    ):
        load_model_state(model, state, "ckpt")
    load_model_state(model, state, "ckpt", strict=False)  # a warning only


def _rewrite(path, **changes):
    """Rewrite a checkpoint with `changes`, as a writer of other contents would (checksum too)."""
    raw = torch.load(path, weights_only=True)
    raw.update(changes)
    buf = io.BytesIO()
    torch.save(raw, buf)
    path.write_bytes(buf.getvalue())
    write_checksum(path, buf.getvalue())


def test_another_format_version_is_refused(trained):
    _, result = trained
    _rewrite(result.checkpoint, format_version=FORMAT_VERSION + 1)
    with pytest.raises(CheckpointError, match="format version 2"):
        load_checkpoint(result.checkpoint)


def test_a_stored_config_with_an_unknown_key_is_refused_naming_it(trained):
    _, result = trained
    raw = torch.load(result.checkpoint, weights_only=True)
    raw["config"]["model"]["ego_mlp"]["widht"] = 3
    _rewrite(result.checkpoint, config=raw["config"])
    with pytest.raises(CheckpointError, match=r"model\.ego_mlp\.widht"):
        load_checkpoint(result.checkpoint)


def test_a_file_that_is_no_checkpoint_is_refused(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="not a ppad-opt checkpoint"):
        load_checkpoint(other)
