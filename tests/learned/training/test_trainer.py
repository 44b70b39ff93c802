"""The training loop on the tiny world: it learns, resumes exactly, and refuses bad states."""

from __future__ import annotations

import json
import random
import shutil

import numpy as np
import pytest
import torch

from learned.models.build import build_model
from learned.models.ego_mlp import EgoMLP
from learned.models.planner import CheckpointPlanner
from learned.training.checkpoint import CheckpointError, load_checkpoint
from learned.training.distributed import DistContext
from learned.training.rng import seed_everything
from learned.training.train_config import TrainConfig
from learned.training.train_data import TrainData, planning_dataset
from learned.training.trainer import TrainingDiverged, train
from learned.training.validation import evaluate


def _train_l1(model: torch.nn.Module, cfg: TrainConfig) -> float:
    """Mean GT-command plan L1 [m] of `model` over the whole train cache."""
    loader = TrainData(cfg, DistContext()).val_loader()
    assert loader is not None
    loader = torch.utils.data.DataLoader(
        planning_dataset(cfg, cfg.data.train_cache), batch_size=4, collate_fn=loader.collate_fn
    )
    return evaluate(model, loader, torch.device("cpu"), DistContext())["val/plan_l1_m"]


def test_a_short_run_lowers_the_train_l1(make_cfg):
    cfg = make_cfg("schedule.max_steps=80", "optimizer.lr=3e-3", "model.ego_mlp.dropout=0.0")
    seed_everything(cfg.seed)
    before = build_model(cfg.model)  # the trainer's initial model: same seed, same statistics
    before.fit_normalisation(planning_dataset(cfg, cfg.data.train_cache))
    result = train(cfg)
    after = CheckpointPlanner(result.checkpoint).model
    l1_before, l1_after = _train_l1(before, cfg), _train_l1(after, cfg)
    assert l1_after < 0.6 * l1_before, (l1_before, l1_after)
    first, last = (
        np.mean([h.loss for h in result.history[:10]]),
        np.mean([h.loss for h in result.history[-10:]]),
    )
    assert last < first
    assert result.step == 80 and len(result.history) == 80 and result.nonfinite_steps == 0
    assert set(result.val) >= {"val/loss", "val/plan_l1", "val/plan_l1_m", "val/plan_l2_m"}


def _scramble_global_rngs() -> None:
    random.seed(123)
    np.random.seed(123)  # noqa: NPY002
    torch.manual_seed(123)


@pytest.mark.parametrize("accum", [1, 2])
def test_resume_from_a_mid_epoch_checkpoint_repeats_the_uninterrupted_losses(
    make_cfg, tmp_path, accum
):
    # tiny train cache: 10 samples, batch 2 -> 5 micro-batches an epoch; step 7 is mid-epoch
    # (accum 1: epoch 1, step 2 of 5; accum 2: epoch 3, step 1 of 2); dropout 0.1 is on
    overrides = (
        "schedule.max_steps=16",
        "logging.checkpoint_every=7",
        "logging.keep_checkpoints=5",
        f"optimizer.grad_accum_steps={accum}",
        "logging.val_every=5",
    )
    full = train(make_cfg(*overrides, out="full"))
    assert [h.step for h in full.history] == list(range(1, 17))
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "full", cut)
    for later in ("step_00000014.pt", "step_00000016.pt"):
        (cut / "checkpoints" / later).unlink()
    (cut / "checkpoints" / "latest").write_text("step_00000007.pt\n")
    _scramble_global_rngs()
    resumed = train(make_cfg(*overrides, out="cut"), resume=True)
    assert [h.step for h in resumed.history] == list(range(8, 17))
    np.testing.assert_allclose(
        [h.loss for h in resumed.history], [h.loss for h in full.history[7:]], rtol=0, atol=1e-6
    )
    np.testing.assert_allclose(
        [h.lr for h in resumed.history], [h.lr for h in full.history[7:]], rtol=1e-12
    )
    assert resumed.val == pytest.approx(full.val, abs=1e-6)
    # the copied history ran to step 16: the resume drops its lines past step 7 (no step twice)
    rows = {
        name: [(r["kind"], r["step"]) for r in map(json.loads, lines.splitlines())]
        for name in ("full", "cut")
        for lines in [(tmp_path / name / "history.jsonl").read_text()]
    }
    assert rows["cut"] == rows["full"] and rows["full"]
    a, b = load_checkpoint(full.checkpoint), load_checkpoint(resumed.checkpoint)
    for name, value in a.model_state.items():
        torch.testing.assert_close(b.model_state[name], value, atol=1e-6, rtol=0)


def test_resume_may_extend_the_schedule(make_cfg):
    train(make_cfg("schedule.max_steps=10"))
    more = train(make_cfg("schedule.max_steps=14"), resume=True)
    assert more.step == 14 and [h.step for h in more.history] == [11, 12, 13, 14]


def test_resume_of_a_finished_run_returns_its_checkpoint(make_cfg):
    done = train(make_cfg())
    again = train(make_cfg(), resume=True)
    assert again.checkpoint == done.checkpoint and again.history == ()


def test_resume_with_another_model_config_names_the_key(make_cfg):
    train(make_cfg("schedule.max_steps=5"))
    with pytest.raises(
        CheckpointError,
        match=r"'model\.ego_mlp\.hidden_dims': checkpoint \[32, 32\], config \[16, 16\]",
    ):
        train(make_cfg("schedule.max_steps=10", "model.ego_mlp.hidden_dims=[16,16]"), resume=True)


def test_an_output_dir_with_checkpoints_needs_resume(make_cfg):
    train(make_cfg("schedule.max_steps=5"))
    with pytest.raises(FileExistsError, match="--resume"):
        train(make_cfg("schedule.max_steps=5"))


def test_resume_without_a_checkpoint_fails(make_cfg):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(make_cfg(), resume=True)


def test_max_epochs_counts_optimizer_steps_per_epoch(make_cfg):
    result = train(make_cfg("schedule.max_steps=null", "schedule.max_epochs=2"))
    assert result.step == 10  # 10 samples / batch 2 = 5 steps an epoch


def test_a_batch_larger_than_the_split_is_refused(make_cfg):
    with pytest.raises(ValueError, match="fewer than batch_size 16"):
        train(make_cfg("data.batch_size=16"))


def test_non_finite_steps_are_skipped_then_stop_the_run(make_cfg, monkeypatch):
    calls = {"n": 0}
    original = EgoMLP.loss

    def sometimes_nan(self, batch, outputs):
        calls["n"] += 1
        out = original(self, batch, outputs)
        if self.training and calls["n"] in (3, 4):
            return type(out)(total=out.total * float("nan"), terms=out.terms)
        return out

    monkeypatch.setattr(EgoMLP, "loss", sometimes_nan)
    result = train(make_cfg("logging.val_every=0"))
    assert [h.skipped for h in result.history][:5] == [False, False, True, True, False]
    assert result.nonfinite_steps == 2
    assert all(np.isfinite(h.loss) for h in result.history[4:])
    calls["n"] = 0
    with pytest.raises(TrainingDiverged, match="max_nonfinite_steps 1"):
        train(make_cfg("max_nonfinite_steps=1", out="stop"))


def test_outputs_config_history_tensorboard_and_pruned_checkpoints(make_cfg, tmp_path):
    cfg = make_cfg(
        "logging.tensorboard=true", "logging.checkpoint_every=4", "logging.keep_checkpoints=2"
    )
    result = train(cfg)
    out = tmp_path / "run"
    assert sorted(p.name for p in (out / "checkpoints").glob("*.pt")) == [
        "step_00000016.pt",
        "step_00000020.pt",
    ]
    assert (out / "checkpoints" / "latest").read_text().strip() == "step_00000020.pt"
    assert result.checkpoint == out / "checkpoints" / "step_00000020.pt"
    assert any((out / "tb").iterdir())
    rows = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    train_rows = [r for r in rows if r["kind"] == "train"]
    assert [r["step"] for r in train_rows] == [5, 10, 15, 20]
    assert {"loss/total", "loss/plan_l1", "lr/default", "train/grad_norm"} <= set(train_rows[0])
    assert [r["step"] for r in rows if r["kind"] == "val"] == [10, 20]
    from ppad_opt.config import load_config

    assert load_config(out / "config.yaml", TrainConfig) == cfg


def test_bf16_is_ignored_on_cpu(make_cfg):
    result = train(make_cfg("bf16=true", "schedule.max_steps=3"))
    assert result.step == 3 and all(np.isfinite(h.loss) for h in result.history)
