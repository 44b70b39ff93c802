"""A 2-process torchrun (gloo, CPU) run trains, and its checkpoint loads in one process."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from learned.models.planner import CheckpointPlanner
from learned.training.checkpoint import load_checkpoint
from learned.training.distributed import DistContext, ShardSampler
from learned.training.validation import evaluate
from ppad_opt.data.batch import collate
from tests.learned.conftest import REPO, TINY_CONFIG


def _torchrun(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "learned.training.train", "--config", str(TINY_CONFIG), *args]  # fmt: skip
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_two_process_run_trains_and_its_checkpoint_loads_in_one_process(tiny_caches, tmp_path):
    train_cache, val_cache = tiny_caches
    out = tmp_path / "ddp"
    common = [f"data.train_cache={train_cache}", f"data.val_cache={val_cache}", f"output_dir={out}"]
    run = _torchrun(*common, "schedule.max_steps=10")
    assert run.returncode == 0, run.stdout + run.stderr
    resumed = _torchrun(*common, "schedule.max_steps=14", "--resume")  # per-rank RNG restored
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr

    ck = load_checkpoint(out)
    assert ck.step == 14 and ck.world_size == 2 and len(ck.rng) == 2
    # 10 samples over 2 ranks, batch 2: 2 steps an epoch (1 sample per rank left over)
    assert (ck.epoch, ck.step_in_epoch) == (7, 0)
    planner = CheckpointPlanner(out)
    ds = planner.dataset(val_cache)
    plans = planner.plan(collate([ds[i] for i in range(3)]))
    assert plans.shape == (3, 3, 6, 2) and torch.isfinite(plans).all()

    # the 2-process validation stored in the checkpoint equals a 1-process one
    loader = torch.utils.data.DataLoader(
        ds, batch_size=2, sampler=ShardSampler(len(ds), 1, 0), collate_fn=collate
    )
    one = evaluate(planner.model, loader, torch.device("cpu"), DistContext())
    for key in ("val/plan_l1_m", "val/plan_l2_m", "val/samples"):
        assert one[key] == pytest.approx(ck.metrics[key], abs=1e-6), key
    rows = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert [(r["kind"], r["step"]) for r in rows] == [
        ("train", 5), ("train", 10), ("val", 10), ("train", 14), ("val", 14)
    ]  # fmt: skip
