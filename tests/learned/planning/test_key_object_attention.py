"""Key-object masks and attention (paper §3.3, Algorithm 1): masks against a brute-force
distance check, the zero pad key of a range with nothing in it (never a global fallback), no
gradients through masks, and the (inf,) case as plain masked cross-attention."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from learned.planning import planning_blocks
from learned.planning.key_object_attention import (
    KeyObjectAttention,
    key_distances,
    key_object_mask,
    key_object_masks,
)

C, HEADS = 16, 2


def _positions(gen: torch.Generator, b: int, lq: int, lk: int, points: int | None):
    q = torch.rand(b, lq, 2, generator=gen) * 40 - 20
    shape = (b, lk, 2) if points is None else (b, lk, points, 2)
    k = torch.rand(*shape, generator=gen) * 40 - 20
    valid = torch.rand(b, lk, generator=gen) > 0.4
    return q, k, valid


def _brute_force_mask(q, k, max_dist, valid) -> list[list[list[bool]]]:
    """The documented rule with Python loops: masked = invalid or farther than max_dist."""
    b, lq, lk = q.shape[0], q.shape[1], valid.shape[1]
    pts = k if k.ndim == 4 else k[:, :, None]
    out = []
    for bi in range(b):
        rows = []
        for i in range(lq):
            qx, qy = float(q[bi, i, 0]), float(q[bi, i, 1])
            row = []
            for j in range(lk):
                d = min(math.hypot(qx - float(p[0]), qy - float(p[1])) for p in pts[bi, j].tolist())
                row.append((not bool(valid[bi, j])) or d > max_dist)
            rows.append(row)
        out.append(rows)
    return out


def mha_with_pad(attn, q, k, v, mask):
    """`attn` (an nn.MultiheadAttention) with a zero pad key appended, open only in the rows
    of mask (B, Lq, Lk) that mask every key: the documented rule written out."""
    b = mask.shape[0]
    pad = q.new_zeros(b, 1, q.shape[2])
    full = torch.cat([mask, ~mask.all(dim=-1, keepdim=True)], dim=-1)
    heads = full.repeat_interleave(attn.num_heads, dim=0)
    return attn(q, torch.cat([k, pad], 1), torch.cat([v, pad], 1), attn_mask=heads,
                need_weights=False)[0]  # fmt: skip


@pytest.mark.parametrize("points", [None, 3])
@pytest.mark.parametrize("max_dist", [math.inf, 15.0, 7.5, 2.0])
def test_mask_equals_brute_force_distance_check(points, max_dist):
    gen = torch.Generator().manual_seed(7)
    for _ in range(4):
        q, k, valid = _positions(gen, 3, 5, 6, points)
        valid[1] = False  # one sample without any valid key
        mask = key_object_mask(q, k, max_dist, valid)
        assert mask.dtype == torch.bool and mask.shape == (3, 5, 6)
        assert mask.tolist() == _brute_force_mask(q, k, max_dist, valid)


@pytest.mark.parametrize(("lq", "lk", "points"), [(3, 50, None), (20, 30, 20), (303, 30, 20)])
def test_distances_equal_the_float64_difference_form_on_both_paths(lq, lk, points):
    """A few query-point pairs take `torch.cdist` (the ego's 3 against 50 agents; 20 queries
    against 30 polylines of 20 points), many the matrix-product form (303 queries against
    them): both are the exact distances to float32 rounding."""
    gen = torch.Generator().manual_seed(11)
    q, k, _ = _positions(gen, 2, lq, lk, points)
    pts = (k if points else k[:, :, None]).double()
    want = (q.double()[:, :, None, None] - pts[:, None]).square().sum(-1).sqrt().amin(-1)
    torch.testing.assert_close(key_distances(q, k).double(), want, rtol=0, atol=1e-5)


def test_distances_use_the_nearest_point():
    q = torch.tensor([[[0.0, 0.0]]])
    k = torch.tensor([[[[3.0, 4.0], [6.0, 8.0]], [[-1.0, 0.0], [10.0, 0.0]]]])
    assert torch.allclose(key_distances(q, k), torch.tensor([[[5.0, 1.0]]]))


def test_an_empty_range_attends_to_the_zero_pad_key():
    """A query with no valid key within 1 m takes from that range the pad key's value alone
    (out_proj(value bias)), whatever the keys beyond it hold; the outputs stay finite; a
    sample with no valid key at all gets 0."""
    gen = torch.Generator().manual_seed(3)
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS, (1.0,)).eval()
    attn = koa.attentions[0]
    c = C
    pad_value = attn.out_proj(attn.in_proj_bias[2 * c :][None])[0]  # zero key, zero value
    empty_rows = 0
    for trial in range(10):
        points = None if trial % 2 else 4
        q_xy, k_xy, valid = _positions(gen, 4, 7, 5, points)
        valid[0] = False
        valid[1] = torch.arange(5) == trial % 5  # a single valid key
        mask = key_object_mask(q_xy, k_xy, 1.0, valid)
        query, key = torch.randn(4, 7, C), torch.randn(4, 5, C)
        out = koa(query, key, q_xy, k_xy, valid)
        other = koa(query, torch.randn(4, 5, C), q_xy, k_xy, valid)
        assert out.shape == (4, 7, C) and torch.isfinite(out).all()
        assert (out[0] == 0).all()  # no valid key at all: zero output, not NaN
        empty = mask.all(dim=-1)
        empty[0] = False
        empty_rows += int(empty.sum())
        torch.testing.assert_close(out[empty], pad_value.expand(int(empty.sum()), c))
        torch.testing.assert_close(other[empty], out[empty])  # nothing from keys out of range
    assert empty_rows > 50


def test_no_gradient_flows_through_the_masks():
    gen = torch.Generator().manual_seed(1)
    q_xy, k_xy, valid = _positions(gen, 2, 4, 6, 3)
    q_xy.requires_grad_(True)
    k_xy.requires_grad_(True)
    mask = key_object_mask(q_xy, k_xy, 7.5, valid)
    assert not mask.requires_grad
    koa = KeyObjectAttention(C, HEADS)
    query = torch.randn(2, 4, C, requires_grad=True)
    key = torch.randn(2, 6, C, requires_grad=True)
    koa(query, key, q_xy, k_xy, valid).sum().backward()
    assert q_xy.grad is None and k_xy.grad is None
    assert query.grad is not None and key.grad is not None
    for p in koa.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()


def test_infinite_range_is_plain_cross_attention_with_validity_mask():
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS, (math.inf,)).eval()
    plain = nn.MultiheadAttention(C, HEADS, batch_first=True).eval()
    plain.load_state_dict(koa.attentions[0].state_dict())
    gen = torch.Generator().manual_seed(5)
    q_xy, k_xy, valid = _positions(gen, 3, 4, 6, None)
    valid[:, 0] = True
    query, key = torch.randn(3, 4, C), torch.randn(3, 6, C)
    q_pos, k_pos = torch.randn(3, 4, C), torch.randn(3, 6, C)
    got = koa(query, key, q_xy, k_xy, valid, query_pos=q_pos, key_pos=k_pos)
    want = plain(query + q_pos, key + k_pos, key, key_padding_mask=~valid)[0]
    assert torch.allclose(got, want, atol=1e-6)


def test_batched_masks_keep_the_head_order():
    """Each sample of a batch gets its own mask for every head (repeat_interleave order):
    the batched output equals the per-sample outputs, and each range equals an MHA with the
    brute-force mask."""
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS, (15.0, 5.0)).eval()
    gen = torch.Generator().manual_seed(11)
    q_xy, k_xy, valid = _positions(gen, 3, 4, 6, 2)
    query, key = torch.randn(3, 4, C), torch.randn(3, 6, C)
    batched = koa(query, key, q_xy, k_xy, valid)
    for b in range(3):
        single = koa(
            query[b : b + 1], key[b : b + 1], q_xy[b : b + 1], k_xy[b : b + 1], valid[b : b + 1]
        )
        assert torch.allclose(batched[b : b + 1], single, atol=1e-6)
        want = torch.zeros(1, 4, C)
        for s, attn in zip(koa.ranges_m, koa.attentions, strict=True):
            mask = torch.tensor(
                _brute_force_mask(q_xy[b : b + 1], k_xy[b : b + 1], s, valid[b : b + 1])
            )
            one = key[b : b + 1]
            want = want + mha_with_pad(attn, query[b : b + 1], one, one, mask)
        assert torch.allclose(single, want, atol=1e-6)


def test_invalid_arguments_raise():
    q, k, valid = torch.zeros(1, 2, 2), torch.zeros(1, 3, 2), torch.ones(1, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match="range"):
        key_object_mask(q, k, 0.0, valid)
    with pytest.raises(ValueError, match="range"):
        key_object_mask(q, k, math.nan, valid)
    with pytest.raises(ValueError, match="key_valid"):
        key_object_mask(q, k, 5.0, valid.float())
    with pytest.raises(ValueError, match="query_xy"):
        key_object_mask(torch.zeros(1, 2, 3), k, 5.0, valid)
    with pytest.raises(ValueError, match="key_xy"):
        key_object_mask(q, torch.zeros(1, 0, 2), 5.0, torch.ones(1, 0, dtype=torch.bool))
    with pytest.raises(ValueError, match="ranges_m"):
        KeyObjectAttention(C, HEADS, ())
    koa = KeyObjectAttention(C, HEADS)
    with pytest.raises(ValueError, match="query"):
        koa(torch.zeros(1, 2, C + 1), torch.zeros(1, 3, C), q, k, valid)


def _per_range_loop(koa, query, key, q_xy, k_xy, valid, q_pos, k_pos):
    """The sum over ranges written out: one nn.MultiheadAttention call per range with its mask
    (and the pad key) expanded to the heads (the original implementation)."""
    q, k = query + q_pos, key + k_pos
    out = torch.zeros_like(query)
    for s, attn in zip(koa.ranges_m, koa.attentions, strict=True):
        out = out + mha_with_pad(attn, q, k, key, key_object_mask(q_xy, k_xy, s, valid))
    return torch.where(valid.any(dim=1)[:, None, None], out, torch.zeros_like(out))


def _count_absorbed(monkeypatch) -> list[int]:
    """Count the calls of the absorbed form (`planning_blocks._absorbed_attention`)."""
    calls: list[int] = []
    real = planning_blocks._absorbed_attention

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(planning_blocks, "_absorbed_attention", counted)
    return calls


# (Lq, Lk): 9 queries and 7 keys project the keys; 2 queries and 12 keys take the absorbed
# form (keys and values raw, the projections on the query side)
SIZES = [(9, 7, False), (2, 12, True)]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("ranges", [(math.inf, 15.0, 7.5), (math.inf,), (12.0, 4.0)])
@pytest.mark.parametrize(("b", "points"), [(1, None), (3, None), (3, 4)])
@pytest.mark.parametrize(("lq", "lk", "absorbed"), SIZES)
def test_batched_ranges_equal_the_per_range_loop(
    b, points, ranges, dtype, lq, lk, absorbed, monkeypatch
):
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS, ranges).to(dtype).eval()
    gen = torch.Generator().manual_seed(13)
    q_xy, k_xy, valid = _positions(gen, b, lq, lk, points)
    if b == 3:
        valid[1] = False  # a sample without any valid key
    q_xy, k_xy = q_xy.to(dtype), k_xy.to(dtype)
    query, key = torch.randn(b, lq, C, dtype=dtype), torch.randn(b, lk, C, dtype=dtype)
    q_pos, k_pos = torch.randn(b, lq, C, dtype=dtype), torch.randn(b, lk, C, dtype=dtype)
    want = _per_range_loop(koa, query, key, q_xy, k_xy, valid, q_pos, k_pos)
    calls = _count_absorbed(monkeypatch)
    got = koa(query, key, q_xy, k_xy, valid, query_pos=q_pos, key_pos=k_pos)
    assert bool(calls) == absorbed
    tol = 1e-6 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(got, want, rtol=0, atol=tol)
    masks = koa.range_masks(q_xy, k_xy, valid)
    given = koa(query, key, q_xy, k_xy, valid, query_pos=q_pos, key_pos=k_pos, masks=masks)
    # with only infinite ranges the module keeps its own mask as key padding (a fused kernel),
    # a given (B, R, Lq, Lk) mask takes the batched path: equal up to float rounding
    torch.testing.assert_close(given, got, rtol=0, atol=tol)
    if any(not math.isinf(r) for r in ranges):
        assert torch.equal(given, got)


@pytest.mark.parametrize(("lq", "lk", "absorbed"), [(5, 6, False), (2, 12, True)])
def test_batched_ranges_give_the_per_range_loop_gradients(lq, lk, absorbed, monkeypatch):
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS).double().train()  # dropout 0: deterministic
    gen = torch.Generator().manual_seed(2)
    q_xy, k_xy, valid = _positions(gen, 2, lq, lk, 3)
    calls = _count_absorbed(monkeypatch)
    grads = []
    for run in (koa, lambda *args: _per_range_loop(koa, *args)):
        koa.zero_grad()
        inputs = [
            torch.randn(*shape, dtype=torch.float64, generator=torch.Generator().manual_seed(i))
            for i, shape in enumerate([(2, lq, C), (2, lk, C), (2, lq, C), (2, lk, C)])
        ]
        for x in inputs:
            x.requires_grad_(True)
        query, key, q_pos, k_pos = inputs
        run(query, key, q_xy, k_xy, valid, q_pos, k_pos).sin().sum().backward()
        grads.append([p.grad.clone() for p in koa.parameters()] + [x.grad for x in inputs])
    assert bool(calls) == absorbed
    for got, want in zip(*grads, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


def test_range_masks_stack_the_single_range_masks():
    gen = torch.Generator().manual_seed(8)
    koa = KeyObjectAttention(C, HEADS, (math.inf, 15.0, 7.5, 2.0))
    for points in (None, 3):
        q_xy, k_xy, valid = _positions(gen, 3, 5, 6, points)
        valid[2] = False
        masks = koa.range_masks(q_xy, k_xy, valid)
        assert masks.shape == (3, 4, 5, 6) and masks.dtype == torch.bool
        for r, s in enumerate(koa.ranges_m):
            assert torch.equal(masks[:, r], key_object_mask(q_xy, k_xy, s, valid))
        assert torch.equal(key_object_masks(q_xy, k_xy, koa.ranges_m, valid), masks)
        assert all(torch.equal(m, masks[:, r]) for r, m in enumerate(koa.masks(q_xy, k_xy, valid)))


def test_precomputed_masks_are_validated():
    koa = KeyObjectAttention(C, HEADS)
    q, k, valid = torch.zeros(1, 2, 2), torch.zeros(1, 3, 2), torch.ones(1, 3, dtype=torch.bool)
    query, key = torch.zeros(1, 2, C), torch.zeros(1, 3, C)
    with pytest.raises(ValueError, match="masks"):
        koa(query, key, q, k, valid, masks=torch.zeros(1, 2, 2, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="masks"):
        koa(query, key, q, k, valid, masks=torch.zeros(1, 3, 2, 3))


def test_attention_dropout_is_unbiased():
    """In training the attention weights are dropped (one draw for all ranges): the outputs vary
    from sample to sample, and their mean is the eval output."""
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS, (math.inf, 10.0), dropout=0.5)
    gen = torch.Generator().manual_seed(6)
    q_xy, k_xy, valid = _positions(gen, 1, 3, 4, None)
    valid[:, 0] = True
    query, key = torch.randn(1, 3, C, generator=gen), torch.randn(1, 4, C, generator=gen)
    n = 4000  # the same sample n times, each with its own draws
    copies = [x.expand(n, *x.shape[1:]) for x in (query, key, q_xy, k_xy, valid)]
    with torch.no_grad():
        want = koa.eval()(query, key, q_xy, k_xy, valid)[0]
        draws = koa.train()(*copies)
    assert not torch.allclose(draws[0], draws[1])
    assert torch.isfinite(draws).all()
    torch.testing.assert_close(draws.mean(dim=0), want, rtol=0, atol=0.05 * want.abs().max())


def test_shared_layers_run_every_range_through_one_attention():
    """shared=True: the parameters of a single-range module, and the output is the sum over
    the ranges of that one layer with each range's mask (pad key where a range is empty)."""
    torch.manual_seed(0)
    ranges = (math.inf, 15.0, 7.5)
    shared = KeyObjectAttention(C, HEADS, ranges, shared=True).double().eval()
    count = sum(p.numel() for p in shared.parameters())
    assert count == sum(p.numel() for p in KeyObjectAttention(C, HEADS, (math.inf,)).parameters())
    assert count * 3 == sum(p.numel() for p in KeyObjectAttention(C, HEADS, ranges).parameters())
    gen = torch.Generator().manual_seed(9)
    q_xy, k_xy, valid = _positions(gen, 3, 5, 6, 2)
    q_xy, k_xy = q_xy.double(), k_xy.double()
    valid[:, 0] = True
    query, key = torch.randn(3, 5, C).double(), torch.randn(3, 6, C).double()
    got = shared(query, key, q_xy, k_xy, valid)
    attn = shared.attentions[0]
    want = sum(
        mha_with_pad(attn, query, key, key, key_object_mask(q_xy, k_xy, s, valid)) for s in ranges
    )
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("lq", "absorbed"), [(9, False), (2, True)])
def test_the_pad_key_is_exact_at_large_scores(lq, absorbed, monkeypatch):
    """The pad key sits `PAD_SCORE_GAP` below its own score instead of being opened row by row:
    with scores in the hundreds it still takes the whole weight of an empty row and exactly
    none of any other (equal to the row-by-row rule), in both the batched and the absorbed
    form."""
    torch.manual_seed(0)
    koa = KeyObjectAttention(C, HEADS, (6.0,)).double().eval()
    gen = torch.Generator().manual_seed(21)
    q_xy, k_xy, valid = _positions(gen, 2, lq, 12, None)
    q_xy, k_xy = q_xy.double(), k_xy.double()
    query = 40 * torch.randn(2, lq, C, generator=gen).double()
    key = 40 * torch.randn(2, 12, C, generator=gen).double()
    mask = key_object_mask(q_xy, k_xy, 6.0, valid)
    assert mask.all(dim=-1).any() and not mask.all(dim=-1).all()  # both kinds of rows
    calls = _count_absorbed(monkeypatch)
    got = koa(query, key, q_xy, k_xy, valid)
    assert bool(calls) == absorbed
    want = mha_with_pad(koa.attentions[0], query, key, key, mask)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-9)


def test_reads_no_values_to_decide_its_work():
    """The module decides nothing from tensor values off a CPU (no host-device sync on an
    accelerator): on the meta device, where reading a value raises, it runs for finite and
    infinite ranges alike."""
    for ranges in [(math.inf, 15.0, 7.5), (math.inf,)]:
        koa = KeyObjectAttention(C, HEADS, ranges).to("meta").eval()
        q_xy, k_xy = torch.zeros(2, 5, 2, device="meta"), torch.zeros(2, 4, 3, 2, device="meta")
        valid = torch.zeros(2, 4, dtype=torch.bool, device="meta")
        query, key = torch.zeros(2, 5, C, device="meta"), torch.zeros(2, 4, C, device="meta")
        assert koa(query, key, q_xy, k_xy, valid).shape == (2, 5, C)
