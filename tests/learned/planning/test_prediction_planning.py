"""The iterative prediction-planning module (paper §3.2-3.4) and the one-shot VAD-like head:
shapes, gradients, interaction switches, the noisy-trajectory override, the iteration
structure (causality) and config / input validation."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from learned.perception.bev_grid import BEVGridConfig, xy_to_normalised
from learned.planning import planning_process
from learned.planning.key_object_attention import KeyObjectAttention
from learned.planning.one_shot_planner import OneShotPlanner
from learned.planning.planning_process import PlanningLayer
from learned.planning.prediction_planning import (
    InteractionConfig,
    PredictionPlanning,
    PredictionPlanningConfig,
    PredictionPlanningOutput,
)
from learned.planning.scene_tokens import SceneTokens

C, HEADS, A, M, P, K, T = 16, 2, 5, 4, 3, 6, 6
GRID = BEVGridConfig(bev_h=10, bev_w=6)


def small_cfg(**kw) -> PredictionPlanningConfig:
    base = {"embed_dims": C, "num_heads": HEADS, "num_agent_modes": K, "dropout": 0.0}
    return PredictionPlanningConfig(**{**base, **kw})


def make_tokens(b: int, seed: int = 0, with_status: bool = False, **overrides) -> SceneTokens:
    gen = torch.Generator().manual_seed(seed)
    agent_valid = torch.rand(b, A, generator=gen) > 0.3
    agent_valid[:, 0] = True
    map_valid = torch.rand(b, M, generator=gen) > 0.3
    map_valid[:, 0] = True
    fields = {
        "agent_queries": torch.randn(b, A, C, generator=gen),
        "agent_xy": torch.rand(b, A, 2, generator=gen) * torch.tensor([24.0, 50.0]) - 12,
        "agent_valid": agent_valid,
        "map_queries": torch.randn(b, M, C, generator=gen),
        "map_points": torch.rand(b, M, P, 2, generator=gen) * torch.tensor([28.0, 56.0]) - 14,
        "map_valid": map_valid,
        "bev": torch.randn(b, GRID.num_cells, C, generator=gen),
        "grid": GRID,
        "ego_status": torch.randn(b, 9, generator=gen) if with_status else None,
    }
    return SceneTokens(**{**fields, **overrides})


def build(kind: str, cfg: PredictionPlanningConfig, seed: int = 0):
    torch.manual_seed(seed)
    return (OneShotPlanner if kind == "one_shot" else PredictionPlanning)(cfg)


def differentiable_outputs(out: PredictionPlanningOutput) -> list[torch.Tensor]:
    return [
        out.agent_offsets,
        out.agent_trajectories,
        out.agent_mode_logits,
        out.ego_offsets,
        out.ego_plans,
    ]


CASES = [("iterative", 6), ("iterative", 3), ("iterative", 2), ("one_shot", 6)]


@pytest.mark.parametrize("b", [1, 3])
@pytest.mark.parametrize(("kind", "iterations"), CASES)
def test_shapes_and_every_parameter_gets_a_finite_gradient(kind, iterations, b):
    cfg = small_cfg(num_iterations=iterations, ego_status_in_planner=b == 3, dropout=0.1)
    model = build(kind, cfg).train()
    tokens = make_tokens(b, with_status=b == 3)
    read = ("agent_queries", "map_queries") + (() if kind == "one_shot" else ("bev",))
    for name in read:
        getattr(tokens, name).requires_grad_(True)
    out = model(tokens)
    assert out.agent_offsets.shape == out.agent_trajectories.shape == (b, A, K, T, 2)
    assert out.agent_mode_logits.shape == (b, A, K)
    assert out.ego_offsets.shape == out.ego_plans.shape == out.ego_start_xy.shape == (b, 3, T, 2)
    assert not out.ego_start_xy.requires_grad
    torch.stack([x.sum() for x in differentiable_outputs(out)]).sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, f"{name} gets no gradient"
        assert torch.isfinite(p.grad).all(), f"{name} has a non-finite gradient"
    for name in read:
        assert getattr(tokens, name).grad is not None
    assert tokens.agent_xy.grad is None


@pytest.mark.parametrize(("kind", "iterations"), CASES)
def test_outputs_are_cumulated_offsets(kind, iterations):
    model = build(kind, small_cfg(num_iterations=iterations)).eval()
    tokens = make_tokens(2)
    with torch.no_grad():
        out = model(tokens)
    want = tokens.agent_xy[:, :, None, None] + out.agent_offsets.cumsum(3)
    assert torch.allclose(out.agent_trajectories, want, atol=1e-5)
    assert torch.allclose(out.ego_plans, out.ego_offsets.cumsum(2), atol=1e-5)
    assert torch.allclose(out.ego_plans, out.ego_start_xy + out.ego_offsets, atol=1e-5)
    assert (out.ego_start_xy[:, :, 0] == 0).all()


@pytest.mark.parametrize(
    ("kind", "switch"),
    [  # the one-shot head reads no BEV (documented), so it has no BEV switch
        ("iterative", "agent_agent"),
        ("iterative", "ego_agent"),
        ("iterative", "map"),
        ("iterative", "bev"),
        ("one_shot", "ego_agent"),
        ("one_shot", "map"),
    ],
)
def test_each_interaction_switch_runs_and_changes_the_output(kind, switch):
    full = build(kind, small_cfg()).eval()
    inter = dataclasses.replace(InteractionConfig(), **{switch: False})
    off = build(kind, small_cfg(interactions=inter), seed=1).eval()
    result = off.load_state_dict(full.state_dict(), strict=False)
    assert not result.missing_keys  # the switched-off model is the full one minus a step
    assert result.unexpected_keys
    tokens = make_tokens(2)
    with torch.no_grad():
        a, b = full(tokens), off(tokens)
    for x in differentiable_outputs(b):
        assert torch.isfinite(x).all()
    assert not torch.allclose(a.ego_offsets, b.ego_offsets)
    if kind == "one_shot" and switch == "ego_agent":  # VAD's agents never read the ego
        assert torch.allclose(a.agent_offsets, b.agent_offsets)
    else:
        assert not torch.allclose(a.agent_offsets, b.agent_offsets)


def test_key_object_switch_selects_the_ranges():
    for kind in ("iterative", "one_shot"):
        on = build(kind, small_cfg())
        off = build(kind, small_cfg(key_object_attention=False))
        ranges_on = {m.ranges_m for m in on.modules() if isinstance(m, KeyObjectAttention)}
        ranges_off = {m.ranges_m for m in off.modules() if isinstance(m, KeyObjectAttention)}
        assert (math.inf, 15.0, 7.5) in ranges_on
        assert ranges_off == {(math.inf,)}
        with torch.no_grad():
            assert torch.isfinite(off.eval()(make_tokens(2)).ego_plans).all()


def _capture_bev_reference_points(model: PredictionPlanning, monkeypatch) -> list[torch.Tensor]:
    """The reference points each Planning process's BEV attention is called with (it runs
    through `deform_attn_project_after`, not the module's forward)."""
    seen: list[torch.Tensor] = []
    attentions = []
    for layer in model.planning:
        assert isinstance(layer, PlanningLayer) and layer.bev_attn is not None
        attentions.append(layer.bev_attn)
    real = planning_process.deform_attn_project_after

    def recording(attn, query, value, reference_points, *args, **kwargs):
        assert any(attn is a for a in attentions)
        seen.append(reference_points.clone())
        return real(attn, query, value, reference_points, *args, **kwargs)

    monkeypatch.setattr(planning_process, "deform_attn_project_after", recording)
    return seen


@pytest.mark.parametrize("iterations", [6, 3])
def test_ego_start_override_sets_the_ego_reference_points(iterations, monkeypatch):
    model = build("iterative", small_cfg(num_iterations=iterations)).eval()
    seen = _capture_bev_reference_points(model, monkeypatch)
    tokens = make_tokens(2)
    override = torch.randn(2, T, 2) * 3 + torch.tensor([0.0, 5.0])
    with torch.no_grad():
        own = model(tokens)
        noisy = model(tokens, ego_start_override=override)
    s = T // iterations
    own_refs, noisy_refs = seen[:iterations], seen[iterations:]
    assert torch.allclose(noisy.ego_start_xy[:, :, 0], torch.zeros(2, 3, 2))
    for t in range(1, T):
        assert torch.allclose(noisy.ego_start_xy[:, :, t], override[:, None, t - 1].expand(2, 3, 2))
    for i in range(iterations):
        want_noisy = xy_to_normalised(noisy.ego_start_xy[:, :, i * s], GRID)
        assert torch.allclose(noisy_refs[i], want_noisy)
        assert torch.allclose(own_refs[i], xy_to_normalised(own.ego_start_xy[:, :, i * s], GRID))
    assert torch.allclose(noisy_refs[0], own_refs[0])  # both start at the origin
    assert torch.allclose(noisy.ego_offsets[:, :, :s], own.ego_offsets[:, :, :s])
    assert not torch.allclose(noisy.ego_offsets[:, :, s:], own.ego_offsets[:, :, s:])
    assert torch.allclose(noisy.ego_plans, noisy.ego_offsets.cumsum(2))


def test_override_is_validated_and_rejected_by_the_one_shot_head():
    tokens = make_tokens(2)
    with pytest.raises(ValueError, match="ego_start_override"):
        build("iterative", small_cfg())(tokens, ego_start_override=torch.zeros(2, T - 1, 2))
    one_shot = build("one_shot", small_cfg())
    assert not one_shot.supports_ego_start_override
    with pytest.raises(ValueError, match="ego_start_override"):
        one_shot(tokens, ego_start_override=torch.zeros(2, T, 2))


def _perturb(modules) -> None:
    gen = torch.Generator().manual_seed(99)
    with torch.no_grad():
        for module in modules:
            for p in module.parameters():
                p.add_(torch.randn(p.shape, generator=gen))


@pytest.mark.parametrize("iterations", [6, 3])
def test_iteration_structure_is_causal(iterations):
    """Offsets of iteration 0 do not depend on the weights of later iterations; the ego's
    first offsets do depend on the same iteration's Prediction process (the ego reads the
    agents it has just moved)."""
    s = T // iterations
    tokens = make_tokens(2)
    model = build("iterative", small_cfg(num_iterations=iterations)).eval()
    with torch.no_grad():
        base = model(tokens)
        _perturb([*model.prediction[1:], *model.planning[1:]])
        later = model(tokens)
    assert torch.allclose(later.ego_offsets[:, :, :s], base.ego_offsets[:, :, :s])
    assert torch.allclose(later.agent_offsets[..., :s, :], base.agent_offsets[..., :s, :])
    assert not torch.allclose(later.ego_offsets[:, :, s:], base.ego_offsets[:, :, s:])
    model = build("iterative", small_cfg(num_iterations=iterations)).eval()
    with torch.no_grad():
        _perturb([model.prediction[0].ffn])
        first = model(tokens)
    assert not torch.allclose(first.ego_offsets[:, :, :s], base.ego_offsets[:, :, :s])


@pytest.mark.parametrize("kind", ["iterative", "one_shot"])
def test_samples_without_valid_agents_or_map_stay_finite(kind):
    agent_valid = torch.ones(2, A, dtype=torch.bool)
    agent_valid[0] = False
    map_valid = torch.ones(2, M, dtype=torch.bool)
    map_valid[1] = False
    tokens = make_tokens(2, agent_valid=agent_valid, map_valid=map_valid)
    model = build(kind, small_cfg()).eval()
    with torch.no_grad():
        out = model(tokens)
    for x in differentiable_outputs(out):
        assert torch.isfinite(x).all()


def test_float64_inputs_give_float64_outputs():
    model = build("iterative", small_cfg(num_iterations=3)).double().eval()
    tokens = make_tokens(1)
    tokens = dataclasses.replace(
        tokens,
        **{
            name: getattr(tokens, name).double()
            for name in ("agent_queries", "agent_xy", "map_queries", "map_points", "bev")
        },
    )
    with torch.no_grad():
        out = model(tokens)
    assert all(x.dtype == torch.float64 for x in differentiable_outputs(out))


def test_ego_status_enters_the_ego_queries_when_on():
    model = build("iterative", small_cfg(ego_status_in_planner=True)).eval()
    tokens = make_tokens(2, with_status=True)
    shifted = dataclasses.replace(tokens, ego_status=torch.randn(2, 9))
    with torch.no_grad():
        a = model(tokens)
        b = model(shifted)
    assert not torch.allclose(a.ego_offsets, b.ego_offsets)
    with pytest.raises(ValueError, match="ego_status"):
        model(make_tokens(2))


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"num_iterations": 4}, "num_iterations"),
        ({"num_steps": 0}, "num_steps"),
        ({"embed_dims": 10, "num_heads": 4}, "embed_dims"),
        ({"num_ego_modes": 2}, "num_ego_modes"),
        ({"key_object_ranges_m": ()}, "key_object_ranges_m"),
        ({"key_object_ranges_m": (math.inf, -1.0)}, "key_object_ranges_m"),
        ({"key_object_ranges_m": (math.nan,)}, "key_object_ranges_m"),
        ({"bev_points": 0}, "bev_points"),
        ({"dropout": 1.0}, "dropout"),
        ({"interactions": {"map": False}}, "interactions"),
    ],
)
def test_invalid_configs_name_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        small_cfg(**overrides)


def test_default_config_is_the_paper_setting():
    cfg = PredictionPlanningConfig()
    assert (cfg.embed_dims, cfg.num_agent_modes, cfg.num_iterations, cfg.steps_per_iteration) == (
        256,
        6,
        6,
        1,
    )
    assert cfg.ranges_m == (math.inf, 15.0, 7.5)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"agent_xy": torch.zeros(2, A, 3)}, "agent_xy"),
        ({"agent_valid": torch.ones(2, A)}, "agent_valid"),
        ({"map_queries": torch.zeros(2, M, C + 1)}, "map_queries"),
        ({"map_points": torch.zeros(2, M, 2)}, "map_points"),
        ({"map_valid": torch.ones(2, M + 1, dtype=torch.bool)}, "map_valid"),
        ({"bev": torch.zeros(2, GRID.num_cells - 1, C)}, "bev"),
        ({"ego_status": torch.zeros(2, 8)}, "ego_status"),
        ({"agent_queries": torch.zeros(2, 0, C)}, "agent_queries"),
    ],
)
def test_scene_tokens_validate_shapes(overrides, field):
    with pytest.raises(ValueError, match=field):
        make_tokens(2, **overrides)


def test_tokens_must_match_the_planner_width():
    tokens = make_tokens(1)
    model = build("iterative", small_cfg(embed_dims=8))
    with pytest.raises(ValueError, match="embed_dims"):
        model(tokens)
