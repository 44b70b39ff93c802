"""Rows around a collision-free linearisation (`Linearisation.keep_clear` / `hard_clear`,
the escape passes) and the escapes' batched kernels.

Named scene `diamond_riding_beside_the_ego_5mps`: a car turned 45 degrees rides at the
ego's 5 m/s to its right, its nearest corner 0.1 m from the ego's right side. Only the ego's
own side axis separates them (hand numbers: the car reaches 3.2 / sqrt 2 = 2.263 m across,
the ego 0.925 m; along the car's width axis the centres are 2.325 m apart while the two
reach 0.95 + 2.967 / sqrt 2 = 3.048 m: 0.723 m of overlap). The plain rows (the car's four
faces, 0.3 m of margin) ask for 1.023 m more than the linearisation has; the keep-clear
rows take the ego's side face and ask for no more than its 0.1 m.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from refine import RefineConfig, RefineInput
from refine.checks import _overlap_batch, agent_overlap, first_overlaps, footprint_centres
from refine.layout import SOFT_ROW_SCALE
from refine.problem import Linearisation, prepare_sample, relinearise, stopping_tail
from refine.unavoidable import _advance, _first_clear, _integrate, clear_escape
from tests.refine import scenes
from tests.refine.test_unavoidable import (
    car_standing_on_the_ego_plan_5mps,
    queue_gap_at_half_throttle,
)

CFG = RefineConfig()
HALF_W = 0.5 * scenes.EGO_WIDTH_M


def diamond_riding_beside_the_ego_5mps(gap_m: float = 0.1) -> RefineInput:
    """Module docstring; gap_m [m]: the car's corner to the ego's right side."""
    x = HALF_W + sum(scenes.CAR_LW_M) / 2.0 / math.sqrt(2.0) + gap_m
    car = scenes.stopped_agent(x, scenes.EGO_AHEAD_M, yaw=3 * np.pi / 4)
    car["agent_xy"] = scenes._xy(x, scenes.EGO_AHEAD_M + 5.0 * scenes.T_S)[None, None]
    return scenes.straight(5.0, sample_token="diamond_riding_beside_the_ego_5mps", **car)


def _rows_at_the_plan(keep: bool, hard: bool = False, gap_m: float = 0.1):
    """The scene's QP linearised along the plan: (the problem, (S (K-1),) the plan's A z on
    the collision rows [row units], which are active, the prepared sample)."""
    inp = diamond_riding_beside_the_ego_5mps(gap_m)
    prep = prepare_sample(inp, CFG)
    ref = prep.reference
    lin = Linearisation(ref.xy, ref.velocity, True, own_speed=True, keep_clear=keep,
                        hard_clear=hard)  # fmt: skip
    prob = relinearise(prep, lin)
    lay = prob.layout
    z = np.zeros(lay.n)
    z[lay.p], z[lay.v], z[lay.a] = ref.xy.T, ref.velocity.T, ref.accel.T
    rows = lay.rows["collision"]
    az = lay.matvec_A(prob.A_data, z)[rows]
    active = np.isfinite(prob.l[rows])
    return prob, az, active, prep


def test_the_diamond_is_clear_of_the_plan() -> None:
    """The check (SAT over both boxes' axes) finds no overlap at any knot."""
    _, _, _, prep = _rows_at_the_plan(False)
    ref = prep.reference
    centre = footprint_centres(ref.xy, ref.heading, CFG)
    assert agent_overlap(centre, ref.heading, prep.agents, CFG)[0] == 0


def test_plain_rows_ask_for_the_cars_faces() -> None:
    """Without keep_clear the rows take the car's width face: 1.023 m short at every knot."""
    prob, az, active, _ = _rows_at_the_plan(False)
    rows = prob.layout.rows["collision"]
    short = (prob.l[rows] - az)[active] / SOFT_ROW_SCALE
    assert active.sum() == CFG.num_knots - 1
    np.testing.assert_allclose(short, 1.0232, atol=2e-3)


@pytest.mark.parametrize("hard", [False, True])
def test_keep_clear_rows_take_the_egos_side_and_hold_at_the_plan(hard: bool) -> None:
    """keep_clear: each active row is the ego's right side (normal (-1, 0): the car stays at
    x >= its place), met by the plan with no room left (0.1 m < either margin); hard_clear
    also bounds the collision slacks at 0."""
    prob, az, active, _ = _rows_at_the_plan(True, hard)
    lay = prob.layout
    rows = lay.rows["collision"]
    np.testing.assert_allclose(prob.l[rows][active], az[active], atol=1e-9)
    block = lay.A_block(prob.A_data[np.argsort(lay.A_perm)], "collision")
    normal = block[active, :2] / np.linalg.norm(block[active, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(normal, np.tile([-1.0, 0.0], (active.sum(), 1)), atol=1e-12)
    slack = lay.rows["slack"]
    upper = prob.u[slack.start : slack.start + lay.s_coll.size]
    assert (upper == 0.0).all() if hard else np.isinf(upper).all()


def test_hard_rows_use_the_clear_margin() -> None:
    """A car 0.5 m off: the hard rows keep clear_margin_m (0.2 m), the soft ones the 0.3 m
    collision margin: 0.3 and 0.2 m of room at the plan."""
    for hard, room in ((False, 0.2), (True, 0.3)):
        prob, az, active, _ = _rows_at_the_plan(True, hard, gap_m=0.5)
        rows = prob.layout.rows["collision"]
        free = (az - prob.l[rows])[active] / SOFT_ROW_SCALE
        np.testing.assert_allclose(free, room, atol=1e-6)


# --- the escapes' kernels


def test_one_rotation_per_step_is_each_midpoints_own_direction() -> None:
    """`_advance` turns its direction by one rotation per step: the positions of each
    midpoint's own cos / sin (the numpy code before the kernel) to 1e-12 m, speeds past the
    cap and below 0 clipped, turns up to 1 rad."""
    rng = np.random.default_rng(3)
    tau = (np.arange(10) + 0.5) / 10
    for _ in range(500):
        s = rng.uniform(-1.0, 16.0)
        th, lon, lon1 = rng.uniform(-4.0, 4.0), rng.uniform(-6.0, 3.0), rng.uniform(-6.0, 3.0)
        th1 = th + rng.uniform(-1.0, 1.0)
        fine = np.clip(s + 0.1 * tau * (lon + 0.5 * tau * (lon1 - lon)), 0.0, 15.0) * 0.01
        ang = th + tau * (th1 - th)
        want = (fine * np.cos(ang)).sum(), (fine * np.sin(ang)).sum()
        got = _advance(1.0, -2.0, s, th, lon, th1, lon1, 15.0, 0.1)
        np.testing.assert_allclose(np.subtract(got, (1.0, -2.0)), want, atol=1e-12)


@pytest.mark.parametrize("scene", [queue_gap_at_half_throttle, car_standing_on_the_ego_plan_5mps,
                                   diamond_riding_beside_the_ego_5mps])  # fmt: skip
def test_the_escapes_test_stops_at_the_first_overlap(scene) -> None:
    """`first_overlaps` (each escape up to its first overlap) is K exactly for the escapes
    `_overlap_batch` (every knot) finds clear, and the first knot `agent_overlap` finds on
    a growing prefix for the others: of the queue scene's grid most overlap at several knots
    and some at none (half throttle); on the standing car all from knot 0."""
    inp = scene()
    prep = prepare_sample(inp, CFG)
    k = CFG.num_knots
    for grid in (0, 9):
        batch = _integrate(inp, CFG, grid)
        t = np.stack([np.cos(batch.heading), np.sin(batch.heading)], axis=-1)
        centre = batch.xy + CFG.ego_center_ahead_m * t
        full = _overlap_batch(centre, batch.heading, prep.agents, CFG, 0)[0]
        first = first_overlaps(centre, batch.heading, prep.agents, CFG)
        np.testing.assert_array_equal(first < k, full > 0)
        for e in np.flatnonzero(full)[::7]:
            hits = [agent_overlap(centre[e, : j + 1], batch.heading[e, : j + 1], prep.agents,
                                  CFG, first_knot=0)[0] for j in range(k)]  # fmt: skip
            assert first[e] == int(np.flatnonzero(hits)[0])
    if scene is queue_gap_at_half_throttle:
        assert full.max() > 1 and 0 < (full > 0).sum() < full.size
    if scene is car_standing_on_the_ego_plan_5mps:
        assert (first == 0).all()


@pytest.mark.parametrize(("fine", "after_s", "sizes"), [(0, 0.0, [19, 405]),
                                                     (13, 2.0, [19, 405]),
                                                     (13, 0.0, [19, 405, 845])])  # fmt: skip
def test_the_fine_grid_is_tried_when_an_escape_came_late(monkeypatch, fine, after_s, sizes):
    """A car on the ego: no escape clears it, every one is hit at knot 0. The named escapes
    and the grid are tried (19 and 405 escapes); the fine grid (845 at 13) only when some
    escape stayed clear for escape_fine_after_s: never by default (2 s), always at 0 s."""
    import refine.unavoidable as unavoidable

    seen: list[int] = []

    def counting(batch, *args):
        seen.append(batch.index.size)
        return _first_clear(batch, *args)

    monkeypatch.setattr(unavoidable, "_first_clear", counting)
    cfg = dataclasses.replace(CFG, escape_grid_fine=fine, escape_fine_after_s=after_s)
    inp = car_standing_on_the_ego_plan_5mps()
    assert clear_escape(inp, prepare_sample(inp, cfg).agents, cfg) is None
    assert seen == sizes


# --- the stopping tail of an escape's linearisation


@pytest.mark.parametrize(
    ("speed", "turning", "first"),
    [
        ([5.0, 3.0, 1.0, 0.5, 0.0, 0.0], None, 2),  # braking: frozen from the first slow knot
        ([5.0, 3.0, 1.0, 0.5, 0.0, 0.0], [False] * 6, 2),  # a straight escape: the same
        ([0.2, 0.3, 0.4, 0.6, 0.8, 0.9], None, 1),  # creeping: frozen throughout
        ([0.2, 0.3, 0.4, 0.6, 0.8, 0.9], [False] + [True] * 5, 6),  # a creeping turn: never
        ([0.2, 0.3, 0.4, 0.6, 0.8, 0.9], [False, True, True, False, False, False], 3),
    ],
)
def test_an_escape_is_frozen_only_after_its_last_turn(speed, turning, first) -> None:
    """`stopping_tail`: the final knots slower than stop_freeze_speed_mps (1.5 m/s) keep the
    heading of the knot before them with a zero cone; with `turning` (an escape, whose turns
    meet the limits at its speeds) only those after its last turn."""
    heading = np.linspace(0.0, 0.5, 6)
    turn = None if turning is None else np.array(turning)
    out, cone = stopping_tail(heading, np.array(speed), CFG, -1.0, turn)
    assert (cone[first:] == 0.0).all() and (cone[:first] == CFG.max_heading_deviation_rad).all()
    want = -1.0 if first == 1 else heading[first - 1]
    np.testing.assert_array_equal(out[first:], want)
    np.testing.assert_array_equal(out[:first], heading[:first])
