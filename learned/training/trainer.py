"""`train(cfg, resume) -> TrainResult`: the training loop of every learned model.

One process or torchrun DDP (see `learned.training.distributed`). Per optimizer step:
`grad_accum_steps` micro-batches (DDP gradient sync only on the last one), forward + `model.loss`
under bf16 autocast when on CUDA and `cfg.bf16`, backward of total / grad_accum_steps, global
gradient-norm clipping, AdamW step, LambdaLR (warm-up + cosine) step. A step whose loss or gradient
norm is not finite on any process is skipped on all (counted, warned; the run stops after
`max_nonfinite_steps`). The data order is a function of (seed, epoch, rank) only and every
checkpoint stores the data position and all RNG states, so a resumed run repeats the losses of an
uninterrupted one. Checkpoints, TensorBoard and `history.jsonl` are written by rank 0.

Faults: `--resume` skips a corrupted newest checkpoint (sha256 mismatch, named in a warning) for the
newest intact one; a checkpoint with a non-finite validation value or weight is never made `latest`
(and a run that ends on one raises TrainingDiverged); `DONE.json` is written last, only by a run
that finished (`learned.training.run_done`). The train and val caches may not leak into each other
(`learned.training.split_leakage`), and `output_dir` follows `learned.training.run_output`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from learned.models.build import build_model
from learned.models.model_api import PlanningModel
from learned.training.checkpoint import (
    Checkpoint,
    CheckpointError,
    SavedCheckpoint,
    check_config_matches,
    checkpoint_path,
    load_checkpoint,
    load_intact_checkpoint,
    load_model_state,
    save_checkpoint,
)
from learned.training.distributed import DistContext, resolve_device
from learned.training.optimizer import freeze_parameters, make_optimizer
from learned.training.rng import capture_rng_state, restore_rng_state, seed_everything, stream_seed
from learned.training.run_done import clear_run_done, write_run_done
from learned.training.run_output import check_run_output, discard_old_run, move_old_run_aside
from learned.training.schedule import WarmupCosine, make_scheduler
from learned.training.split_leakage import check_train_val_split
from learned.training.train_config import RESUME_MUST_MATCH, TrainConfig
from learned.training.train_data import TrainData, check_model_inputs
from learned.training.train_log import RunLogger
from learned.training.validation import evaluate
from ppad_opt.config import dump_config
from ppad_opt.data.batch import Batch

__all__ = ["StepLog", "TrainResult", "TrainingDiverged", "train"]

log = logging.getLogger(__name__)


class TrainingDiverged(RuntimeError):
    """More than `max_nonfinite_steps` optimizer steps had a non-finite loss or gradient, or
    the run ended on a checkpoint with a non-finite validation value or weight."""


@dataclass(frozen=True)
class StepLog:
    """One optimizer step on this process: step (1-based), loss = mean total over its
    micro-batches, terms (means), lr of the first param group, grad_norm before clipping."""

    step: int
    loss: float
    terms: dict[str, float]
    lr: float
    grad_norm: float
    skipped: bool = False


@dataclass(frozen=True)
class TrainResult:
    """output_dir; checkpoint: the final checkpoint file; step: optimizer steps done in total;
    history: the steps of this call (this process's values); val: final validation means
    (empty without val_cache); nonfinite_steps: skipped steps; wall_s; samples_per_s (all
    processes)."""

    output_dir: Path
    checkpoint: Path
    step: int
    history: tuple[StepLog, ...]
    val: dict[str, float] = field(default_factory=dict)
    nonfinite_steps: int = 0
    wall_s: float = 0.0
    samples_per_s: float = 0.0


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> TrainResult:
    """Train `cfg.model` (see the module docstring); `resume` continues from the newest intact
    checkpoint in `cfg.output_dir` (FileNotFoundError if there is none). Without `resume`, an
    existing output directory is refused (OutputError) unless `overwrite`, which replaces it
    (the old run is deleted once the new one has a verified checkpoint)."""
    check_run_output(cfg, resume=resume, overwrite=overwrite)  # before any work
    check_train_val_split(cfg)
    device = resolve_device(cfg.device, int(os.environ.get("LOCAL_RANK", "0")))
    threads = torch.get_num_threads()
    if cfg.cpu_threads is not None:
        torch.set_num_threads(cfg.cpu_threads)
    ctx = DistContext.from_env(cfg.distributed.backend, device)
    try:
        result = _Trainer(cfg, ctx, device).fit(resume, overwrite)
        # every rank is done before the group goes: a gloo rank whose peer tears the group
        # down first can abort at exit ("terminate called without an active exception", seen
        # once in CI on the 2-process resume test); after an error no barrier (it could hang)
        ctx.barrier()
        return result
    finally:
        ctx.close()
        torch.set_num_threads(threads)


class _Trainer:
    def __init__(self, cfg: TrainConfig, ctx: DistContext, device: torch.device) -> None:
        self.cfg, self.ctx, self.device = cfg, ctx, device
        if cfg.deterministic:
            torch.use_deterministic_algorithms(True)
        self.data = TrainData(cfg, ctx)
        seed_everything(cfg.seed)  # model init: the same on every rank
        self.model = build_model(cfg.model).to(device)
        if not isinstance(self.model, PlanningModel):
            raise TypeError(f"{type(self.model).__name__} lacks forward/loss/plan")
        check_model_inputs(self.model, cfg, self.data.train)
        freeze_parameters(self.model, cfg.frozen_prefixes)
        self.optimizer = make_optimizer(self.model, cfg.optimizer)
        s = cfg.schedule
        self.steps_per_epoch = self.data.steps_per_epoch
        if s.max_steps is None and s.max_epochs is None:
            raise ValueError("schedule: set max_steps or max_epochs (both are null)")
        limits = [
            s.max_steps,
            None if s.max_epochs is None else s.max_epochs * self.steps_per_epoch,
        ]
        self.total_steps = min(n for n in limits if n is not None)
        self.scheduler = make_scheduler(self.optimizer, s, self.total_steps)
        self.use_autocast = cfg.bf16 and device.type == "cuda"
        self.step = self.epoch = self.step_in_epoch = self.nonfinite = 0
        self.replaced: Path | None = None  # the old run moved aside by --overwrite

    # ------------------------------------------------------------------ setup

    def _start(self, resume: bool, overwrite: bool) -> None:
        cfg, out = self.cfg, self.cfg.output_dir
        if resume:
            try:
                ck = load_intact_checkpoint(out, map_location=self.device)
            except FileNotFoundError:
                raise FileNotFoundError(f"--resume: no checkpoint in {out}") from None
            if self.ctx.is_main:
                clear_run_done(out)
            self._resume(ck)
            return
        if overwrite and out.exists() and self.ctx.is_main:
            self.replaced = move_old_run_aside(out)
        fit = getattr(self.model, "fit_normalisation", None)
        if callable(fit):
            fit(self.data.train)
        if cfg.init_from is not None:
            init = load_checkpoint(cfg.init_from, map_location=self.device)
            load_model_state(
                self.model, init.model_state, f"init_from {init.path}", cfg.init_strict
            )
        seed_everything(cfg.seed + self.ctx.rank)  # dropout / noise differ between ranks

    def _resume(self, ck: Checkpoint) -> None:
        for key, old, new in check_config_matches(ck, self.cfg, RESUME_MUST_MATCH):
            log.warning("resume: '%s' changed from %r to %r", key, old, new)
        load_model_state(self.model, ck.model_state, f"checkpoint {ck.path}")
        try:
            self.optimizer.load_state_dict(dict(ck.optimizer_state))
            self.scheduler.load_state_dict(dict(ck.scheduler_state))
        except (ValueError, KeyError) as exc:
            raise CheckpointError(
                f"checkpoint {ck.path}: optimizer/scheduler state does not fit: {exc}"
            ) from exc
        s = self.cfg.schedule  # a resumed run may have a new length: recompute the lr curve
        fn = WarmupCosine(self.total_steps, s.warmup_steps, s.warmup_ratio, s.min_lr_ratio)
        self.scheduler.lr_lambdas = [fn] * len(self.optimizer.param_groups)
        self.step, self.epoch, self.step_in_epoch = ck.step, ck.epoch, ck.step_in_epoch
        self.nonfinite = ck.nonfinite_steps
        if ck.world_size == self.ctx.world_size:
            restore_rng_state(ck.rng[self.ctx.rank])
        else:
            log.warning(
                "resume: checkpoint from %d processes, now %d: RNG streams reseeded, the run "
                "will not repeat an uninterrupted one exactly",
                ck.world_size,
                self.ctx.world_size,
            )
            seed_everything(stream_seed(self.cfg.seed, ck.step, self.ctx.rank))
        log.info("resumed from %s at step %d", ck.path, ck.step)

    # ------------------------------------------------------------------ loop

    def _autocast(self) -> contextlib.AbstractContextManager[object]:
        if self.use_autocast:
            return torch.autocast(device_type="cuda", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _optimizer_step(self, net: nn.Module, micro: list[Batch]) -> StepLog:
        model, accum = self.model, len(micro)
        model.train()
        self.optimizer.zero_grad(set_to_none=True)
        totals: list[torch.Tensor] = []
        terms: dict[str, torch.Tensor] = {}
        for i, batch in enumerate(micro):
            batch = batch.to(self.device, non_blocking=True)
            sync = isinstance(net, DistributedDataParallel) and i < accum - 1
            with net.no_sync() if sync else contextlib.nullcontext():  # type: ignore[operator]
                with self._autocast():
                    out = model.loss(batch, net(batch))  # type: ignore[operator]
                (out.total / accum).backward()
            totals.append(out.total.detach().float())
            for name, v in out.terms.items():
                terms[name] = terms.get(name, 0.0) + v.detach().float() / accum
        params = [p for g in self.optimizer.param_groups for p in g["params"] if p.grad is not None]
        clip = self.cfg.optimizer.grad_clip_norm
        norm = torch.nn.utils.clip_grad_norm_(params, clip if clip is not None else float("inf"))
        loss = torch.stack(totals).mean()
        bad = (~torch.isfinite(loss)).double()
        skipped = bool(self.ctx.sum(bad).item() > 0) or not bool(torch.isfinite(norm))
        values = torch.stack([loss, norm.float().to(loss.device), *terms.values()]).tolist()
        if skipped:
            self.optimizer.zero_grad(set_to_none=True)
            self.nonfinite += 1
            log.warning(
                "step %d: non-finite loss/gradient, step skipped (%d so far)",
                self.step + 1,
                self.nonfinite,
            )
            if self.nonfinite > self.cfg.max_nonfinite_steps:
                raise TrainingDiverged(
                    f"{self.nonfinite} steps with a non-finite loss or gradient "
                    f"(max_nonfinite_steps {self.cfg.max_nonfinite_steps}); last loss "
                    f"{values[0]}, grad norm {values[1]}"
                )
        else:
            self.optimizer.step()
        lr = float(self.optimizer.param_groups[0]["lr"])
        self.scheduler.step()
        return StepLog(
            self.step + 1,
            values[0],
            dict(zip(terms, values[2:], strict=True)),
            lr,
            values[1],
            skipped,
        )

    def _checkpoint(self, metrics: dict[str, Any]) -> SavedCheckpoint | None:
        """Write the checkpoint of this step (rank 0; every rank gets what was saved); the
        first good one of an --overwrite run deletes the old run."""
        rng = self.ctx.gather_objects(capture_rng_state())
        path = checkpoint_path(self.cfg.output_dir, self.step)
        epoch, in_epoch = self.epoch, self.step_in_epoch
        if in_epoch >= self.steps_per_epoch:
            epoch, in_epoch = epoch + 1, 0
        saved = None
        if self.ctx.is_main:
            saved = save_checkpoint(
                path, model=self.model, optimizer=self.optimizer, scheduler=self.scheduler,
                cfg=self.cfg, step=self.step, epoch=epoch, step_in_epoch=in_epoch, rng=rng,
                nonfinite_steps=self.nonfinite, metrics=metrics,
                keep=self.cfg.logging.keep_checkpoints,
            )  # fmt: skip
            if saved.promoted and self.replaced is not None:
                discard_old_run(self.replaced)
                self.replaced = None
        return self.ctx.broadcast_object(saved)  # every rank learns whether it is good

    def _finish(self, saved: SavedCheckpoint | None) -> Path:
        """The final checkpoint; raises TrainingDiverged if it is not good, else (rank 0)
        writes DONE.json, the last file of a finished run."""
        path = checkpoint_path(self.cfg.output_dir, self.step)
        if saved is not None and not saved.promoted:
            raise TrainingDiverged(
                f"the run ended on checkpoint {saved.path}, which is not made latest: "
                f"{saved.reason}; no DONE.json written"
            )
        if self.ctx.is_main:
            write_run_done(self.cfg, self.step, path)
        self.ctx.barrier()
        return path

    def fit(self, resume: bool, overwrite: bool = False) -> TrainResult:
        cfg, lg = self.cfg, self.cfg.logging
        self._start(resume, overwrite)
        net: nn.Module = self.model
        if self.ctx.enabled:
            net = DistributedDataParallel(
                self.model,
                device_ids=[self.device.index] if self.device.type == "cuda" else None,
                find_unused_parameters=cfg.distributed.find_unused_parameters,
            )
        if self.ctx.is_main:
            cfg.output_dir.mkdir(parents=True, exist_ok=True)
            dump_config(cfg, cfg.output_dir / "config.yaml")
        logger = RunLogger(
            cfg.output_dir,
            self.ctx.is_main,
            self.total_steps,
            self.step,
            lg.tensorboard,
            lg.progress,
        )
        history: list[StepLog] = []
        val: dict[str, float] = {}
        last: dict[str, Any] = {}
        start_step, t0 = self.step, time.perf_counter()
        saved: SavedCheckpoint | None = None
        try:
            while self.step < self.total_steps:
                loader = self.data.train_loader(
                    self.epoch, self.step_in_epoch, pin_memory=self.device.type == "cuda"
                )
                batches = iter(loader)
                while self.step_in_epoch < self.steps_per_epoch and self.step < self.total_steps:
                    micro = [next(batches) for _ in range(cfg.optimizer.grad_accum_steps)]
                    rec = self._optimizer_step(net, micro)
                    history.append(rec)
                    self.step, self.step_in_epoch = self.step + 1, self.step_in_epoch + 1
                    logger.advance()
                    done = self.step == self.total_steps
                    if self.step % lg.log_every == 0 or done:
                        last = self._log(logger, history[-lg.log_every :])
                    if self.data.val is not None and (
                        done or (lg.val_every and self.step % lg.val_every == 0)
                    ):
                        val = self._validate()
                        logger.scalars(self.step, val, kind="val")
                    if done or (lg.checkpoint_every and self.step % lg.checkpoint_every == 0):
                        saved = self._checkpoint({**last, **val})
                if self.step_in_epoch >= self.steps_per_epoch:
                    self.epoch, self.step_in_epoch = self.epoch + 1, 0
            if saved is None and not checkpoint_path(cfg.output_dir, self.step).is_file():
                saved = self._checkpoint({})  # resumed a finished run: nothing left to do
            final = self._finish(saved)
        finally:
            logger.close()
        wall = time.perf_counter() - t0
        done_steps = self.step - start_step
        per_step = cfg.data.batch_size * cfg.optimizer.grad_accum_steps * self.ctx.world_size
        return TrainResult(
            output_dir=cfg.output_dir, checkpoint=final, step=self.step, history=tuple(history),
            val=val, nonfinite_steps=self.nonfinite, wall_s=wall,
            samples_per_s=done_steps * per_step / wall if wall > 0 else 0.0,
        )  # fmt: skip

    def _log(self, logger: RunLogger, recent: list[StepLog]) -> dict[str, float]:
        names = sorted(recent[-1].terms)
        local = torch.tensor(
            [[r.loss, r.grad_norm, *[r.terms.get(n, float("nan")) for n in names]] for r in recent],
            dtype=torch.float64,
        ).mean(0)
        mean = self.ctx.mean(local).tolist()
        values = {"loss/total": mean[0], "train/grad_norm": mean[1]}
        values |= {f"loss/{n}": mean[2 + i] for i, n in enumerate(names)}
        values |= {f"lr/{g['name']}": float(g["lr"]) for g in self.optimizer.param_groups}
        values["train/nonfinite_steps"] = float(self.nonfinite)
        logger.scalars(self.step, values)
        return values

    def _validate(self) -> dict[str, float]:
        loader = self.data.val_loader()
        assert loader is not None
        return evaluate(self.model, loader, self.device, self.ctx, self._autocast())
