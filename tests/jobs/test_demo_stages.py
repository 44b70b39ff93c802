"""The resumable stages of `ppad demo` (issue 13, case 4) on the tiny world and a few steps: a
stage is reused only when its completion marker records the inputs of the rerun, and an
interrupted stage is redone, never reused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import ppad_opt.jobs.demo as demo
from learned.models.ego_mlp import EgoMLP
from learned.training.checkpoint import load_checkpoint
from learned.training.train_config import TrainConfig
from ppad_opt.config import load_config
from ppad_opt.data.cache import open_cache
from ppad_opt.plans.format import dataset_fingerprint
from ppad_opt.world.presets import TINY
from tests.planners.tiny_cache import convert_tiny_world

REPO = Path(__file__).resolve().parents[2]


class Counter:
    """Wraps a function and counts its calls."""

    def __init__(self, fn):
        self.fn, self.calls = fn, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.fn(*args, **kwargs)


def test_the_world_is_generated_again_when_its_marker_is_missing_or_differs(tmp_path, monkeypatch):
    dataroot = tmp_path / "world"
    generate = Counter(demo.generate_world)
    monkeypatch.setattr(demo, "generate_world", generate)
    assert demo.world_stage(dataroot, TINY, 0, progress=False)
    assert not demo.world_stage(dataroot, TINY, 0, progress=False)
    assert generate.calls == 1
    marker = tmp_path / "world.done.json"
    assert json.loads(marker.read_text())["key"] == demo.world_key(TINY, 0)
    marker.unlink()  # a generation interrupted after the dataroot was swapped in
    assert demo.world_stage(dataroot, TINY, 0, progress=False) and generate.calls == 2
    assert marker.is_file()

    def refuse(*args, **kwargs):
        raise RuntimeError("generate called")

    monkeypatch.setattr(demo, "generate_world", refuse)
    with pytest.raises(RuntimeError, match="generate called"):  # another seed: a new world
        demo.world_stage(dataroot, TINY, 1, progress=False)
    assert not marker.exists()  # cleared before the stage starts


def test_a_cache_is_converted_again_unless_its_marker_and_digest_match(
    tiny_world, tmp_path, monkeypatch
):
    convert = Counter(demo.convert)
    monkeypatch.setattr(demo, "convert", convert)
    world, out = demo.world_key(TINY, 0), tmp_path / "val"

    def stage(world_key=world):
        return demo.cache_stage(tiny_world, world_key, TINY.version, "mini_val", out,
                                progress=False)  # fmt: skip

    digest = dataset_fingerprint(stage().manifest).digest
    assert stage() is not None and convert.calls == 1
    (tmp_path / "val.done.json").unlink()  # converted, but the marker was never written
    stage()
    assert convert.calls == 2
    stage(demo.world_key(TINY, 1))  # made from another world
    assert convert.calls == 3
    index = out / "index.npz"  # a cache whose files no longer match its manifest
    data = index.read_bytes()
    index.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))
    assert dataset_fingerprint(stage(demo.world_key(TINY, 1)).manifest).digest == digest
    assert convert.calls == 4
    open_cache(out)  # verified again


@pytest.fixture(scope="module")
def caches(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("stage_caches")
    convert_tiny_world(tiny_world, base / "train", "mini_train")
    convert_tiny_world(tiny_world, base / "val", "mini_val")
    return base / "train", base / "val"


def _ego_mlp_cfg(train: Path, val: Path, out: Path) -> TrainConfig:
    """configs/train/ego_mlp_tiny.yaml, 6 steps with a checkpoint every 2."""
    return load_config(REPO / "configs/train/ego_mlp_tiny.yaml", TrainConfig, [
        f"data.train_cache={train}", f"data.val_cache={val}", f"output_dir={out}",
        "schedule.max_steps=6", "logging.checkpoint_every=2",
    ])  # fmt: skip


def test_an_interrupted_ego_mlp_run_is_trained_to_the_end_not_reused(
    caches, tmp_path, monkeypatch, capsys
):
    cfg = _ego_mlp_cfg(*caches, tmp_path / "ego_mlp")
    calls = {"n": 0}
    original = EgoMLP.loss

    def ctrl_c_at_step_5(self, batch, outputs):
        calls["n"] += int(self.training)
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return original(self, batch, outputs)

    monkeypatch.setattr(EgoMLP, "loss", ctrl_c_at_step_5)
    with pytest.raises(KeyboardInterrupt):
        demo.ego_mlp_stage(cfg)
    monkeypatch.undo()
    assert load_checkpoint(tmp_path / "ego_mlp").step == 4  # `latest` exists: not enough
    final = demo.ego_mlp_stage(cfg)
    assert load_checkpoint(final).step == 6 and final.name == "step_00000006.pt"
    assert "ego-mlp: trained 6 steps" in capsys.readouterr().out

    import learned.training.trainer

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(learned.training.trainer, "train", no_training)
    assert demo.ego_mlp_stage(cfg) == final
    assert "is up to date (step_00000006.pt)" in capsys.readouterr().out


def test_a_finished_ego_mlp_run_is_trained_again_when_its_caches_change(caches, tmp_path, capsys):
    train, val = tmp_path / "train", tmp_path / "val"
    shutil.copytree(caches[0], train)
    shutil.copytree(caches[1], val)
    cfg = _ego_mlp_cfg(train, val, tmp_path / "ego_mlp")
    first = demo.ego_mlp_stage(cfg)
    before = load_checkpoint(first).model_state["head.bias"].clone()
    shutil.rmtree(train)
    shutil.rmtree(val)
    shutil.copytree(caches[1], train)  # the same paths (so the same config), other content
    shutil.copytree(caches[0], val)
    capsys.readouterr()
    again = demo.ego_mlp_stage(cfg)
    assert "ego-mlp: trained 6 steps" in capsys.readouterr().out
    assert not load_checkpoint(again).model_state["head.bias"].equal(before)
    assert demo.ego_mlp_stage(cfg, overwrite=True) == again  # overwrite: trained once more
    assert "trained 6 steps" in capsys.readouterr().out


def test_a_closed_loop_run_is_reused_only_for_the_same_job_and_checkpoint_bytes(
    tmp_path, monkeypatch
):
    """The demo's closed-loop stage (`_drive`): a second call with the same job reads the
    folder back; another seed, `overwrite`, other checkpoint bytes or other code drive again."""
    from dataclasses import replace

    from ppad_opt.closedloop.config import ClosedLoopConfig
    from ppad_opt.closedloop.job import ClosedLoopJob
    from ppad_opt.jobs import demo_closedloop as stage

    job = ClosedLoopJob("tiny", planner="constant-velocity", cfg=ClosedLoopConfig(duration_s=2.0))
    drives = Counter(stage.run_job)
    monkeypatch.setattr(stage, "run_job", drives)
    first = stage._drive(job, tmp_path / "cv", 1, overwrite=False)
    assert stage._drive(job, tmp_path / "cv", 1, overwrite=False) == first
    assert drives.calls == 1
    stage._drive(replace(job, seed=1), tmp_path / "cv", 1, overwrite=False)
    assert drives.calls == 2
    stage._drive(replace(job, seed=1), tmp_path / "cv", 1, overwrite=True)
    assert drives.calls == 3
    ck = tmp_path / "a.pt"
    ck.write_bytes(b"one")
    with_ck = replace(job, planner=None, checkpoint=str(ck))
    key = stage.job_key(with_ck)
    ck.write_bytes(b"two")
    assert stage.job_key(with_ck) != key and stage.job_key(job) != key
    assert key["code"] == stage.code_digest() and len(key["code"]) == 64
    monkeypatch.setattr(stage, "code_digest", lambda: "other code")
    stage._drive(replace(job, seed=1), tmp_path / "cv", 1, overwrite=False)
    assert drives.calls == 4
