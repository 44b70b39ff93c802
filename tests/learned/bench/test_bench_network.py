"""`ppad bench model`'s network part on tiny sizes: consistent fields, meta-device sizes."""

from __future__ import annotations

import pytest
import torch

from learned.bench.network import (
    activation_estimate,
    bench_network,
    dispatched_ops,
    format_network_bench,
    network_record,
)
from learned.training.train_config import TrainConfig
from ppad_opt.config import load_config
from tests.learned.models.test_ppad_model import SMALL, TINY

SHAPES = ["data.data.image_size=[32,64]", "data.data.max_agents=4", "data.data.max_map_vectors=3"]


def _cfg(*extra: str) -> TrainConfig:
    return load_config(TINY, TrainConfig, [*SMALL, *SHAPES, *extra])


def test_bench_fields_are_consistent() -> None:
    small = _cfg()
    r = bench_network(small, small, "small", "small", repeats=1, train_steps=1)
    assert r.ratio == pytest.approx(r.forward_ms / r.one_shot_forward_ms)
    assert r.forward_ms > 0 and r.one_shot_forward_ms > 0 and r.train_samples_per_s > 0
    assert r.train_batch == small.data.batch_size
    assert r.planner_ms > 0 and r.one_shot_planner_ms > 0
    assert r.iterations == small.model.ppad.prediction_planning.num_iterations
    assert r.iteration_vs_one_shot == pytest.approx(
        r.planner_ms / r.iterations / r.one_shot_planner_ms
    )
    assert r.planner_ops > r.one_shot_planner_ops > 0  # N iterations dispatch more than one head
    table = format_network_bench(r)
    assert "ratio iterative / one-shot" in table and "one-shot heads" in table
    assert f"{r.planner_ops} iterative" in table
    assert r.small_flops.planner_gflop > r.small_flops.one_shot_planner_gflop > 0
    assert f"ratio {r.small_flops.ratio:.3f} at equal FLOP rates" in table
    planner_rate, one_shot_rate, _ = r.gflops_per_s
    assert planner_rate == pytest.approx(r.small_flops.planner_gflop / r.planner_ms * 1e3)
    assert one_shot_rate > 0
    record = network_record(r)
    assert record["small_flops"]["ratio"] == r.small_flops.ratio
    assert record["large_flops_current"]["ratio"] == r.large_flops_current.ratio
    assert r.small_flops_current.perception_gflop < r.small_flops.perception_gflop
    assert record["gflops_per_s"]["planner"] == planner_rate
    assert record["planner_ops"] == r.planner_ops


def test_dispatched_ops_counts_the_calls_made_from_python() -> None:
    """One op per call from Python: an add, then a sum; a linear counts once (its matrix
    product inside it does not); a view counts as an op too."""
    x = torch.ones(4, 3)
    w = torch.ones(2, 3)
    assert dispatched_ops(lambda: x + 1) == 1
    assert dispatched_ops(lambda: (x + 1).sum()) == 2
    assert dispatched_ops(lambda: torch.nn.functional.linear(x, w)) == 1
    assert dispatched_ops(lambda: x.view(12)) == 1


def test_meta_sizes_grow_with_the_bev_and_count_parameters_exactly() -> None:
    params, act = activation_estimate(_cfg())
    bigger_params, bigger_act = activation_estimate(
        _cfg("model.ppad.camera.bev.grid.bev_h=20", "model.ppad.camera.bev.grid.bev_w=12")
    )
    assert act > 0 and bigger_act > act
    # a 20 x 12 BEV adds (240 - 60) queries of C = 16 and 10 + 6 position rows of C / 2 = 8
    assert bigger_params - params == (240 - 60) * 16 + (10 + 6) * 8
