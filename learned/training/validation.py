"""Validation of a `PlanningModel` on a DataLoader: loss terms and GT-command plan errors,
summed over processes (each process sees a disjoint shard) and divided by the true counts, so a
2-process validation equals a 1-process one up to float summation order."""

from __future__ import annotations

import contextlib
from collections.abc import Iterable

import torch
from torch import nn

from learned.models.model_api import masked_plan_errors
from learned.training.distributed import DistContext
from ppad_opt.data.batch import Batch

__all__ = ["evaluate"]


@torch.no_grad()
def evaluate(
    model: nn.Module,
    batches: Iterable[Batch],
    device: torch.device,
    ctx: DistContext,
    autocast: contextlib.AbstractContextManager[object] | None = None,
) -> dict[str, float]:
    """Means over the samples of `batches` (this process's shard), reduced over processes.

    Returns `val/loss` and `val/<term>` (sample-weighted means of the per-batch values),
    `val/plan_l1_m` (mean |dx|, |dy| of the GT-command plan over valid steps [m]),
    `val/plan_l2_m` (mean Euclidean error over valid steps [m]) and `val/samples`.
    `model` is the unwrapped module (no DDP collectives during the forward).
    """
    was_training = model.training
    model.eval()
    names: list[str] | None = None
    sums: torch.Tensor | None = None
    try:
        for batch in batches:
            batch = batch.to(device, non_blocking=True)
            with autocast if autocast is not None else contextlib.nullcontext():
                out = model.loss(batch, model(batch))  # type: ignore[operator]
            plans = model.plan(batch).float()  # type: ignore[operator]
            l1, l2, steps = masked_plan_errors(plans, batch)
            if names is None:
                names = sorted(out.terms)
            b = float(batch.batch_size)
            row = [out.total.float() * b, *[out.terms[n].float() * b for n in names]]
            row += [l1, l2, steps, torch.tensor(b, device=device)]
            vec = torch.stack([torch.as_tensor(v, device=device).double() for v in row])
            sums = vec if sums is None else sums + vec
    finally:
        model.train(was_training)
    # every process must join the reduction, also one whose shard was empty
    gathered = ctx.gather_objects(names)
    names = next((n for n in gathered if n is not None), None)
    if names is None:
        return {}
    if sums is None:
        sums = torch.zeros(len(names) + 5, dtype=torch.float64, device=device)
    total: list[float] = ctx.sum(sums).tolist()
    n = max(total[-1], 1.0)
    out_terms = {"val/loss": total[0] / n}
    out_terms |= {f"val/{name}": total[1 + i] / n for i, name in enumerate(names)}
    l1_sum, l2_sum, step_count = total[-4], total[-3], max(total[-2], 1.0)
    out_terms |= {
        "val/plan_l1_m": l1_sum / (2.0 * step_count),
        "val/plan_l2_m": l2_sum / step_count,
        "val/samples": total[-1],
    }
    return out_terms
