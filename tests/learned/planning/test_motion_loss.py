"""Motion loss: best mode by final displacement, L1 on its offsets, focal mode classification
with background for unmatched agents, masks, empty matchings and gradients (values by hand)."""

from __future__ import annotations

import math

import pytest
import torch

from learned.planning.motion_loss import MotionLossConfig, best_modes, motion_loss
from ppad_opt.data.batch import Batch
from tests.learned.synthetic_batch import synthetic_batch

T, K = 6, 3
CFG = MotionLossConfig()
LN2 = math.log(2.0)
# focal terms at logit 0 (p = 0.5): positive alpha 0.5^2 ln 2, negative (1 - alpha) 0.5^2 ln 2
POS, NEG = 0.25 * 0.25 * LN2, 0.75 * 0.25 * LN2


def make_batch(b: int = 1, a: int = 2, **fields: torch.Tensor) -> Batch:
    """A Batch of zeros / padding (no agents, one padded map element), then `fields`."""
    return synthetic_batch(b=b, a=a, m=1, n=20, t=T, **fields)


def gt_agent_driving_forward(center=(3.0, 10.0), valid=None) -> Batch:
    """GT agent 0 at `center`, 1 m/step along +y; agent 1 is padding."""
    c = torch.tensor(center)
    fut = torch.zeros(1, 2, T, 2)
    fut[0, 0] = c + torch.arange(1, T + 1, dtype=torch.float32)[:, None] * torch.tensor([0, 1.0])
    ok = torch.zeros(1, 2, T, dtype=torch.bool)
    ok[0, 0] = True if valid is None else valid
    return make_batch(
        agent_center=torch.tensor([[[*center, 0.0], [0.0, 0.0, 0.0]]]),
        agent_label=torch.tensor([[0, -1]]),
        agent_valid=torch.tensor([[True, False]]),
        agent_fut_xy=fut,
        agent_fut_valid=ok,
    )


def three_modes() -> torch.Tensor:
    """(K, T, 2) offsets vs a GT of (0, 1) per step: mode 0 drifts 0.1 m/step in x (final
    error 0.6, L1 0.6); mode 1 overshoots step 0 by 0.5 and undershoots step 5 by 0.2 (final
    error 0.3, L1 0.7); mode 2 stands still (final error 6)."""
    modes = torch.zeros(K, T, 2)
    modes[0] = torch.tensor([0.1, 1.0])
    modes[1] = torch.tensor([0.0, 1.0])
    modes[1, 0, 1], modes[1, -1, 1] = 1.5, 0.8
    return modes


def idx(*values: int) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.long)


def run(offsets, batch, matches=((0,), (0,), (0,)), logits=None, cfg=CFG):
    logits = torch.zeros(offsets.shape[:3]) if logits is None else logits
    return motion_loss(offsets, logits, *(idx(*m) for m in matches), batch, cfg)


def test_best_mode_is_chosen_by_final_displacement_not_by_l1():
    batch = gt_agent_driving_forward()
    offsets = torch.zeros(1, 2, K, T, 2)
    offsets[0, 0] = three_modes()
    out = run(offsets, batch)
    assert out["motion_traj"].item() == pytest.approx(0.2 * 0.7)  # mode 1, summed / 1 agent
    # the matched agent: positive at mode 1; the unmatched predicted agent: background
    assert out["motion_cls"].item() == pytest.approx(0.2 * (POS + 2 * NEG + 3 * NEG))


def test_cls_target_is_the_best_mode_and_unmatched_agents_are_background():
    batch = gt_agent_driving_forward()
    offsets = torch.zeros(1, 2, K, T, 2)
    offsets[0, 1] = three_modes()  # predicted agent 1 is the matched one
    logits = torch.full((1, 2, K), -20.0)
    logits[0, 1, 1] = 20.0  # confident and right: mode 1
    out = run(offsets, batch, matches=((0,), (1,), (0,)), logits=logits)
    assert out["motion_cls"].item() == pytest.approx(0.0, abs=1e-6)
    logits[0, 0, 0] = 20.0  # the unmatched agent claims a mode: penalised as background
    wrong = run(offsets, batch, matches=((0,), (1,), (0,)), logits=logits)
    assert wrong["motion_cls"].item() > 1.0


def test_invalid_steps_never_contribute_and_select_the_last_valid_step():
    valid = torch.tensor([True, True, True, False, False, False])
    batch = gt_agent_driving_forward(valid=valid)
    offsets = torch.zeros(1, 2, K, T, 2)
    offsets[0, 0, :, :3] = torch.tensor([0.0, 1.0])
    offsets[0, 0, 0, :3, 0] = 0.2  # mode 0: 0.6 m off at step 2, the last valid one
    offsets[0, 0, 1, 2, 0] = 0.5  # mode 1: 0.5 m off there: the best
    offsets[0, 0, :2, 3:] = 100.0  # beyond the valid steps
    offsets[0, 0, 2, 2, 0] = 1.0  # mode 2: 1 m off at step 2 but exactly on the GT's
    offsets[0, 0, 2, 3:] = torch.tensor([-1.0 / 3.0, 1.0])  # (unannotated) last position
    out = run(offsets, batch)
    assert out["motion_traj"].item() == pytest.approx(0.2 * 0.5)


def test_a_gap_in_the_gt_masks_both_offsets_around_it():
    valid = torch.tensor([True, True, False, True, True, True])
    batch = gt_agent_driving_forward(valid=valid)
    offsets = torch.zeros(1, 2, 1, T, 2)
    offsets[0, 0, 0] = torch.tensor([0.0, 1.0])
    offsets[0, 0, 0, 2:4] += 7.0  # the offsets into and out of the missing step 2
    offsets[0, 0, 0, 5, 0] = 0.1
    out = run(offsets, batch)
    assert out["motion_traj"].item() == pytest.approx(0.2 * 0.1)


def test_matched_agent_without_future_is_ignored_and_empty_matching_is_zero():
    batch = gt_agent_driving_forward(valid=torch.zeros(T, dtype=torch.bool))
    offsets = torch.randn(1, 2, K, T, 2, requires_grad=True)
    out = run(offsets, batch)
    assert out["motion_traj"].item() == 0.0
    # neither a positive nor background for the matched agent; agent 1 is background; / 1
    assert out["motion_cls"].item() == pytest.approx(0.2 * 3 * NEG)
    none = run(offsets, batch, matches=((), (), ()))
    assert none["motion_traj"].item() == 0.0 and none["motion_traj"].requires_grad
    assert none["motion_cls"].item() == pytest.approx(0.2 * 6 * NEG)


def test_no_predicted_agents_gives_zero_with_a_graph():
    offsets = torch.zeros(1, 0, K, T, 2, requires_grad=True)
    logits = torch.zeros(1, 0, K, requires_grad=True)
    out = run(offsets, make_batch(a=0), matches=((), (), ()), logits=logits)
    (out["motion_traj"] + out["motion_cls"]).backward()
    assert out["motion_traj"].item() == 0.0 and out["motion_cls"].item() == 0.0
    assert offsets.grad is not None and logits.grad is not None


def test_gradients_reach_the_best_mode_and_the_logits():
    batch = gt_agent_driving_forward()
    offsets = torch.zeros(1, 2, K, T, 2)
    offsets[0, 0] = three_modes()
    offsets.requires_grad_()
    logits = torch.zeros(1, 2, K, requires_grad=True)
    out = run(offsets, batch, logits=logits)
    (out["motion_traj"] + out["motion_cls"]).backward()
    per_mode = offsets.grad[0, 0].abs().sum(dim=(1, 2))
    assert per_mode[1] > 0 and per_mode[0] == 0 and per_mode[2] == 0
    assert logits.grad[0, 0, 1] < 0 < logits.grad[0, 0, 0]  # raise the best, lower the rest
    assert torch.isfinite(logits.grad).all()


def test_flattened_matching_over_a_batch_of_two():
    one = gt_agent_driving_forward()
    fields = {
        name: torch.cat([getattr(one, name)] * 2)
        for name in Batch.__dataclass_fields__
        if isinstance(getattr(one, name), torch.Tensor)
    }
    batch = Batch(sample_token=("a", "b"), images=None, **fields)
    offsets = torch.zeros(2, 3, K, T, 2)
    offsets[1, 2] = three_modes()  # sample 1, predicted agent 2 <-> GT agent 0
    offsets[0, 0] = three_modes()
    out = run(offsets, batch, matches=((0, 1), (0, 2), (0, 0)))
    assert out["motion_traj"].item() == pytest.approx(0.2 * 0.7)  # (0.7 + 0.7) / 2 agents
    assert out["motion_cls"].item() == pytest.approx(0.2 * (2 * (POS + 2 * NEG) + 4 * 3 * NEG) / 2)


def test_best_modes_reports_agents_without_future():
    gt = torch.zeros(2, T, 2)
    valid = torch.tensor([[True] * T, [False] * T])
    best, has = best_modes(torch.zeros(2, K, T, 2), gt, valid)
    assert has.tolist() == [True, False] and best.dtype == torch.long


def test_config_and_shapes_are_validated():
    with pytest.raises(ValueError, match="traj_weight"):
        MotionLossConfig(traj_weight=-0.2)
    batch = gt_agent_driving_forward()
    with pytest.raises(ValueError, match="agent_mode_logits"):
        run(torch.zeros(1, 2, K, T, 2), batch, logits=torch.zeros(1, 2, K + 1))
    with pytest.raises(ValueError, match="1-D of one length"):
        run(torch.zeros(1, 2, K, T, 2), batch, matches=((0,), (0, 1), (0,)))
