"""Faults around training runs (issue 13, cases 1, 4, 8, 9 and the output rule of `ppad train`):
corrupted checkpoints, non-finite validation, completion markers, train-on-val leakage, empty
schedules, existing and input-holding output folders. All on the tiny caches, a few steps."""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from learned.models.ego_mlp import EgoMLP
from learned.models.planner import CheckpointPlanner
from learned.training.checkpoint import CheckpointError, load_checkpoint
from learned.training.export import export_checkpoint
from learned.training.train import main
from learned.training.train_config import TrainConfig
from learned.training.trainer import TrainingDiverged, train
from ppad_opt.config import ConfigError, config_hash, load_config
from ppad_opt.data.converter import convert
from ppad_opt.outputs import OutputError
from tests.learned.conftest import TINY_CONFIG


def _flip_middle(path: Path, n: int = 100) -> None:
    """Invert `n` bytes in the middle of `path` (the corruption of issue 13, case 1)."""
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + n] = bytes(b ^ 0xFF for b in data[mid : mid + n])
    path.write_bytes(bytes(data))


def _interrupt_at_train_step(monkeypatch: pytest.MonkeyPatch, step: int) -> None:
    """Make the ego-MLP raise KeyboardInterrupt in its training loss of optimizer step `step`
    (grad_accum 1: one loss call per step), as Ctrl-C there would."""
    calls = {"n": 0}
    original = EgoMLP.loss

    def loss(self, batch, outputs):
        if self.training:
            calls["n"] += 1
            if calls["n"] == step:
                raise KeyboardInterrupt
        return original(self, batch, outputs)

    monkeypatch.setattr(EgoMLP, "loss", loss)


def _ckpt(run: Path, step: int) -> Path:
    return run / "checkpoints" / f"step_{step:08d}.pt"


# ---------------------------------------------------------------- case 1: corrupted checkpoints


def test_every_checkpoint_has_its_sha256_beside_it(make_cfg, tmp_path):
    train(make_cfg("schedule.max_steps=4", "logging.checkpoint_every=2"))
    for step in (2, 4):
        file = _ckpt(tmp_path / "run", step)
        side = file.with_name(file.name + ".sha256")
        assert side.read_text() == f"{hashlib.sha256(file.read_bytes()).hexdigest()}  {file.name}\n"


@pytest.mark.parametrize("reader", ["load_checkpoint", "planner", "export"])
def test_a_checkpoint_with_flipped_bytes_is_named_by_every_reader(make_cfg, tmp_path, reader):
    result = train(make_cfg("schedule.max_steps=4", "logging.checkpoint_every=2"))
    _flip_middle(result.checkpoint)
    read = {
        "load_checkpoint": lambda: load_checkpoint(tmp_path / "run"),
        "planner": lambda: CheckpointPlanner(tmp_path / "run"),
        "export": lambda: export_checkpoint(tmp_path / "run", tmp_path / "slim.pt", "by hand"),
    }[reader]
    with pytest.raises(CheckpointError, match=r"step_00000004\.pt: its sha256 .* is corrupted"):
        read()
    assert not (tmp_path / "slim.pt").exists()


def test_resume_skips_a_corrupted_newest_checkpoint_for_the_newest_intact_one(
    make_cfg, tmp_path, caplog
):
    # 10 steps, a checkpoint every 2, the newest 3 kept: 6, 8, 10; then step 10 is corrupted
    overrides = ("schedule.max_steps=10", "logging.checkpoint_every=2", "logging.val_every=2")
    full = train(make_cfg(*overrides, out="full"))
    shutil.copytree(tmp_path / "full", tmp_path / "cut")
    _flip_middle(_ckpt(tmp_path / "cut", 10))
    with caplog.at_level(logging.WARNING, logger="learned.training.checkpoint"):
        resumed = train(make_cfg(*overrides, out="cut"), resume=True)
    assert "step_00000010.pt: its sha256" in caplog.text and "corrupted" in caplog.text
    assert "resuming from step_00000008.pt (step 8)" in caplog.text
    assert [h.step for h in resumed.history] == [9, 10]  # not a run of skipped NaN steps
    np.testing.assert_allclose(
        [h.loss for h in resumed.history], [h.loss for h in full.history[8:]], rtol=0, atol=1e-6
    )
    assert all(np.isfinite(v) for v in resumed.val.values())
    assert resumed.val == pytest.approx(full.val, abs=1e-6)
    assert (tmp_path / "cut" / "checkpoints" / "latest").read_text().strip() == "step_00000010.pt"
    again = load_checkpoint(tmp_path / "cut")  # rewritten, and it passes its checksum again
    for name, value in load_checkpoint(full.checkpoint).model_state.items():
        torch.testing.assert_close(again.model_state[name], value, atol=1e-6, rtol=0)


def test_resume_without_any_intact_checkpoint_names_each_file(make_cfg, tmp_path):
    train(make_cfg("schedule.max_steps=4", "logging.checkpoint_every=2"))
    for step in (2, 4):
        _flip_middle(_ckpt(tmp_path / "run", step))
    with pytest.raises(CheckpointError, match=r"step_00000004\.pt.*step_00000002\.pt"):
        train(make_cfg("schedule.max_steps=6", "logging.checkpoint_every=2"), resume=True)


def test_a_non_finite_validation_never_becomes_latest_nor_prunes_the_good_one(
    make_cfg, tmp_path, monkeypatch
):
    import learned.training.trainer

    calls = {"n": 0}
    original = learned.training.trainer.evaluate

    def nan_from_the_second(*args, **kwargs):
        calls["n"] += 1
        out = original(*args, **kwargs)
        return {**out, "val/loss": float("nan")} if calls["n"] >= 2 else out

    monkeypatch.setattr(learned.training.trainer, "evaluate", nan_from_the_second)
    cfg = make_cfg("schedule.max_steps=6", "logging.checkpoint_every=2", "logging.val_every=2",
                   "logging.keep_checkpoints=1")  # fmt: skip
    with pytest.raises(TrainingDiverged, match=r"step_00000006\.pt.*val/loss=nan"):
        train(cfg)
    run = tmp_path / "run"
    assert (run / "checkpoints" / "latest").read_text().strip() == "step_00000002.pt"
    assert load_checkpoint(run).step == 2  # kept although keep_checkpoints is 1
    assert not (run / "DONE.json").exists()


def test_a_checkpoint_that_fails_its_checksum_as_written_touches_nothing(
    make_cfg, tmp_path, monkeypatch
):
    import learned.training.checkpoint
    from ppad_opt.atomic import atomic_write_bytes

    train(make_cfg("schedule.max_steps=2", "logging.checkpoint_every=2"))

    def bad_disk(path, data):  # the bytes that reach the disk differ from those written
        return atomic_write_bytes(path, data[:-1] + bytes([data[-1] ^ 1]))

    monkeypatch.setattr(learned.training.checkpoint, "atomic_write_bytes", bad_disk)
    cfg = make_cfg("schedule.max_steps=4", "logging.checkpoint_every=2",
                   "logging.keep_checkpoints=1")  # fmt: skip
    with pytest.raises(CheckpointError, match=r"step_00000004\.pt as written: its sha256"):
        train(cfg, resume=True)
    assert (tmp_path / "run" / "checkpoints" / "latest").read_text().strip() == "step_00000002.pt"
    assert load_checkpoint(tmp_path / "run").step == 2


# ----------------------------------------------------------- case 4: the completion marker


def test_only_a_finished_run_has_done_json_with_its_step_and_config(
    make_cfg, tmp_path, monkeypatch
):
    cfg = make_cfg("schedule.max_steps=6", "logging.checkpoint_every=2")
    run = tmp_path / "run"
    _interrupt_at_train_step(monkeypatch, 5)
    with pytest.raises(KeyboardInterrupt):
        train(cfg)
    monkeypatch.undo()
    assert (run / "checkpoints" / "latest").read_text().strip() == "step_00000004.pt"
    assert not (run / "DONE.json").exists()
    result = train(cfg, resume=True)
    done = json.loads((run / "DONE.json").read_text())
    assert done["key"]["config_hash"] == config_hash(cfg)
    assert done["info"]["step"] == 6 and done["info"]["checkpoint"] == "step_00000006.pt"
    assert done["info"]["sha256"] == hashlib.sha256(result.checkpoint.read_bytes()).hexdigest()

    from learned.training.run_done import finished_checkpoint

    assert finished_checkpoint(cfg) == result.checkpoint
    assert finished_checkpoint(make_cfg("schedule.max_steps=8")) is None  # another config
    train(make_cfg("schedule.max_steps=8", "logging.checkpoint_every=2"), resume=True)
    assert json.loads((run / "DONE.json").read_text())["info"]["step"] == 8


# ------------------------------------------------------- case 8: training on the val split


@pytest.fixture(scope="module")
def every_scene_cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache of both scenes of the tiny world (its val scene included)."""
    out = tmp_path_factory.mktemp("every_scene") / "all"
    convert(tiny_world, "v1.0-mini", out, progress=False)
    return out


@pytest.mark.parametrize("train_on", ["the val cache", "a copy of it", "every scene"])
def test_training_on_the_val_samples_is_refused_unless_allowed(
    make_cfg, tiny_caches, every_scene_cache, tmp_path, train_on
):
    val = tiny_caches[1]
    if train_on == "a copy of it":
        shutil.copytree(val, tmp_path / "val_copy")
    path = {"the val cache": val, "a copy of it": tmp_path / "val_copy",
            "every scene": every_scene_cache}[train_on]  # fmt: skip
    why = "share 10 of the 10 val samples" if train_on == "every scene" else "are the same data"
    with pytest.raises(ValueError, match=rf"data\.train_cache .* {why}.*allow_train_on_val=true"):
        train(make_cfg(f"data.train_cache={path}", "schedule.max_steps=1"))
    assert not (tmp_path / "run").exists()
    allowed = train(make_cfg(f"data.train_cache={path}", "schedule.max_steps=1",
                             "data.allow_train_on_val=true"))  # fmt: skip
    assert allowed.step == 1


# --------------------------------------------------------------- case 9: an empty schedule


@pytest.mark.parametrize(
    ("overrides", "field"),
    [(["schedule.max_steps=0"], "max_steps"),
     (["schedule.max_steps=null", "schedule.max_epochs=0"], "max_epochs")],
)  # fmt: skip
def test_a_schedule_of_zero_steps_or_epochs_is_refused(
    tiny_caches, tmp_path, caplog, overrides, field
):
    train_cache, val_cache = tiny_caches
    argv = ["--config", str(TINY_CONFIG), f"data.train_cache={train_cache}",
            f"data.val_cache={val_cache}", f"output_dir={tmp_path / 'run'}",
            *overrides]  # fmt: skip
    with caplog.at_level(logging.ERROR):
        assert main(argv) == 2
    assert f"{field} must be >= 1 or null, got 0" in caplog.text
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match=rf"schedule.*{field} must be >= 1"):
        load_config(TINY_CONFIG, TrainConfig, overrides)


# ------------------------------------------------------------- the output rule of `ppad train`


@pytest.mark.parametrize("content", ["nothing", "a note"])
def test_an_existing_output_dir_needs_resume_or_overwrite(make_cfg, tmp_path, content):
    run = tmp_path / "run"
    run.mkdir()
    if content == "a note":
        (run / "notes.txt").write_text("keep me\n")
    with pytest.raises(OutputError, match=r"output_dir .*run already exists: pass --resume .*"
                                          r"or\s+--overwrite"):  # fmt: skip
        train(make_cfg("schedule.max_steps=1"))
    assert sorted(p.name for p in run.iterdir()) == ([] if content == "nothing" else ["notes.txt"])


def test_overwrite_keeps_the_old_run_until_the_new_one_has_a_verified_checkpoint(
    make_cfg, tmp_path, monkeypatch
):
    run = tmp_path / "run"
    train(make_cfg("schedule.max_steps=4"))
    _interrupt_at_train_step(monkeypatch, 1)  # before the new run's first checkpoint
    with pytest.raises(KeyboardInterrupt):
        train(make_cfg("schedule.max_steps=2", "seed=1"), overwrite=True)
    monkeypatch.undo()
    (aside,) = tmp_path.glob(".run.replaced-*")
    assert load_checkpoint(aside).step == 4  # the old run, whole
    result = train(make_cfg("schedule.max_steps=2", "seed=1"), overwrite=True)
    assert result.step == 2 and load_checkpoint(run).config.seed == 1
    assert sorted(p.name for p in (run / "checkpoints").glob("*.pt")) == ["step_00000002.pt"]
    assert (run / "DONE.json").is_file()
    assert list(tmp_path.glob(".run.replaced-*")) == [aside]  # only the interrupted one's
    with pytest.raises(OutputError, match="pass one of them"):
        train(make_cfg("schedule.max_steps=2"), resume=True, overwrite=True)


def test_the_cli_flag_overwrite_replaces_a_run(tiny_caches, tmp_path):
    train_cache, val_cache = tiny_caches
    argv = ["--config", str(TINY_CONFIG), f"data.train_cache={train_cache}",
            f"data.val_cache={val_cache}", f"output_dir={tmp_path / 'run'}",
            "schedule.max_steps=2"]  # fmt: skip
    assert main(argv) == 0
    assert main(argv) == 2
    assert main([*argv, "--overwrite", "schedule.max_steps=3"]) == 0
    assert load_checkpoint(tmp_path / "run").step == 3


@pytest.mark.parametrize(
    ("where", "name"),
    [("train cache", "data.train_cache"), ("folder of the val cache", "data.val_cache"),
     ("init_from run", "init_from")],
)  # fmt: skip
def test_output_dir_may_not_be_or_hold_an_input(make_cfg, tiny_caches, tmp_path, where, name):
    train_cache, val_cache = tmp_path / "train", tmp_path / "val_folder" / "val"
    shutil.copytree(tiny_caches[0], train_cache)
    shutil.copytree(tiny_caches[1], val_cache)
    first = train(make_cfg("schedule.max_steps=2", out="first"))
    out = {"train cache": train_cache, "folder of the val cache": val_cache.parent,
           "init_from run": tmp_path / "first"}[where]  # fmt: skip
    cfg = make_cfg("schedule.max_steps=2", f"data.train_cache={train_cache}",
                   f"data.val_cache={val_cache}", f"init_from={tmp_path / 'first'}",
                   f"output_dir={out}")  # fmt: skip
    for overwrite in (False, True):
        with pytest.raises(OutputError, match=rf"output_dir .* (is also|holds) the input {name}"):
            train(cfg, overwrite=overwrite)
    for kept in (train_cache / "manifest.json", val_cache / "manifest.json", first.checkpoint):
        assert kept.is_file()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        {"train cache": ["index.npz", "manifest.json", "scenes"], "folder of the val cache":
         ["val"], "init_from run": ["DONE.json", "checkpoints", "config.yaml", "history.jsonl"]
         }[where]
    )  # fmt: skip
    assert not list(tmp_path.rglob(".*.replaced-*"))
