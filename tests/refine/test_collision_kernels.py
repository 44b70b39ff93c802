"""The numba kernels of `refine.collision_rows` / `refine.agents` keep numpy's semantics:
first index on ties and NaN (argmax / argmin), stable-argsort order, empty agent sets, the
knot interpolation of the forecasts (NaN steps, missing current poses, wrapped yaws)."""

from __future__ import annotations

import numpy as np

from refine import RefineConfig
from refine.agents import AgentKnots, _nearest, agent_knots, select_slots, wrap_angle
from refine.collision_rows import _argmax, fill_collision_rows
from refine.inputs import RefineInput
from refine.layout import SOFT_ROW_SCALE, layout_for

CFG = RefineConfig()


def test_argmax_argmin_ties_and_nan() -> None:
    """`_argmax` of v[:n] and of -v[:n] return `np.argmax` / `np.argmin` on ties, infs and
    NaN (n = 4: the agent's faces, 8: the ego's as well)."""
    rng = np.random.default_rng(0)
    pool = np.array([-1.0, 0.0, -0.0, 1.0, np.inf, -np.inf, np.nan])
    for _ in range(2000):
        v = rng.choice(pool, 8)
        for n in (4, 8):
            assert _argmax(v, n) == np.argmax(v[:n])
            assert _argmax(-v, n) == np.argmin(v[:n])


def test_nearest_is_a_stable_argsort_prefix() -> None:
    """`_nearest` gives the finite entries of a stable argsort, at most `count` of them."""
    rng = np.random.default_rng(1)
    for _ in range(500):
        d = rng.choice(np.array([0.0, -0.0, 1.0, 2.0, -3.0, np.inf]), rng.integers(0, 12))
        count = int(rng.integers(0, 14))
        order = np.argsort(d, kind="stable")[:count]
        np.testing.assert_array_equal(_nearest(d, count), order[d[order] < np.inf])


def test_no_agents() -> None:
    """No agents: every slot empty, every collision row inactive with its default entries."""
    k, s = CFG.num_knots, CFG.collision_slots
    agents = AgentKnots(np.zeros((0, 2, k, 2)), np.zeros((0, 2, k)), np.zeros((0, 2)),
                        np.zeros((0, 2, k), bool), np.zeros((0, 2), bool))  # fmt: skip
    slot_agent, slot_mode = select_slots(agents, np.zeros((k, 2)), CFG)
    assert slot_agent.dtype == slot_mode.dtype == np.int64
    assert (slot_agent == -1).all() and (slot_mode == -1).all()
    layout = layout_for(k, s, CFG.boundary_rows_per_side)
    coo = np.full(layout.A_perm.shape[0], 7.0)
    l, u = np.zeros(layout.m), np.zeros(layout.m)  # noqa: E741
    slot_agent, slot_mode = np.arange(s), np.zeros(s, np.int64)
    xy, heading = np.zeros((k, 2)), np.full(k, np.pi / 2)
    active = fill_collision_rows(coo, l, u, layout, agents, slot_agent, slot_mode, xy, heading, CFG)
    assert active.shape == (s, k) and not active.any()
    entries = np.tile([SOFT_ROW_SCALE, 0.0, SOFT_ROW_SCALE], (s * (k - 1), 1))
    np.testing.assert_array_equal(layout.A_block(coo, "collision"), entries)
    rows = layout.rows["collision"]
    assert (l[rows] == -np.inf).all() and (u[rows] == np.inf).all()


def _numpy_knots(inp: RefineInput, cfg: RefineConfig) -> tuple[np.ndarray, ...]:
    """`agent_knots` in numpy: center, yaw, valid, considered from the (K, T + 1) weights."""
    xy, yaw = inp.agent_xy, inp.agent_yaw_rad
    a, m, t = yaw.shape
    if inp.agent_current_xy is not None:
        c0 = np.broadcast_to(inp.agent_current_xy[:, None, None], (a, m, 1, 2))
    else:
        c0 = 2.0 * xy[:, :, :1] - xy[:, :, 1:2] if t >= 2 else xy[:, :, :1]
    cur_yaw = inp.agent_current_yaw_rad
    y0 = yaw[:, :, :1] if cur_yaw is None else np.broadcast_to(cur_yaw[:, None, None], (a, m, 1))
    cx, cy = np.concatenate([c0, xy], axis=2), np.concatenate([y0, yaw], axis=2)
    bad = ~(np.isfinite(cx).all(-1) & np.isfinite(cy))
    cx, cy = np.where(bad[..., None], 0.0, cx), np.where(bad, 0.0, cy)
    tk = np.arange(cfg.num_knots) * cfg.knot_dt_s / cfg.plan_dt_s
    i0 = np.minimum(np.floor(tk + 1e-9).astype(np.int64), t - 1)
    frac = tk - i0
    weights = np.zeros((cfg.num_knots, t + 1))
    weights[np.arange(cfg.num_knots), i0] = 1.0 - frac
    weights[np.arange(cfg.num_knots), i0 + 1] = frac
    size_ok = np.isfinite(inp.agent_size_lw_m).all(-1)[:, None, None]
    valid = (bad.astype(float) @ (weights > 0).T == 0) & size_ok
    lo, hi = cy[:, :, i0], cy[:, :, i0 + 1]
    heading = np.where(valid, lo + frac * wrap_angle(hi - lo), 0.0)
    center = np.where(valid[..., None], weights @ cx, 0.0)
    scores = np.where(np.isfinite(inp.agent_scores), inp.agent_scores, -np.inf)
    rank = np.argsort(np.argsort(-scores, axis=1, kind="stable"), axis=1, kind="stable")
    considered = (scores >= cfg.agent_score_threshold) & (rank < cfg.max_modes)
    return center, heading, valid, considered


def test_agent_knots_match_numpy() -> None:
    """The knot kernel matches the numpy statement: NaN / inf steps, sizes and scores, tied
    scores over more modes than max_modes, no current pose, T = 1, A = 0, yaws past +-pi."""
    rng = np.random.default_rng(2)
    cfgs = (CFG, RefineConfig(max_modes=2))
    for case in range(300):
        a, m, t = int(rng.integers(0, 4)), int(rng.integers(1, 10)), int(rng.integers(1, 7))
        xy = rng.normal(0.0, 30.0, (a, m, t, 2))
        xy[rng.random((a, m, t)) < 0.1, int(rng.integers(0, 2))] = np.nan
        yaw = rng.uniform(-8.0, 8.0, (a, m, t))
        yaw[rng.random((a, m, t)) < 0.05] = rng.choice([np.nan, np.inf])
        size = rng.uniform(-5.0, 5.0, (a, 2))
        size[rng.random((a, 2)) < 0.1] = np.nan
        scores = rng.choice(np.array([0.05, 0.1, 0.3, 0.3, np.nan, np.inf, -np.inf]), (a, m))
        inp = RefineInput(
            plan_xy=np.zeros((t, 2)),
            ego_velocity_mps=np.zeros(2),
            agent_xy=xy,
            agent_yaw_rad=yaw,
            agent_size_lw_m=size,
            agent_scores=scores,
            agent_current_xy=rng.normal(0.0, 3.0, (a, 2)) if case % 2 else None,
            agent_current_yaw_rad=rng.uniform(-4.0, 4.0, a) if case % 3 else None,
        )
        for cfg in cfgs:
            got = agent_knots(inp, cfg)
            center, heading, valid, considered = _numpy_knots(inp, cfg)
            np.testing.assert_allclose(
                got.center, center, rtol=0.0, atol=1e-12
            )  # BLAS may not fuse
            np.testing.assert_allclose(got.yaw, heading, rtol=0.0, atol=1e-12)
            np.testing.assert_array_equal(got.valid, valid)
            np.testing.assert_array_equal(got.considered, considered)
            half = np.where(np.isfinite(size), 0.5 * np.abs(size), 0.0)
            np.testing.assert_array_equal(got.half_lw, half)
