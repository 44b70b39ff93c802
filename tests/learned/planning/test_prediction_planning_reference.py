"""The iterative prediction-planning module against a slow reference of eq. 1-4 written out:
the same weights run the plain way (agent-major modes, one nn.MultiheadAttention call per
key-object range, eq. 1's attention once per agent mode, every mask and embedding computed
where it is used), so the batched implementation computes exactly the paper's module."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from learned.perception.bev_grid import xy_to_normalised
from learned.planning.key_object_attention import key_object_mask
from learned.planning.prediction_planning import InteractionConfig, PredictionPlanning
from learned.planning.scene_tokens import SceneTokens
from tests.learned.planning.test_key_object_attention import mha_with_pad
from tests.learned.planning.test_prediction_planning import (
    C,
    K,
    T,
    build,
    differentiable_outputs,
    make_tokens,
    small_cfg,
)


def _reference_key_object_attention(koa, query, key, query_xy, key_xy, key_valid, q_pos, k_pos):
    """sum_{s in S} MHCA_s(query, key, M(p_query, p_key, s)), one MHA call per range."""
    q, k = query + q_pos, key + k_pos
    out = torch.zeros_like(query)
    for s, attn in zip(koa.ranges_m, koa.attentions, strict=True):
        mask = key_object_mask(query_xy, key_xy, s, key_valid)
        out = out + mha_with_pad(attn, q, k, key, mask)  # a range with no key: the pad key
    return torch.where(key_valid.any(dim=1)[:, None, None], out, torch.zeros_like(out))


def _reference_prediction(layer, queries, pos, xy, ego, ego_pos, tokens, map_pos):
    """queries, pos, xy: (B, A * K, ...) agent-major (the module holds them mode-major)."""
    grid = tokens.grid
    if layer.self_attn is not None:  # agents <- agents: every agent mode, invalid agents masked
        k = queries.shape[1] // tokens.agent_valid.shape[1]
        valid = tokens.agent_valid.repeat_interleave(k, dim=1)
        y = _reference_key_object_attention(
            layer.self_attn, queries, queries, xy, xy, valid, pos, pos
        )
        queries = layer.self_norm(queries + layer.dropout(y))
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
        InteractionConfig(agent_agent=False),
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
    for x in differentiable_outputs(out):
        assert torch.isfinite(x).all()
    model.eval()
    with torch.no_grad():
        got, want = model(tokens), _reference_forward(model, tokens)
    torch.testing.assert_close(got.ego_plans, want["ego_plans"], rtol=0, atol=1e-5)


def test_state_dict_layout_is_unchanged():
    """Existing checkpoints load: without the agent-agent self-attention (what their stored
    configs are read as, `config_upgrade`) the parameter names and shapes of the module (here
    2 iterations, C = 16, 3 key-object ranges) are those of the original implementation; the
    self-attention adds one attention and one LayerNorm per Prediction process."""
    old = small_cfg(num_iterations=2, interactions=InteractionConfig(agent_agent=False))
    state = build("iterative", old).state_dict()
    assert len(state) == 180
    new = build("iterative", small_cfg(num_iterations=2)).state_dict()
    added = sorted(set(new) - set(state))
    assert set(state) <= set(new) and len(added) == 12
    assert all(name.split(".")[2] in ("self_attn", "self_norm") for name in added)
    assert tuple(new["prediction.1.self_attn.attentions.0.in_proj_weight"].shape) == (3 * C, C)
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
