"""The value projection after sampling equals `MSDeformAttn`'s own forward: outputs and
gradients, one and two levels, reference points inside and beyond the map's edge (where the
zero padding makes the in-map weight less than 1)."""

from __future__ import annotations

import pytest
import torch

from learned.perception.deformable_attention import MSDeformAttn, MSDeformAttnConfig
from learned.planning.few_query_deform_attn import deform_attn_project_after, sampling_maps

SHAPES = {1: [(6, 4)], 2: [(6, 4), (3, 2)]}


def _module(levels: int) -> MSDeformAttn:
    torch.manual_seed(0)
    attn = MSDeformAttn(MSDeformAttnConfig(8, 2, levels, 3, dropout=0.0)).double()
    with torch.no_grad():  # away from the zero init, so offsets and weights matter
        for p in attn.parameters():
            p.add_(torch.randn_like(p) * 0.5)
    return attn


def _inputs(levels: int):
    gen = torch.Generator().manual_seed(levels)
    s = sum(h * w for h, w in SHAPES[levels])
    query = torch.randn(2, 3, 8, generator=gen, dtype=torch.float64)
    pos = torch.randn(2, 3, 8, generator=gen, dtype=torch.float64)
    value = torch.randn(2, s, 8, generator=gen, dtype=torch.float64)
    ref = torch.rand(2, 3, 2, generator=gen, dtype=torch.float64) * 1.6 - 0.3  # some outside
    return query, pos, value, ref


@pytest.mark.parametrize("levels", [1, 2])
def test_equals_the_module_forward(levels):
    attn = _module(levels)
    query, pos, value, ref = _inputs(levels)
    want = attn(query, value, ref, SHAPES[levels], query_pos=pos)
    got = deform_attn_project_after(attn, query, value, ref, SHAPES[levels], query_pos=pos)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)
    # the ones channel matters: with reference points beyond the edge, dropping the bias
    # term would differ
    assert (ref < 0).any() or (ref > 1).any()
    # maps built once by the caller (the planner: one BEV for every iteration) give the same
    maps = sampling_maps(value, SHAPES[levels])
    assert [tuple(m.shape) for m in maps] == [(2, 9, h, w) for h, w in SHAPES[levels]]
    again = deform_attn_project_after(attn, query, value, ref, SHAPES[levels], pos, maps)
    assert torch.equal(again, got)


def test_gradients_equal_the_module_forward():
    attn = _module(2)
    grads = []
    for run in ("module", "after"):
        attn.zero_grad()
        query, pos, value, ref = (t.clone().requires_grad_(True) for t in _inputs(2))
        if run == "module":
            out = attn(query, value, ref, SHAPES[2], query_pos=pos)
        else:
            out = deform_attn_project_after(attn, query, value, ref, SHAPES[2], query_pos=pos)
        (out.sin() * torch.arange(out.numel(), dtype=out.dtype).view_as(out)).sum().backward()
        grads.append(
            {n: p.grad.clone() for n, p in attn.named_parameters()}
            | {"query": query.grad, "pos": pos.grad, "value": value.grad, "ref": ref.grad}
        )
    for name, want in grads[0].items():
        torch.testing.assert_close(grads[1][name], want, rtol=1e-9, atol=1e-10, msg=name)


def test_wrong_value_length_is_refused():
    attn = _module(1)
    query, pos, value, ref = _inputs(1)
    with pytest.raises(ValueError, match="S=23"):
        deform_attn_project_after(attn, query, value[:, :-1], ref, SHAPES[1], query_pos=pos)
