"""The iterative prediction-planning module (paper §3.2-3.4) and the one-shot VAD-like head:
shapes, gradients, interaction switches, the noisy-trajectory override, the iteration
structure (causality) and config / input validation."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from learned.bev_grid import BEVGridConfig, xy_to_normalised
from learned.key_object_attention import KeyObjectAttention, key_object_mask
from learned.one_shot_planner import OneShotPlanner
from learned.planning_process import PlanningLayer
from learned.prediction_planning import (
    InteractionConfig,
    PredictionPlanning,
    PredictionPlanningConfig,
    PredictionPlanningOutput,
)
from learned.scene_tokens import SceneTokens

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


def _differentiable(out: PredictionPlanningOutput) -> list[torch.Tensor]:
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
    torch.stack([x.sum() for x in _differentiable(out)]).sum().backward()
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
    for x in _differentiable(b):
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


def _capture_bev_reference_points(model: PredictionPlanning) -> list[torch.Tensor]:
    seen: list[torch.Tensor] = []

    def hook(_module, _args, kwargs):
        seen.append(kwargs["reference_points"].clone())

    for layer in model.planning:
        assert isinstance(layer, PlanningLayer) and layer.bev_attn is not None
        layer.bev_attn.register_forward_pre_hook(hook, with_kwargs=True)
    return seen


@pytest.mark.parametrize("iterations", [6, 3])
def test_ego_start_override_sets_the_ego_reference_points(iterations):
    model = build("iterative", small_cfg(num_iterations=iterations)).eval()
    seen = _capture_bev_reference_points(model)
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
    for x in _differentiable(out):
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
    assert all(x.dtype == torch.float64 for x in _differentiable(out))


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


# --------------------------------------------------------------------------------------------
# Equivalence with eq. 1-4 written out: a slow reference that runs the same weights the plain
# way (agent-major modes, one nn.MultiheadAttention call per key-object range, eq. 1's
# attention once per agent mode, every mask and embedding computed where it is used).


def _reference_key_object_attention(koa, query, key, query_xy, key_xy, key_valid, q_pos, k_pos):
    """sum_{s in S} MHCA_s(query, key, M(p_query, p_key, s)), one MHA call per range."""
    q, k = query + q_pos, key + k_pos
    out = torch.zeros_like(query)
    for s, attn in zip(koa.ranges_m, koa.attentions, strict=True):
        mask = key_object_mask(query_xy, key_xy, s, key_valid)
        heads_mask = mask.repeat_interleave(koa.num_heads, dim=0)  # (B * heads, Lq, Lk)
        out = out + attn(q, k, key, attn_mask=heads_mask, need_weights=False)[0]
    return torch.where(key_valid.any(dim=1)[:, None, None], out, torch.zeros_like(out))


def _reference_prediction(layer, queries, pos, xy, ego, ego_pos, tokens, map_pos):
    grid = tokens.grid
    if layer.ego_attn is not None:
        y = layer.ego_attn(queries + pos, ego + ego_pos, ego, need_weights=False)[0]
        queries = layer.ego_norm(queries + layer.dropout(y))
    if layer.map_attn is not None:
        y = _reference_key_object_attention(
            layer.map_attn,
            queries,
            tokens.map_queries,
            xy,
            tokens.map_points,
            tokens.map_valid,
            pos,
            map_pos,
        )
        queries = layer.map_norm(queries + layer.dropout(y))
    if layer.bev_attn is not None:
        y = layer.bev_attn(
            queries,
            tokens.bev,
            reference_points=xy_to_normalised(xy, grid),
            spatial_shapes=[(grid.bev_h, grid.bev_w)],
            query_pos=pos,
        )
        queries = layer.bev_norm(y)
    queries = layer.ffn(queries)
    b, length, _ = queries.shape
    return queries, layer.offset_head(queries).view(b, length, layer.steps, 2)


def _reference_planning(layer, ego, ego_xy, ego_pos, agents, agent_xy, agent_pos, tokens, map_pos):
    """agents, agent_xy, agent_pos: (B, A, K, ...) agent-major."""
    b, e, _ = ego.shape
    e1 = ego
    if layer.agent_attn is not None:  # eq. 1: E^k for each mode k separately; eq. 2
        modes = [
            _reference_key_object_attention(
                layer.agent_attn,
                ego,
                agents[:, :, m],
                ego_xy,
                agent_xy[:, :, m],
                tokens.agent_valid,
                ego_pos,
                agent_pos[:, :, m],
            )
            for m in range(agents.shape[2])
        ]
        y = torch.stack(modes, dim=1)  # (B, K, 3, C)
        e1 = layer.agent_norm(ego + layer.dropout(y.amax(dim=1) + y.mean(dim=1)))
    e2 = e1
    if layer.map_attn is not None:  # eq. 3
        y = _reference_key_object_attention(
            layer.map_attn,
            e1,
            tokens.map_queries,
            ego_xy,
            tokens.map_points,
            tokens.map_valid,
            ego_pos,
            map_pos,
        )
        e2 = layer.map_norm(e1 + layer.dropout(y))
    e3 = e2
    if layer.bev_attn is not None:  # eq. 4
        grid = tokens.grid
        y = layer.bev_attn(
            e2,
            tokens.bev,
            reference_points=xy_to_normalised(ego_xy, grid),
            spatial_shapes=[(grid.bev_h, grid.bev_w)],
            query_pos=ego_pos,
        )
        e3 = layer.bev_norm(y)
    h = torch.cat([e1, e2, e3], dim=-1)
    offsets = layer.offset_head(h).view(b, e, layer.steps, 2)
    if layer.update_head is None:
        return None, offsets
    return layer.update_norm(e3 + layer.update_head(h)), offsets


def _reference_forward(model: PredictionPlanning, tokens: SceneTokens) -> dict[str, torch.Tensor]:
    """`PredictionPlanning.forward` without override, written out the plain way."""
    cfg, grid = model.cfg, tokens.grid
    b, a, c = tokens.agent_queries.shape
    k, s = cfg.num_agent_modes, cfg.steps_per_iteration
    pe = model.pos_embed
    map_pos = pe(tokens.map_points.mean(dim=2), grid)
    agent_xy = tokens.agent_xy[:, :, None].expand(b, a, k, 2)
    queries = (tokens.agent_queries[:, :, None] + model.agent_mode_embed).flatten(1, 2)
    ego = model.ego_queries(b, tokens.ego_status)
    ego_xy = agent_xy.new_zeros(b, 3, 2)
    agent_steps, ego_steps = [], []
    for i in range(cfg.num_iterations):
        ego_pos = pe(ego_xy, grid)
        queries, a_off = _reference_prediction(
            model.prediction[i],
            queries,
            pe(agent_xy, grid).flatten(1, 2),
            agent_xy.flatten(1, 2),
            ego,
            ego_pos,
            tokens,
            map_pos,
        )
        a_off = a_off.view(b, a, k, s, 2)
        agent_xy = agent_xy + a_off.detach().sum(dim=3)
        next_ego, e_off = _reference_planning(
            model.planning[i],
            ego,
            ego_xy,
            ego_pos,
            queries.view(b, a, k, c),
            agent_xy,
            pe(agent_xy, grid),
            tokens,
            map_pos,
        )
        agent_steps.append(a_off)
        ego_steps.append(e_off)
        ego_xy = ego_xy + e_off.detach().sum(dim=2)
        if next_ego is not None:
            ego = next_ego
    agent_offsets = torch.cat(agent_steps, dim=3)
    ego_offsets = torch.cat(ego_steps, dim=2)
    ego_plans = ego_offsets.cumsum(dim=2)
    return {
        "agent_offsets": agent_offsets,
        "agent_trajectories": tokens.agent_xy[:, :, None, None] + agent_offsets.cumsum(3),
        "agent_mode_logits": model.mode_score(queries.view(b, a, k, c)).squeeze(-1),
        "ego_offsets": ego_offsets,
        "ego_plans": ego_plans,
        "ego_start_xy": torch.cat(
            [torch.zeros_like(ego_plans[:, :, :1]), ego_plans[:, :, :-1]], 2
        ).detach(),
    }


def _as_dict(model: PredictionPlanning, tokens: SceneTokens) -> dict[str, torch.Tensor]:
    out = model(tokens)
    return {f.name: getattr(out, f.name) for f in dataclasses.fields(out)}


def _padded_tokens(b: int, dtype: torch.dtype) -> SceneTokens:
    """make_tokens with padding agents / map elements; for b = 3 sample 2 has no valid agent
    and sample 1 no valid map element."""
    tokens = make_tokens(b, seed=4, with_status=True)
    agent_valid, map_valid = tokens.agent_valid.clone(), tokens.map_valid.clone()
    agent_valid[:, -1] = False
    if b == 3:
        agent_valid[2] = False
        map_valid[1] = False
    floats = ("agent_queries", "agent_xy", "map_queries", "map_points", "bev", "ego_status")
    return dataclasses.replace(
        tokens,
        agent_valid=agent_valid,
        map_valid=map_valid,
        **{name: getattr(tokens, name).to(dtype) for name in floats},
    )


_TOL = {torch.float32: 1e-5, torch.float64: 1e-10}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("key_objects", [True, False])
@pytest.mark.parametrize("b", [1, 3])
def test_forward_equals_the_reference_computation(b, key_objects, dtype):
    cfg = small_cfg(key_object_attention=key_objects, ego_status_in_planner=True)
    model = build("iterative", cfg).to(dtype).eval()
    tokens = _padded_tokens(b, dtype)
    with torch.no_grad():
        got = model(tokens)
        want = _reference_forward(model, tokens)
    for name, value in want.items():
        assert getattr(got, name).dtype == dtype
        torch.testing.assert_close(getattr(got, name), value, rtol=0, atol=_TOL[dtype], msg=name)


@pytest.mark.parametrize(
    "inter",
    [
        InteractionConfig(ego_agent=False),
        InteractionConfig(map=False),
        InteractionConfig(bev=False),
    ],
)
def test_forward_equals_the_reference_with_interactions_off(inter):
    model = build("iterative", small_cfg(interactions=inter, num_iterations=3)).double().eval()
    tokens = _padded_tokens(3, torch.float64)
    with torch.no_grad():
        got = model(tokens)
        want = _reference_forward(model, tokens)
    for name, value in want.items():
        torch.testing.assert_close(getattr(got, name), value, rtol=0, atol=1e-10, msg=name)


def test_training_gradients_equal_the_reference():
    """Train mode (dropout 0, so no random draws): the same loss gradients for every parameter
    and every differentiable input."""
    model = build("iterative", small_cfg(num_iterations=3, ego_status_in_planner=True))
    model = model.double().train()
    tokens = _padded_tokens(3, torch.float64)
    read = ("agent_queries", "map_queries", "bev")
    grads = []
    for run in (_as_dict, _reference_forward):
        model.zero_grad()
        inputs = {name: getattr(tokens, name).clone().requires_grad_(True) for name in read}
        out = run(model, dataclasses.replace(tokens, **inputs))
        loss = sum(
            (out[name] * (i + 1)).sin().sum()
            for i, name in enumerate(sorted(out))
            if out[name].requires_grad
        )
        loss.backward()
        grad = {name: p.grad.clone() for name, p in model.named_parameters()}
        grads.append(grad | {name: inputs[name].grad for name in read})
    for name, value in grads[1].items():
        torch.testing.assert_close(grads[0][name], value, rtol=1e-9, atol=1e-10, msg=name)


def test_training_with_dropout_stays_close_in_distribution():
    """With dropout on, the draws differ from the reference's (the key-object ranges draw in one
    call), but both are the same model: finite outputs, and the eval outputs agree."""
    model = build("iterative", small_cfg(dropout=0.1)).train()
    tokens = _padded_tokens(3, torch.float32)
    out = model(tokens)
    for x in _differentiable(out):
        assert torch.isfinite(x).all()
    model.eval()
    with torch.no_grad():
        got, want = model(tokens), _reference_forward(model, tokens)
    torch.testing.assert_close(got.ego_plans, want["ego_plans"], rtol=0, atol=1e-5)


def test_state_dict_layout_is_unchanged():
    """Existing checkpoints load: the parameter names and shapes of the module (here 2
    iterations, C = 16, 3 key-object ranges) are those of the original implementation."""
    state = build("iterative", small_cfg(num_iterations=2)).state_dict()
    assert len(state) == 180
    want = {
        "agent_mode_embed": (K, C),
        "ego_queries.query": (3, C),
        "pos_embed.mlp.0.weight": (C, 2),
        "prediction.1.ego_attn.in_proj_weight": (3 * C, C),
        "prediction.1.ego_attn.out_proj.weight": (C, C),
        "prediction.0.map_attn.attentions.2.in_proj_bias": (3 * C,),
        "prediction.0.bev_attn.value_proj.weight": (C, C),
        "prediction.0.ffn.layers.0.weight": (2 * C, C),
        "prediction.1.offset_head.2.weight": (2 * T // 2, C),
        "planning.0.agent_attn.attentions.1.in_proj_weight": (3 * C, C),
        "planning.1.map_attn.attentions.0.out_proj.bias": (C,),
        "planning.0.update_head.0.weight": (C, 3 * C),
        "planning.1.offset_head.0.weight": (C, 3 * C),
        "mode_score.2.weight": (1, C),
    }
    for name, shape in want.items():
        assert tuple(state[name].shape) == shape, name
    assert not any(name.startswith("planning.1.update") for name in state)
