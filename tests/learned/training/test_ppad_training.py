"""PPAD through the trainer on the tiny world: exact resume, a 2-process torchrun run whose
checkpoint plans in one process, and the bad inputs the issue names."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learned.models.build import build_model
from learned.models.planner import CheckpointPlanner
from learned.training.checkpoint import CheckpointError, load_checkpoint, load_model_state
from learned.training.train_config import TrainConfig
from learned.training.trainer import train
from ppad_opt.config import load_config
from ppad_opt.data.batch import collate
from tests.learned.conftest import REPO
from tests.learned.models.test_ppad_model import ORACLE, SMALL, TINY

CAMERA_DATA = [
    "data.data.image_size=[32,64]",
    "data.data.max_agents=8",
    "data.data.max_map_vectors=6",
    "data.batch_size=2",
]
RUN = ["logging.progress=false", "logging.tensorboard=false", "cpu_threads=1", "device=cpu"]


def _cfg(base: Path, caches: tuple[Path, Path], out: Path, *extra: str) -> TrainConfig:
    train_cache, val_cache = caches
    paths = [f"data.train_cache={train_cache}", f"data.val_cache={val_cache}", f"output_dir={out}"]
    return load_config(base, TrainConfig, [*SMALL, *CAMERA_DATA, *RUN, *paths, *extra])


def test_camera_ppad_resumes_with_the_uninterrupted_losses(tiny_caches, tmp_path) -> None:
    """Dropout and the noisy branch draw random numbers: the checkpoint's RNG states make the
    resumed steps repeat the uninterrupted ones."""
    steps = ["schedule.max_steps=6", "schedule.warmup_steps=2", "logging.checkpoint_every=3",
             "logging.val_every=0", "logging.log_every=1"]  # fmt: skip
    full = train(_cfg(TINY, tiny_caches, tmp_path / "full", *steps))
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "full", cut)
    (cut / "checkpoints" / "step_00000006.pt").unlink()
    (cut / "checkpoints" / "latest").write_text("step_00000003.pt\n")
    torch.manual_seed(123)
    resumed = train(_cfg(TINY, tiny_caches, cut, *steps), resume=True)
    assert [h.step for h in resumed.history] == [4, 5, 6]
    np.testing.assert_allclose(
        [h.loss for h in resumed.history], [h.loss for h in full.history[3:]], rtol=0, atol=1e-5
    )


@pytest.mark.slow
def test_two_process_oracle_run_trains_and_plans_in_one_process(tiny_caches, tmp_path) -> None:
    out = tmp_path / "ddp"
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    train_cache, val_cache = tiny_caches
    args = [*SMALL, "data.batch_size=2", *RUN, f"data.train_cache={train_cache}",
            f"data.val_cache={val_cache}", f"output_dir={out}", "schedule.max_steps=4",
            "logging.checkpoint_every=0", "logging.val_every=0"]  # fmt: skip
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "learned.training.train", "--config", str(ORACLE), *args]  # fmt: skip
    run = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    ck = load_checkpoint(out)
    assert ck.step == 4 and ck.world_size == 2
    rows = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["loss/total"]) for r in rows if r["kind"] == "train")
    planner = CheckpointPlanner(out)
    ds = planner.dataset(val_cache)
    plans = planner.plan(collate([ds[i] for i in range(3)]))
    assert plans.shape == (3, 3, 6, 2) and torch.isfinite(plans).all()


def test_camera_training_on_a_cache_without_images_names_the_missing_file(
    tiny_caches, tmp_path
) -> None:
    train_cache, val_cache = tiny_caches
    bare = tmp_path / "cache_without_images"
    shutil.copytree(train_cache, bare)
    manifest = json.loads((bare / "manifest.json").read_text())
    manifest["dataroot"] = str(tmp_path / "empty_dataroot")
    (bare / "manifest.json").write_text(json.dumps(manifest))
    cfg = _cfg(TINY, (bare, val_cache), tmp_path / "run", "schedule.max_steps=1")
    with pytest.raises(FileNotFoundError, match="camera images are missing"):
        train(cfg)


def test_camera_model_on_oracle_data_is_refused(tiny_caches, tmp_path) -> None:
    cfg = _cfg(TINY, tiny_caches, tmp_path / "run", "data.data.perception=oracle",
               "data.data.load_images=false", "schedule.max_steps=1")  # fmt: skip
    with pytest.raises(ValueError, match="needs camera images"):
        train(cfg)


def test_a_checkpoint_of_another_config_names_the_parameter_and_shapes() -> None:
    small = load_config(TINY, TrainConfig, SMALL)
    wider = load_config(
        TINY,
        TrainConfig,
        [*SMALL, "model.ppad.prediction_planning.num_agent_modes=3"],
    )
    state = build_model(small.model).state_dict()
    with pytest.raises(CheckpointError, match=r"mode.*\(6, 16\).*\(3, 16\)"):
        load_model_state(build_model(wider.model), state, "checkpoint small.pt")
