"""The numba kernels of `refine.checks` at the edges: no agents or segments, boxes that
exactly touch the ego (no overlap) or a segment (a crossing), NaN forecasts, the first knot,
the batched escape tests against the one-plan checks; and the footprint and slack-settling
kernels bit for bit against the numpy they replace."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.boxes import rect_corners, sat_overlap_centred
from refine import RefineConfig
from refine.agents import AgentKnots
from refine.checks import (
    agent_overlap,
    boundary_crossing_knots,
    ego_footprints,
    first_overlaps,
    footprint_centres,
)
from refine.layout import SOFT_ROW_SCALE
from refine.passes import _settled, settle_slacks
from refine.problem import RefineProblem, build_problem
from refine.unavoidable import _boundary_hits
from tests.refine import scenes

CFG = RefineConfig()
K = CFG.num_knots
L, W = CFG.ego_length_m, CFG.ego_width_m
XY = np.stack([np.linspace(0.0, 15.0, K), np.zeros(K)], axis=1)  # along +x
HEADING = np.zeros(K)  # cos 1, sin 0 exactly: touching is exact
CENTRE = XY + np.array([CFG.ego_center_ahead_m, 0.0])


def one_car(
    offset: np.ndarray, yaw: float = 0.0, valid: bool = True, centre: np.ndarray = CENTRE
) -> AgentKnots:
    """A 2 m x 1 m car at `offset` [m] from the footprint centres (K, 2) at every knot."""
    return AgentKnots(
        (centre + offset)[None, None], np.full((1, 1, K), yaw), np.array([[1.0, 0.5]]),
        np.full((1, 1, K), valid), np.ones((1, 1), dtype=bool),
    )  # fmt: skip


def test_no_agents_and_no_segments() -> None:
    for a, m in ((0, 3), (2, 0)):
        agents = AgentKnots(np.zeros((a, m, K, 2)), np.zeros((a, m, K)), np.ones((a, 2)),
                            np.ones((a, m, K), bool), np.ones((a, m), bool))  # fmt: skip
        knots, depth, pairs = agent_overlap(CENTRE, HEADING, agents, CFG)
        assert (knots, depth, pairs.shape, pairs.dtype) == (0, 0.0, (a, m), np.bool_)
    empty = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    assert boundary_crossing_knots(ego_footprints(XY, HEADING, CFG), empty) == 0


@pytest.mark.parametrize("gap", [0.0, -1e-9, 1e-9])
def test_a_touching_box_does_not_overlap(gap: float) -> None:
    """Depth exactly 0 (a footprint at the origin) is no overlap; a nanometre into the ego
    is, with that depth."""
    offset, centre = np.array([L / 2 + 1.0 + gap, 0.0]), np.zeros((K, 2))
    knots, depth, pairs = agent_overlap(centre, HEADING, one_car(offset, centre=centre), CFG)
    sat = sat_overlap_centred(centre, HEADING, np.array([L / 2, W / 2]), centre + offset,
                              HEADING, np.array([1.0, 0.5]))  # fmt: skip
    if gap == 0.0:
        assert (sat == 0.0).all()  # exactly touching
    if gap < 0:
        assert (knots, depth, pairs.tolist()) == (K - 1, float(sat.max()), [[True]])
    else:
        assert (knots, depth, pairs.tolist()) == (0, 0.0, [[False]])


def test_nan_invalid_and_first_knot() -> None:
    car = one_car(np.zeros(2))
    assert agent_overlap(CENTRE, HEADING, car, CFG)[0] == K - 1  # knots 1..K-1
    assert agent_overlap(CENTRE, HEADING, car, CFG, first_knot=0)[0] == K
    assert agent_overlap(CENTRE, HEADING, one_car(np.zeros(2), valid=False), CFG)[0] == 0
    for bad in (one_car(np.full(2, np.nan)), one_car(np.zeros(2), yaw=np.nan)):
        assert agent_overlap(CENTRE, HEADING, bad, CFG)[:2] == (0, 0.0)


def test_a_segment_on_the_footprint_edge_crosses() -> None:
    fp = ego_footprints(XY, HEADING, CFG)
    for off, crossing in ((0.0, K - 1), (1e-9, 0)):
        y = W / 2 + off
        seg = (np.array([[-5.0, y]]), np.array([[30.0, y]]), np.zeros(1, dtype=np.int64))
        assert boundary_crossing_knots(fp, seg) == crossing
        assert _boundary_hits(np.stack([fp, fp]), seg).tolist() == [crossing > 0] * 2


def test_the_batched_escape_tests_match_one_plan_at_a_time() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        heading = HEADING[None] + rng.normal(0.0, 0.3, (4, 1))
        xy = XY[None] + rng.normal(0.0, 2.0, (4, 1, 2))
        t = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        centre = xy + CFG.ego_center_ahead_m * t
        cars = AgentKnots(CENTRE[None, None] + rng.normal(0, 3, (3, 2, 1, 2)),
                          rng.uniform(-3, 3, (3, 2, K)), rng.uniform(0.3, 2, (3, 2)),
                          rng.random((3, 2, K)) < 0.9, np.ones((3, 2), bool))  # fmt: skip
        one = [agent_overlap(centre[e], heading[e], cars, CFG, first_knot=0)[0] > 0
               for e in range(4)]  # fmt: skip
        assert (first_overlaps(centre, heading, cars, CFG) < K).tolist() == one
        q0 = CENTRE[rng.integers(0, K, 6)] + rng.normal(0, 3, (6, 2))
        seg = (q0, q0 + rng.normal(0, 4, (6, 2)), np.zeros(6, dtype=np.int64))
        fp = rect_corners(centre, L, W, heading)
        expected = [boundary_crossing_knots(fp[e], seg) > 0 for e in range(4)]
        assert _boundary_hits(fp, seg).tolist() == expected


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal shapes and values, NaN where NaN, the same sign of every zero."""
    return a.shape == b.shape and bool(
        np.array_equal(a, b, equal_nan=True) and (np.signbit(a) == np.signbit(b)).all()
    )


def test_footprints_are_rect_corners_bit_for_bit() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        xy = rng.normal(0.0, 30.0, (K, 2))
        heading = rng.uniform(-4.0, 4.0, K)
        heading[rng.integers(0, K, 3)] = [np.nan, 0.0, np.pi]
        xy[rng.integers(0, K)] = np.nan
        t = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        centre = xy + CFG.ego_center_ahead_m * t
        assert same_bits(footprint_centres(xy, heading, CFG), centre)
        assert same_bits(ego_footprints(xy, heading, CFG), rect_corners(centre, L, W, heading))


def numpy_settle(prob: RefineProblem, z: np.ndarray) -> tuple[np.ndarray, float]:
    """What `settle_slacks` and the hard-row check of `check_pass` computed with numpy."""
    lay = prob.layout
    z[lay.s_coll] = np.maximum(z[lay.s_coll], 0.0)
    z[lay.s_bnd] = np.maximum(z[lay.s_bnd], 0.0)
    az = lay.matvec_A(prob.A_data, z)
    for family, slack in (("collision", lay.s_coll), ("boundary", lay.s_bnd)):
        rows = lay.rows[family]
        if slack.size:
            short = (prob.l[rows] - az[rows]).reshape(slack.shape[0], -1, slack.shape[1])
            z[slack] += np.maximum((short / SOFT_ROW_SCALE).max(axis=1), 0.0)
    hard = np.maximum(np.maximum(prob.l - az, az - prob.u), 0.0)[lay.hard_rows]
    return az, float(hard.max(initial=0.0)) if np.isfinite(hard).all() else float("inf")


@pytest.mark.parametrize("slots", [10, 0])
def test_settle_slacks_is_the_numpy_bit_for_bit(slots: int) -> None:
    """A car ahead and curbs both sides (collision and boundary rows active), answers off by
    up to 1 m, negative and -0.0 slacks, a NaN: the same A z, slacks and hard-row violation."""
    curbs = np.array([[[-2.0, -10.0], [-2.0, 50.0]], [[2.0, -10.0], [2.0, 50.0]]])
    inp = scenes.straight(5.0, boundaries_xy=curbs, **scenes.stopped_agent(0.5, 12.0))
    prob = build_problem(inp, RefineConfig(collision_slots=slots))
    lay = prob.layout
    assert np.isfinite(prob.l[lay.rows["boundary"]]).any()
    assert slots == 0 or np.isfinite(prob.l[lay.rows["collision"]]).any()
    slacks = np.concatenate([lay.s_coll.ravel(), lay.s_bnd.ravel()])
    rng = np.random.default_rng(3)
    for i in range(30):
        z = rng.normal(0.0, 10.0 ** rng.uniform(-6, 0), lay.n)
        z[rng.choice(slacks, 5)] = -0.0
        if i == 0:
            z[lay.p[0, 3]] = np.nan
        want_z, got_z = z.copy(), z.copy()
        want_az, want_worst = numpy_settle(prob, want_z)
        assert same_bits(settle_slacks(prob, got_z), want_az)
        assert same_bits(got_z, want_z)
        got_z = z.copy()
        got_az, got_worst = _settled(prob, got_z)
        assert same_bits(got_az, want_az) and same_bits(got_z, want_z)
        assert got_worst == want_worst == prob.max_hard_row_violation(got_z)
