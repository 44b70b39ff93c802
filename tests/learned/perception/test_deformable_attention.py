"""Multi-scale deformable attention: the grid_sample kernel against the explicit loop (values
and gradients), hand-checkable sampling cases, the `MSDeformAttn` module (init, masks, the
Z-anchor mode, gradients), argument validation and the benchmark's bookkeeping."""

from __future__ import annotations

import math

import pytest
import torch

from learned.bench.attention import bench_deformable_attention, format_deformable_bench
from learned.perception.deformable_attention import (
    MSDeformAttn,
    MSDeformAttnConfig,
    initial_offsets,
    ms_deform_attn,
    ms_deform_attn_reference,
)

SHAPES = ((3, 5), (6, 10))  # odd sizes, (H, W) per level
HEADS, POINTS, DIMS = 2, 3, 4


def _inputs(
    b: int, q: int = 5, dtype: torch.dtype = torch.float64, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(value, spatial_shapes, locations, weights) on SHAPES; locations uniform in
    [-0.3, 1.3] (some partially outside), query 0 on exact pixel centres, query 1 fully
    outside every map."""
    gen = torch.Generator().manual_seed(seed)
    total = sum(h * w for h, w in SHAPES)
    value = torch.randn(b, total, HEADS, DIMS, generator=gen, dtype=dtype)
    loc = torch.rand(b, q, HEADS, len(SHAPES), POINTS, 2, generator=gen, dtype=dtype) * 1.6 - 0.3
    for level, (h, w) in enumerate(SHAPES):
        cols = torch.randint(0, w, (b, HEADS, POINTS), generator=gen)
        rows = torch.randint(0, h, (b, HEADS, POINTS), generator=gen)
        loc[:, 0, :, level, :, 0] = (cols + 0.5) / w
        loc[:, 0, :, level, :, 1] = (rows + 0.5) / h
    loc[:, 1, :, :, :, 0] = -2.0 + loc[:, 1, :, :, :, 0]  # x < -0.7: beyond the left border
    weights = torch.rand(b, q, HEADS, len(SHAPES), POINTS, generator=gen, dtype=dtype)
    return value, torch.tensor(SHAPES), loc, weights


# ---------------------------------------------------------------------- kernel vs reference


@pytest.mark.parametrize("b", [1, 3])
@pytest.mark.parametrize(("dtype", "atol"), [(torch.float64, 1e-10), (torch.float32, 1e-5)])
def test_fast_matches_the_explicit_loop(b: int, dtype: torch.dtype, atol: float):
    args = _inputs(b, dtype=dtype)
    fast = ms_deform_attn(*args)
    assert fast.shape == (b, 5, HEADS * DIMS) and fast.dtype == dtype
    torch.testing.assert_close(fast, ms_deform_attn_reference(*args), atol=atol, rtol=0)
    assert (fast[:, 1] == 0).all()  # the fully outside query reads zeros only


def test_spatial_shapes_may_be_a_sequence_of_pairs():
    value, shapes, loc, weights = _inputs(2)
    as_list = ms_deform_attn(value, list(SHAPES), loc, weights)
    torch.testing.assert_close(as_list, ms_deform_attn(value, shapes, loc, weights))


def test_gradients_match_the_reference_autograd():
    value, shapes, loc, weights = _inputs(2, q=3, seed=1)
    grads = []
    for fn in (ms_deform_attn, ms_deform_attn_reference):
        leaves = [t.clone().requires_grad_() for t in (value, loc, weights)]
        out = fn(leaves[0], shapes, leaves[1], leaves[2])
        upstream = torch.linspace(-1.0, 1.0, out.numel(), dtype=out.dtype).view_as(out)
        grads.append(torch.autograd.grad((out * upstream).sum(), leaves))
    for name, fast, ref in zip(("value", "locations", "weights"), *grads, strict=True):
        torch.testing.assert_close(fast, ref, atol=1e-6, rtol=0, msg=name)
        assert fast.abs().sum() > 0, name


def test_gradcheck_of_the_fast_kernel():
    gen = torch.Generator().manual_seed(2)  # random locations: away from the kinks of floor
    shapes = [(2, 3), (3, 2)]
    value = torch.randn(1, 12, 2, 2, generator=gen, dtype=torch.float64).requires_grad_()
    loc = torch.rand(1, 2, 2, 2, 2, 2, generator=gen, dtype=torch.float64) * 1.4 - 0.2
    loc.requires_grad_()
    weights = torch.rand(1, 2, 2, 2, 2, generator=gen, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(
        lambda v, x, w: ms_deform_attn(v, shapes, x, w), (value, loc, weights)
    )


# ---------------------------------------------------------------------- hand-checkable cases


def _one_point(value_map: torch.Tensor, x: float, y: float, fn=ms_deform_attn) -> torch.Tensor:
    """Sample the single-level, single-head (H, W) map `value_map` at normalised (x, y)."""
    h, w = value_map.shape
    value = value_map.reshape(1, h * w, 1, 1)
    loc = torch.tensor([x, y], dtype=value.dtype).view(1, 1, 1, 1, 1, 2)
    weights = torch.ones(1, 1, 1, 1, 1, dtype=value.dtype)
    return fn(value, [(h, w)], loc, weights).view(())


@pytest.mark.parametrize("fn", [ms_deform_attn, ms_deform_attn_reference])
def test_pixel_centre_midpoint_and_border_by_hand(fn):
    grid = torch.arange(1.0, 33.0, dtype=torch.float64).view(4, 8)  # powers of 2: exact
    for i, j in ((0, 0), (2, 5), (3, 7)):
        assert _one_point(grid, (j + 0.5) / 8, (i + 0.5) / 4, fn) == grid[i, j]
    odd = torch.arange(1.0, 16.0, dtype=torch.float64).view(3, 5)
    torch.testing.assert_close(_one_point(odd, 3.5 / 5, 1.5 / 3, fn), odd[1, 3])
    midpoint = _one_point(grid, 3.0 / 8, 2.5 / 4, fn)  # between columns 2 and 3 of row 2
    assert midpoint == (grid[2, 2] + grid[2, 3]) / 2
    assert _one_point(grid, 0.0, 1.5 / 4, fn) == grid[1, 0] / 2  # on the left edge: half zero
    for x, y in ((-1.5 / 8, 0.5), (1 + 1.5 / 8, 0.5), (0.5, -1.5 / 4), (0.5, 1 + 1.5 / 4)):
        assert _one_point(grid, x, y, fn) == 0.0


@pytest.mark.parametrize("fn", [ms_deform_attn, ms_deform_attn_reference])
def test_attention_weights_select_a_level(fn):
    shapes = [(2, 2), (1, 1)]
    value = torch.tensor([1.0, 2.0, 3.0, 4.0, 10.0], dtype=torch.float64).view(1, 5, 1, 1)
    loc = torch.full((1, 1, 1, 2, 1, 2), 0.5, dtype=torch.float64)
    weights = torch.tensor([0.0, 1.0], dtype=torch.float64).view(1, 1, 1, 2, 1)
    assert fn(value, shapes, loc, weights).item() == 10.0
    weights = torch.tensor([1.0, 0.0], dtype=torch.float64).view(1, 1, 1, 2, 1)
    assert fn(value, shapes, loc, weights).item() == 2.5  # level 0's centre: mean of 4


# ---------------------------------------------------------------------- the module

CFG = MSDeformAttnConfig(embed_dims=16, num_heads=2, num_levels=2, num_points=4, dropout=0.0)


def _module_inputs(b: int, q: int = 6, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    total = sum(h * w for h, w in SHAPES)
    query = torch.randn(b, q, CFG.embed_dims, generator=gen)
    value = torch.randn(b, total, CFG.embed_dims, generator=gen)
    ref = torch.rand(b, q, CFG.num_levels, 2, generator=gen)
    return query, value, ref


def _randomise(module: torch.nn.Module, seed: int = 0) -> None:
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=gen))


@pytest.mark.parametrize("b", [1, 3])
def test_module_output_shape_and_every_parameter_gets_a_gradient(b: int):
    module = MSDeformAttn(CFG)
    query, value, ref = _module_inputs(b)
    out = module(query, value, ref, SHAPES, query_pos=torch.randn_like(query))
    assert out.shape == query.shape
    out.square().sum().backward()
    for name, p in module.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_module_is_the_kernel_between_the_projections():
    module = MSDeformAttn(CFG).eval()
    _randomise(module)
    query, value, ref = _module_inputs(2)
    locations, weights = module.sampling(query, ref, SHAPES)
    v = module.value_proj(value).view(2, -1, CFG.num_heads, CFG.embed_dims // CFG.num_heads)
    expected = query + module.output_proj(ms_deform_attn_reference(v, SHAPES, locations, weights))
    torch.testing.assert_close(module(query, value, ref, SHAPES), expected, atol=1e-5, rtol=0)


def test_initial_offsets_follow_deformable_detr():
    offsets = initial_offsets(4, 2, 3)  # thetas 0, 90, 180, 270 degrees
    assert offsets.shape == (4, 2, 3, 2)
    directions = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    for p in range(3):
        torch.testing.assert_close(offsets[:, 1, p], (p + 1) * directions, atol=1e-6, rtol=0)
    diagonal = initial_offsets(8, 1, 2)[1, 0]  # 45 degrees: the larger component is 1
    torch.testing.assert_close(diagonal, torch.tensor([[1.0, 1.0], [2.0, 2.0]]))


def test_initial_sampling_pattern_is_the_documented_init():
    module = MSDeformAttn(CFG)
    query, _, ref = _module_inputs(2)
    locations, weights = module.sampling(query, ref, SHAPES)
    normaliser = torch.tensor([[w, h] for h, w in SHAPES], dtype=torch.float32)
    expected = initial_offsets(CFG.num_heads, CFG.num_levels, CFG.num_points)
    offsets = (locations - ref[:, :, None, :, None, :]) * normaliser[:, None, :]
    torch.testing.assert_close(offsets, expected.expand_as(offsets), atol=1e-5, rtol=0)
    torch.testing.assert_close(weights, torch.full_like(weights, 1 / (2 * 4)))
    shared, _ = module.sampling(query, ref[:, :, 0], SHAPES)  # (B, Q, 2): every level
    per_level, _ = module.sampling(query, ref[:, :, :1].expand_as(ref), SHAPES)
    torch.testing.assert_close(shared, per_level)


def test_fully_masked_values_leave_identity_plus_output_bias():
    module = MSDeformAttn(CFG).eval()
    _randomise(module)
    query, value, ref = _module_inputs(3)
    mask = torch.ones(value.shape[:2], dtype=torch.bool)
    out = module(
        query, value, ref, SHAPES, query_pos=torch.randn_like(query), key_padding_mask=mask
    )
    torch.testing.assert_close(out, query + module.output_proj.bias)
    identity = torch.randn_like(query)
    out = module(query, value, ref, SHAPES, key_padding_mask=mask, identity=identity)
    torch.testing.assert_close(out, identity + module.output_proj.bias)
    partial = mask.clone()
    partial[:, :7] = False
    assert not torch.allclose(module(query, value, ref, SHAPES, key_padding_mask=partial), out)


def test_z_anchor_mode_groups_points_around_each_anchor():
    module = MSDeformAttn(CFG)  # 4 points, 2 anchors: points 0, 2 -> anchor 0; 1, 3 -> 1
    query, _, _ = _module_inputs(2, q=3)
    anchors = torch.tensor([[0.2, 0.3], [0.7, 0.8]]).expand(2, 3, 2, 2)
    locations, weights = module.sampling(query, anchors, SHAPES, z_anchors=True)
    assert locations.shape == (2, 3, CFG.num_heads, CFG.num_levels, CFG.num_points, 2)
    assert weights.shape == locations.shape[:5]
    normaliser = torch.tensor([[w, h] for h, w in SHAPES], dtype=torch.float32)
    init = initial_offsets(CFG.num_heads, CFG.num_levels, CFG.num_points) / normaliser[:, None]
    for p in range(CFG.num_points):
        expected = anchors[:, :, p % 2, None, None, :] + init[:, :, p]
        torch.testing.assert_close(locations[:, :, :, :, p], expected)
    out = module(query, _module_inputs(2, q=3)[1], anchors, SHAPES, z_anchors=True)
    assert out.shape == query.shape
    with pytest.raises(ValueError, match=r"num_points \(4\) must be divisible by Z \(3\)"):
        module.sampling(query, torch.rand(2, 3, 3, 2), SHAPES, z_anchors=True)


# ---------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"embed_dims": 0}, "embed_dims"),
        ({"num_heads": 0}, "num_heads"),
        ({"num_levels": 0}, "num_levels"),
        ({"num_points": -1}, "num_points"),
        ({"embed_dims": 30, "num_heads": 8}, "embed_dims"),
        ({"dropout": 1.0}, "dropout"),
    ],
)
def test_invalid_config_names_the_field(kwargs: dict, field: str):
    with pytest.raises(ValueError, match=field):
        MSDeformAttnConfig(**kwargs)


def test_mismatched_kernel_arguments_name_the_argument_and_shape():
    value, shapes, loc, weights = _inputs(2, dtype=torch.float32)
    with pytest.raises(ValueError, match=r"value must have shape \(B, S, heads, D\)"):
        ms_deform_attn(value[..., 0], shapes, loc, weights)
    with pytest.raises(ValueError, match=r"value has S=70 positions.*sum to S=75"):
        ms_deform_attn(value[:, :70], shapes, loc, weights)
    with pytest.raises(ValueError, match=r"spatial_shapes must have shape \(L, 2\)"):
        ms_deform_attn(value, shapes.flatten(), loc, weights)
    with pytest.raises(ValueError, match=r"sampling_locations must have shape \(B=2, Q, heads=2"):
        ms_deform_attn(value, shapes, loc[:, :, :, :1], weights)
    with pytest.raises(
        ValueError, match=r"attention_weights must have shape \(B, Q, heads, L, P\)"
    ):
        ms_deform_attn(value, shapes, loc, weights[..., :2])
    with pytest.raises(ValueError, match=r"sampling_locations must be a floating-point"):
        ms_deform_attn(value, shapes, loc.long(), weights)


def test_mixed_precision_inputs_are_sampled_in_the_widest_dtype_at_least_float32():
    """bf16 autocast hands the kernel bfloat16 values and offsets: they are sampled in
    float32 (the same numbers as float32 inputs rounded to bfloat16), autocast or not."""
    value, shapes, loc, weights = _inputs(2, dtype=torch.float32)
    low = [t.bfloat16() for t in (value, loc, weights)]
    expected = ms_deform_attn(low[0].float(), shapes, low[1].float(), low[2].float())
    out = ms_deform_attn(low[0], shapes, low[1], low[2])
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-6)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        inside = ms_deform_attn(low[0], shapes, loc, weights)
    assert inside.dtype == torch.float32
    torch.testing.assert_close(inside, ms_deform_attn(low[0].float(), shapes, loc, weights))
    assert ms_deform_attn(value, shapes, loc.double(), weights).dtype == torch.float64


def test_mismatched_module_arguments_name_the_argument_and_shape():
    module = MSDeformAttn(CFG)
    query, value, ref = _module_inputs(2)
    with pytest.raises(ValueError, match=r"reference_points must have shape \(B=2, Q=6, 2\)"):
        module(query, value, ref[:, :, :, :1], SHAPES)
    with pytest.raises(ValueError, match=r"value must have shape \(B=2, S, C=16\)"):
        module(query, value[..., :8], ref, SHAPES)
    with pytest.raises(ValueError, match=r"key_padding_mask must be bool of shape \(B, S\)"):
        module(query, value, ref, SHAPES, key_padding_mask=torch.zeros(2, 75))
    with pytest.raises(ValueError, match="spatial_shapes has 1 levels, num_levels is 2"):
        module(query, value[:, :15], ref, SHAPES[:1])


# ---------------------------------------------------------------------- benchmark


def test_bench_fields_are_consistent():
    result = bench_deformable_attention(
        repeats=2, num_queries=3, num_heads=2, head_dims=2, num_points=2,
        level_shapes=((3, 4), (2, 2)),
    )  # fmt: skip
    assert (result.batch, result.num_queries, result.num_levels) == (1, 3, 2)
    assert result.fast_ms > 0 and result.reference_ms > 0
    assert math.isclose(result.speedup, result.reference_ms / result.fast_ms)
    assert result.max_abs_diff < 1e-5
    assert result.meets_target == (result.speedup >= 10.0)
    table = format_deformable_bench(result)
    assert "target >= 10x" in table and "3x4, 2x2" in table
