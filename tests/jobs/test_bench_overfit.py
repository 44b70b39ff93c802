"""`ppad bench overfit` end to end at a toy budget: the one-scene world, the curve, the files,
the stop on reaching the targets, and the CLI's flag order."""

from __future__ import annotations

import csv
import json

import pytest

import ppad_opt.jobs.bench_overfit as overfit
from ppad_opt.cli import main
from tests.learned.models.test_ppad_model import SMALL

TOY = (*SMALL, "data.data.image_size=[32,64]", "data.data.max_agents=8",
       "data.data.max_map_vectors=6", "cpu_threads=1")  # fmt: skip


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The benchmark's one-scene world and cache, built once for this module."""
    out = tmp_path_factory.mktemp("overfit")
    overfit._world(out / "overfit", progress=False)
    return out


def test_a_toy_budget_writes_the_curve_and_says_the_targets_were_not_met(world):
    summary = overfit.bench_overfit(world, minutes=1e-4, eval_every=1, overrides=TOY,
                                    progress=False)  # fmt: skip
    assert summary["frames"] == 40  # one 20 s scene at 2 Hz
    assert not summary["reached"] and summary["reached_at"] is None
    (point,) = summary["curve"]
    assert point["step"] == 1 and point["train_s"] > 0
    assert 0.0 <= point["detection_map"] <= 1.0 and 0.0 <= point["map_map"] <= 1.0
    assert 0.0 <= point["detection_map_seen"] <= 1.0
    saved = json.loads((world / "bench_overfit.json").read_text())
    assert saved["curve"][0]["step"] == 1 and "data.allow_train_on_val=true" in saved["overrides"]
    with (world / "bench_overfit_curve.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["step"] for r in rows] == ["1"]
    assert (world / "bench_overfit_curve.png").stat().st_size > 1000
    assert "NOT met" in overfit.format_overfit(summary)


def test_training_stops_at_the_first_point_that_meets_the_targets(world, monkeypatch):
    monkeypatch.setattr(overfit, "TARGETS", {"detection_map_seen": 0.0, "map_map": 0.0})
    summary = overfit.bench_overfit(world, minutes=10.0, eval_every=1, overrides=TOY,
                                    progress=False)  # fmt: skip
    assert summary["reached"] and len(summary["curve"]) == 1
    assert summary["reached_at"]["step"] == 1
    assert "met at step 1" in overfit.format_overfit(summary)


def test_overrides_after_the_flags_reach_the_config_and_other_benches_refuse_them(tmp_path, capsys):
    assert main(["bench", "model", "--out", str(tmp_path), "lr=1"]) == 2
    assert "overrides are for `ppad bench overfit`" in capsys.readouterr().err
    assert main(["bench", "overfit", "--out", str(tmp_path), "--minutes", "0"]) == 2
    assert "--minutes must be > 0" in capsys.readouterr().err
