"""Warm-up + cosine: the values the formula gives at its corners."""

from __future__ import annotations

import math

import pytest
import torch

from learned.training.schedule import WarmupCosine, make_scheduler
from learned.training.train_config import ScheduleConfig


def test_warmup_starts_at_the_ratio_and_the_cosine_ends_at_the_floor():
    f = WarmupCosine(total_steps=100, warmup_steps=10, warmup_ratio=1 / 3, min_lr_ratio=1e-3)
    assert f(0) == pytest.approx(1 / 3)
    cos10 = 1e-3 + (1 - 1e-3) * 0.5 * (1 + math.cos(math.pi * 0.1))
    assert f(10) == pytest.approx(cos10)
    assert f(5) == pytest.approx(
        (1 - 0.5 * (2 / 3)) * (1e-3 + (1 - 1e-3) * 0.5 * (1 + math.cos(math.pi * 0.05)))
    )
    assert f(50) == pytest.approx(1e-3 + (1 - 1e-3) * 0.5)
    assert f(100) == pytest.approx(1e-3) and f(150) == pytest.approx(1e-3)


def test_the_scheduler_applies_the_factor_to_every_group():
    a, b = torch.nn.Parameter(torch.zeros(1)), torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([{"params": [a], "lr": 1.0}, {"params": [b], "lr": 0.1}])
    sched = make_scheduler(opt, ScheduleConfig(max_steps=4, warmup_steps=2, warmup_ratio=0.5), 4)
    lrs = []
    for _ in range(4):
        lrs.append([g["lr"] for g in opt.param_groups])
        opt.step()
        sched.step()
    f = WarmupCosine(4, 2, 0.5, 1e-3)
    for s, (la, lb) in enumerate(lrs):
        assert la == pytest.approx(f(s)) and lb == pytest.approx(0.1 * f(s))
