"""`ppad export`: a slim checkpoint plans exactly as the run it came from and says how the run
was trained."""

from __future__ import annotations

import sys

import pytest
import torch

from learned.models.planner import CheckpointPlanner
from learned.training.checkpoint import load_checkpoint
from learned.training.export import export_checkpoint
from learned.training.trainer import train
from ppad_opt.cli import main
from ppad_opt.data.batch import collate


def test_exported_checkpoint_plans_like_the_run_and_records_its_command(
    make_cfg, tiny_caches, tmp_path, monkeypatch
) -> None:
    monkeypatch.setattr(sys, "argv", ["/somewhere/bin/ppad", "train", "--config", "x.yaml"])
    run = train(make_cfg("schedule.max_steps=3", "logging.progress=false"))
    slim = export_checkpoint(run.output_dir, tmp_path / "slim.pt")
    full, small = load_checkpoint(run.checkpoint), load_checkpoint(slim)
    assert small.provenance["command"] == "ppad train --config x.yaml"
    assert small.provenance["source"] == f"{run.checkpoint.name} (step 3)"
    assert not small.optimizer_state and not small.scheduler_state and not small.rng
    assert small.config == full.config and small.normalisation == full.normalisation
    assert slim.stat().st_size < run.checkpoint.stat().st_size
    _, val = tiny_caches
    a, b = CheckpointPlanner(run.checkpoint), CheckpointPlanner(slim)
    ds = a.dataset(val)
    batch = collate([ds[i] for i in range(4)])
    torch.testing.assert_close(a.plan(batch), b.plan(batch), rtol=0, atol=0)


def test_export_names_a_missing_command_and_a_missing_checkpoint(make_cfg, tmp_path, capsys):
    run = train(make_cfg("schedule.max_steps=1", "logging.progress=false"))
    payload = torch.load(run.checkpoint, weights_only=True)
    payload.pop("provenance")
    old = tmp_path / "old.pt"
    torch.save(payload, old)
    with pytest.raises(ValueError, match="records no command line"):
        export_checkpoint(old, tmp_path / "slim.pt")
    assert export_checkpoint(old, tmp_path / "slim.pt", command="by hand").is_file()
    assert main(["export", "--checkpoint", str(tmp_path / "none"), "--out", "x.pt"]) == 2
    assert "no checkpoint at" in capsys.readouterr().err
