"""The numba kernels of `refine.checks` at the edges: no agents or segments, boxes that
exactly touch the ego (no overlap) or a segment (a crossing), NaN forecasts, the first knot,
and the batched escape tests against the one-plan checks."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.boxes import rect_corners, sat_overlap_centred
from refine import RefineConfig
from refine.agents import AgentKnots
from refine.checks import agent_overlap, boundary_crossing_knots, ego_footprints
from refine.unavoidable import _agent_hits, _boundary_hits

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
        assert _agent_hits(centre, heading, cars, CFG).tolist() == one
        q0 = CENTRE[rng.integers(0, K, 6)] + rng.normal(0, 3, (6, 2))
        seg = (q0, q0 + rng.normal(0, 4, (6, 2)), np.zeros(6, dtype=np.int64))
        fp = rect_corners(centre, L, W, heading)
        expected = [boundary_crossing_knots(fp[e], seg) > 0 for e in range(4)]
        assert _boundary_hits(fp, seg).tolist() == expected
