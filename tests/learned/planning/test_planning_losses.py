"""Planning losses on named scenes worked out by hand: L1, (CA-)collision, boundary, direction,
masks, empty scenes and gradients."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from learned.planning.planning_losses import (
    PlanningLossConfig,
    boundary_loss,
    ca_collision_loss,
    direction_loss,
    gt_scene_for_losses,
    plan_l1_loss,
    planning_loss,
    vad_collision_loss,
)
from ppad_opt.data.batch import Batch
from ppad_opt.types import Command, DetectionClass, MapClass
from tests.learned.synthetic_batch import synthetic_batch

T = 6
CFG = PlanningLossConfig()
CAR, PEDESTRIAN = int(DetectionClass.CAR), int(DetectionClass.PEDESTRIAN)


def make_batch(b: int = 1, a: int = 2, m: int = 2, n: int = 20, **fields: torch.Tensor) -> Batch:
    """A Batch of zeros / padding (no agents, no map, all ego steps valid, command STRAIGHT),
    then `fields`."""
    fields.setdefault("command", torch.full((b,), int(Command.STRAIGHT)))
    return synthetic_batch(b=b, a=a, m=m, n=n, t=T, **fields)


def straight_plan(step_m: float = 1.0, heading_deg: float = 90.0) -> torch.Tensor:
    """(1, T, 2) [m] waypoints at step_m per step along heading_deg (90 = forward, +y)."""
    h = math.radians(heading_deg)
    k = torch.arange(1, T + 1, dtype=torch.float32)[:, None]
    return (k * step_m * torch.tensor([math.cos(h), math.sin(h)]))[None]


def one_agent(rel_xy: tuple[float, float], plan: torch.Tensor, modes: int = 1) -> torch.Tensor:
    """(1, 1, modes, T, 2): an agent at a fixed offset from every ego waypoint."""
    return (plan + torch.tensor(rel_xy))[:, None, None].expand(1, 1, modes, T, 2).clone()


def collision(plan, traj, logits=None, scores=None, labels=None, cfg=CFG, fn=ca_collision_loss):
    a, k = traj.shape[1:3]
    logits = torch.zeros(1, a, k) if logits is None else logits
    scores = torch.ones(1, a) if scores is None else scores
    labels = torch.full((1, a), CAR) if labels is None else labels
    return fn(plan, traj, logits, scores, labels, cfg)


def line(x0: float, y0: float, dx: float, dy: float, n: int = 20) -> torch.Tensor:
    """(n, 2) points (x0, y0) + i (dx, dy)."""
    i = torch.arange(n, dtype=torch.float32)[:, None]
    return torch.tensor([x0, y0]) + i * torch.tensor([dx, dy])


def one_element(points: torch.Tensor, cls: MapClass, score: float = 1.0):
    return points[None, None], torch.tensor([[int(cls)]]), torch.tensor([[score]])


# ----------------------------------------------------------------------------- plan L1


def test_perfect_plan_zero_l1():
    gt = torch.tensor([[[0.1, 1.0], [0.3, 2.1], [0.6, 3.3], [1.0, 4.6], [1.5, 6.0], [2.1, 7.5]]])
    batch = make_batch(ego_fut_xy=gt, command=torch.tensor([int(Command.LEFT)]))
    offsets = torch.full((1, 3, T, 2), 9.0)  # the other commands are far off and ignored
    offsets[0, Command.LEFT] = torch.diff(gt[0], dim=0, prepend=torch.zeros(1, 2))
    assert plan_l1_loss(offsets, batch).item() == pytest.approx(0.0, abs=1e-6)


def test_plan_l1_is_the_mean_over_supervised_offset_coordinates():
    batch = make_batch(ego_fut_xy=straight_plan())
    offsets = torch.tensor([0.0, 1.0]).repeat(1, 3, T, 1)
    offsets[0, Command.STRAIGHT, 2, 0] = 0.3
    assert plan_l1_loss(offsets, batch).item() == pytest.approx(0.3 / 12)
    # step 4 invalid: offsets 4 (its end) and 5 (its start) are masked, whatever their error
    valid = torch.tensor([[True, True, True, True, False, True]])
    offsets[0, Command.STRAIGHT, 4:] = 50.0
    masked = dataclasses.replace(batch, ego_fut_valid=valid)
    assert plan_l1_loss(offsets, masked).item() == pytest.approx(0.3 / 8)


# ----------------------------------------------------------------------------- collision

LEAD_PER_AXIS = (max(0.0, 1.5 - 0.0) + max(0.0, 3.0 - 0.5)) / 2  # (x, y) penalties, mean


@pytest.mark.parametrize("fn", [ca_collision_loss, vad_collision_loss])
def test_lead_car_0p5m_ahead_collision(fn):
    plan = straight_plan()
    loss = collision(plan, one_agent((0.0, 0.5), plan), fn=fn)
    assert loss.item() == pytest.approx(LEAD_PER_AXIS)  # (1.5 + 2.5) / 2 = 2.0 per step


@pytest.mark.parametrize(
    ("rel", "score", "label"),
    [
        ((0.0, 4.0), 1.0, CAR),  # agent_4m_away_ignored (beyond 3 m)
        ((2.9, 2.9), 1.0, CAR),  # 4.1 m diagonally
        ((0.0, 0.5), 0.4, CAR),  # detection score below 0.5
        ((0.0, 0.5), 1.0, PEDESTRIAN),  # not a vehicle
        ((0.0, 0.5), 1.0, -1),  # padding
    ],
)
def test_agents_ignored_by_vad_filters(rel, score, label):
    plan = straight_plan()
    traj = one_agent(rel, plan)
    loss = collision(plan, traj, scores=torch.tensor([[score]]), labels=torch.tensor([[label]]))
    assert loss.item() == 0.0


def test_nearest_agent_taken_separately_in_x_and_in_y():
    plan = straight_plan()
    traj = torch.cat([one_agent((1.0, 0.5), plan), one_agent((0.2, 2.8), plan)], dim=1)
    # x: the agent 0.2 m aside (1.5 - 0.2); y: the agent 0.5 m ahead (3.0 - 0.5)
    assert collision(plan, traj).item() == pytest.approx((1.3 + 2.5) / 2)


def test_ca_weights_each_mode_by_its_confidence():
    plan = straight_plan()
    traj = torch.cat([one_agent((0.0, 0.5), plan), one_agent((10.0, 0.0), plan)], dim=2)
    confident = torch.tensor([[[0.9, 0.1]]]).log()  # softmax = (0.9, 0.1); mode 0 collides
    unsure = torch.tensor([[[0.1, 0.9]]]).log()
    assert collision(plan, traj, confident).item() == pytest.approx(0.9 * LEAD_PER_AXIS)
    assert collision(plan, traj, unsure).item() == pytest.approx(0.1 * LEAD_PER_AXIS)
    # VAD: the best-scoring mode only, unweighted
    vad = vad_collision_loss
    assert collision(plan, traj, confident, fn=vad).item() == pytest.approx(LEAD_PER_AXIS)
    assert collision(plan, traj, unsure, fn=vad).item() == 0.0
    args = (plan, traj, confident, torch.ones(1, 1), torch.full((1, 1), CAR), CFG)
    absent = torch.zeros(1, 1, 2, T, dtype=torch.bool)
    absent[0, 0, 1] = True  # only the clear mode exists
    assert vad(*args, agent_step_valid=absent).item() == 0.0


def test_ca_confidence_gets_a_gradient_unless_detached():
    plan = straight_plan().requires_grad_()
    fixed = plan.detach()
    traj = torch.cat([one_agent((0.0, 0.5), fixed), one_agent((10.0, 0.0), fixed)], dim=2)
    logits = torch.zeros(1, 1, 2, requires_grad=True)
    collision(plan, traj, logits).backward()
    assert logits.grad[0, 0, 0] > 0 > logits.grad[0, 0, 1]  # lower the colliding mode
    assert plan.grad.abs().sum() > 0
    logits.grad = None
    collision(plan, traj, logits, cfg=PlanningLossConfig(detach_confidence=True)).backward()
    assert logits.grad is None


def test_agent_positions_get_a_gradient_unless_perception_is_detached():
    plan = straight_plan().requires_grad_()
    traj = one_agent((0.3, 0.5), plan.detach()).requires_grad_()
    collision(plan, traj).backward()
    assert traj.grad.abs().sum() > 0
    traj.grad = None
    collision(plan, traj, cfg=PlanningLossConfig(detach_perception=True)).backward()
    assert traj.grad is None


def test_collision_masks_ego_and_agent_steps():
    plan = straight_plan()
    traj = one_agent((0.0, 0.5), plan)
    traj[0, 0, 0, 3:] += 20.0  # the agent is clear from step 3 on
    args = (plan, traj, torch.zeros(1, 1, 1), torch.ones(1, 1), torch.full((1, 1), CAR), CFG)
    first_three = torch.tensor([[True] * 3 + [False] * 3])
    assert ca_collision_loss(*args).item() == pytest.approx(LEAD_PER_AXIS / 2)
    assert ca_collision_loss(*args, step_valid=first_three).item() == pytest.approx(LEAD_PER_AXIS)
    gone = ca_collision_loss(*args, agent_step_valid=~first_three[:, None, None])
    assert gone.item() == 0.0


# ----------------------------------------------------------------------------- boundary


def test_plan_parallel_to_boundary_at_0p4m():
    pts, lab, score = one_element(line(0.4, 0.0, 0.0, 1.0), MapClass.BOUNDARY)  # x = 0.4
    assert boundary_loss(straight_plan(), pts, lab, score, CFG).item() == pytest.approx(0.6)


def test_boundary_crossed_at_step_3_zeroes_steps_3_on():
    pts, lab, score = one_element(line(-5.0, 3.5, 0.5, 0.0), MapClass.BOUNDARY)  # y = 3.5
    # waypoints y = 1..6: step 2 (y 3) is 0.5 m before it, step 3 (y 3 -> 4) crosses it
    loss = boundary_loss(straight_plan(), pts, lab, score, CFG)
    assert loss.item() == pytest.approx(0.5 / T)  # without the rule: (0.5 + 0.5) / T


@pytest.mark.parametrize(("cls", "score"), [(MapClass.DIVIDER, 1.0), (MapClass.BOUNDARY, 0.4)])
def test_boundary_ignores_other_classes_and_low_scores(cls, score):
    pts, lab, sc = one_element(line(0.4, 0.0, 0.0, 1.0), cls, score)
    assert boundary_loss(straight_plan(), pts, lab, sc, CFG).item() == 0.0


# ----------------------------------------------------------------------------- direction


@pytest.mark.parametrize(
    ("heading_deg", "step_m", "expected"),
    [
        (90.0, 0.5, 0.0),  # along the divider
        (60.0, 0.5, math.pi / 6),  # 30 degrees off
        (210.0, 0.3, math.pi / 3),  # 120 degrees off wraps to 60 (lanes are undirected)
        (270.0, 0.5, 0.0),  # against the divider's point order: 180 degrees costs nothing
    ],
)
def test_direction_along_and_across_a_straight_divider(heading_deg, step_m, expected):
    pts, lab, score = one_element(line(0.0, -10.0, 0.0, 1.0), MapClass.DIVIDER)  # x = 0
    plan = straight_plan(step_m, heading_deg)
    loss = direction_loss(plan, pts, lab, score, CFG)
    assert loss.item() == pytest.approx(expected, abs=1e-5)


def test_direction_zero_for_static_plan_and_far_divider_with_finite_gradients():
    pts, lab, score = one_element(line(0.0, -10.0, 0.0, 1.0), MapClass.DIVIDER)
    static = torch.zeros(1, T, 2, requires_grad=True)  # on a divider point, no motion
    loss = direction_loss(static, pts, lab, score, CFG)
    loss.backward()
    assert loss.item() == 0.0 and torch.isfinite(static.grad).all()
    far = straight_plan(0.5, 60.0) + torch.tensor([5.0, 0.0])  # > 2 m from the divider
    assert direction_loss(far, pts, lab, score, CFG).item() == 0.0


# ----------------------------------------------------------------------------- planning_loss


def _offsets(plan: torch.Tensor) -> torch.Tensor:
    """(1, 3, T, 2) offsets whose STRAIGHT mode cumulates to `plan`, requiring grad."""
    off = torch.zeros(1, 3, T, 2)
    off[0, Command.STRAIGHT] = torch.diff(plan[0], dim=0, prepend=torch.zeros(1, 2))
    return off.requires_grad_()


def _scene_batch() -> Batch:
    """Ego drives straight at 1 m/step = its GT; a car 0.5 m ahead for steps 0-2, then its
    future is not annotated (zeros at the origin there); a padding slot; a boundary at
    x = 0.4 and a divider along x = -1.5."""
    plan = straight_plan()
    fut = torch.zeros(1, 2, T, 2)
    fut[0, 0, :3] = plan[0, :3] + torch.tensor([0.0, 0.5])
    fut_ok = torch.zeros(1, 2, T, dtype=torch.bool)
    fut_ok[0, 0, :3] = True
    points = torch.stack([line(0.4, 0.0, 0.0, 1.0), line(-1.5, 0.0, 0.0, 1.0)])[None]
    return make_batch(
        ego_fut_xy=plan,
        agent_label=torch.tensor([[CAR, -1]]),
        agent_valid=torch.tensor([[True, False]]),
        agent_fut_xy=fut,
        agent_fut_valid=fut_ok,
        map_points=points,
        map_label=torch.tensor([[int(MapClass.BOUNDARY), int(MapClass.DIVIDER)]]),
        map_valid=torch.tensor([[True, True]]),
    )


@pytest.mark.parametrize("use_ca", [True, False])
def test_planning_loss_on_the_gt_scene(use_ca):
    batch = _scene_batch()
    offsets = _offsets(straight_plan())
    cfg = PlanningLossConfig(use_ca_collision=use_ca, boundary_weight=2.0)
    terms = planning_loss(offsets, **gt_scene_for_losses(batch)._asdict(), batch=batch, cfg=cfg)
    assert set(terms) == {"plan_l1", "plan_collision", "plan_boundary", "plan_direction"}
    assert terms["plan_l1"].item() == pytest.approx(0.0, abs=1e-6)
    assert terms["plan_collision"].item() == pytest.approx(LEAD_PER_AXIS / 2)  # 3 of 6 steps
    assert terms["plan_boundary"].item() == pytest.approx(2.0 * 0.6)
    assert terms["plan_direction"].item() == pytest.approx(0.0, abs=1e-6)
    sum(terms.values()).backward()
    assert offsets.grad[0, Command.STRAIGHT].abs().sum() > 0
    assert offsets.grad[0, Command.LEFT].abs().sum() == 0  # only the GT command is constrained


def test_invalid_gt_steps_never_contribute():
    batch = dataclasses.replace(
        _scene_batch(), ego_fut_valid=torch.tensor([[False] * 3 + [True] * 3])
    )
    offsets = _offsets(straight_plan())
    terms = planning_loss(offsets, **gt_scene_for_losses(batch)._asdict(), batch=batch, cfg=CFG)
    assert terms["plan_collision"].item() == 0.0  # the car exists on the masked steps only
    assert terms["plan_boundary"].item() == pytest.approx(0.6)


@pytest.mark.parametrize(("a", "m"), [(0, 0), (3, 4)])
def test_empty_scene_gives_zero_with_a_graph(a, m):
    batch = make_batch(a=a, m=m, ego_fut_xy=straight_plan())
    offsets = _offsets(straight_plan() + 0.1)
    terms = planning_loss(offsets, **gt_scene_for_losses(batch)._asdict(), batch=batch, cfg=CFG)
    for name in ("plan_collision", "plan_boundary", "plan_direction"):
        assert terms[name].item() == 0.0 and terms[name].requires_grad, name
    sum(terms.values()).backward()
    assert torch.isfinite(offsets.grad).all() and offsets.grad.abs().sum() > 0


def test_degenerate_geometry_gives_finite_values_and_gradients():
    """Ego exactly on agents and map points, a repeated map point, a zero-length plan."""
    plan = torch.zeros(1, T, 2, requires_grad=True)
    traj = torch.zeros(1, 1, 2, T, 2, requires_grad=True)
    pts = torch.zeros(1, 2, 20, 2, requires_grad=True)
    labels = torch.tensor([[int(MapClass.BOUNDARY), int(MapClass.DIVIDER)]])
    scores = torch.ones(1, 2)
    logits = torch.zeros(1, 1, 2, requires_grad=True)
    total = (
        collision(plan, traj, logits)
        + boundary_loss(plan, pts, labels, scores, CFG)
        + direction_loss(plan, pts, labels, scores, CFG)
    )
    total.backward()
    assert torch.isfinite(total)
    for g in (plan.grad, traj.grad, pts.grad, logits.grad):
        assert g is not None and torch.isfinite(g).all()


def test_config_is_validated_and_bad_shapes_are_named():
    with pytest.raises(ValueError, match="direction_weight"):
        PlanningLossConfig(direction_weight=-1.0)
    with pytest.raises(ValueError, match="boundary_class"):
        PlanningLossConfig(boundary_class=7)
    with pytest.raises(ValueError, match="agent_mode_logits"):
        collision(straight_plan(), torch.zeros(1, 2, 3, T, 2), logits=torch.zeros(1, 2))
    with pytest.raises(ValueError, match="ego_offsets"):
        plan_l1_loss(torch.zeros(1, 2, T, 2), make_batch())


def test_the_noisy_branch_is_constrained_where_it_goes():
    """With ego_start_xy the constraint terms see start + offset, the L1 term the offsets:
    the starts the offsets cumulate to give the default terms; starts 0.2 m nearer the
    boundary at x = 0.4 (0.2 m left of it) raise the boundary term from 0.6 to 0.8 and leave
    the L1 term at 0 (the offsets still match the GT's)."""
    batch = _scene_batch()
    offsets = _offsets(straight_plan())
    scene = gt_scene_for_losses(batch)._asdict()
    base = planning_loss(offsets, **scene, batch=batch, cfg=CFG)
    start = (offsets.cumsum(dim=2) - offsets).detach()  # where each step starts
    same = planning_loss(offsets, **scene, batch=batch, cfg=CFG, ego_start_xy=start)
    for name, value in base.items():
        assert same[name].item() == pytest.approx(value.item(), abs=1e-6), name
    nearer = start + torch.tensor([0.2, 0.0])
    moved = planning_loss(offsets, **scene, batch=batch, cfg=CFG, ego_start_xy=nearer)
    assert moved["plan_boundary"].item() == pytest.approx(0.8)
    assert moved["plan_l1"].item() == pytest.approx(0.0, abs=1e-6)
    moved["plan_boundary"].backward()
    assert offsets.grad[0, Command.STRAIGHT].abs().sum() > 0
    with pytest.raises(ValueError, match="ego_start_xy: expected shape"):
        planning_loss(offsets, **scene, batch=batch, cfg=CFG, ego_start_xy=start[:, :2])
