"""`TrainConfig`: the frozen config tree of a training run, mirrored by `configs/train/*.yaml`.

Loaded with `ppad_opt.config.load_config(path, TrainConfig, overrides)` (unknown keys are
errors). The resolved tree is written next to the checkpoints (`config.yaml`) and inside every
checkpoint, with its `config_hash`. Recipe defaults follow VAD
(../shared/research/metrics_and_data.md §3): AdamW lr 2e-4, weight decay 0.01, backbone lr x 0.1,
gradient clip max-norm 35, 500 linear warm-up iterations from 1/3 of the lr, cosine decay to
1e-3 of the lr.

Adding a model: give it a config dataclass next to its module, add its name to
`ModelConfig.name` and a field of that type to `ModelConfig`, and one branch to
`learned.models.build.build_model`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from learned.models.ego_mlp import EgoMLPConfig
from learned.models.ppad_config import PPADConfig
from ppad_opt.data.data_config import DataConfig

__all__ = [
    "DataSection",
    "DistributedConfig",
    "LoggingConfig",
    "ModelConfig",
    "OptimizerConfig",
    "ScheduleConfig",
    "TrainConfig",
]


@dataclass(frozen=True)
class ModelConfig:
    """Which model to train (`name`) and the config of each model (only `name`'s is used;
    `ppad` is optional so that other models' YAML files need not spell out its tree)."""

    name: Literal["ego_mlp", "ppad"] = "ego_mlp"
    ego_mlp: EgoMLPConfig = field(default_factory=EgoMLPConfig)
    ppad: PPADConfig | None = None

    def __post_init__(self) -> None:
        if self.name == "ppad" and self.ppad is None:
            raise ValueError("ModelConfig: name 'ppad' needs a model.ppad section")


@dataclass(frozen=True)
class DataSection:
    """Where the samples come from and how they are batched.

    train_cache / val_cache: `ppad convert` cache directories (val optional);
    data: the `PlanningDataset` config (image size and normalisation are stored in every
    checkpoint through it); batch_size: samples per micro-batch *per process*;
    num_workers: DataLoader worker processes; in_memory: keep decoded items after their first
    read (only with num_workers 0; for small caches and models that need no images);
    only_full_future: train on samples whose 6 future steps all exist (VAD trains on all,
    masking missing steps, which is the default); allow_train_on_val: train even when the
    train and val caches are the same split of the same dataset or share samples (refused
    otherwise: the validation numbers would measure memorisation).
    """

    train_cache: Path = Path("out/demo/cache/train")
    val_cache: Path | None = None
    data: DataConfig = field(default_factory=DataConfig)
    batch_size: int = 1  # VAD samples_per_gpu = 1
    num_workers: int = 0
    in_memory: bool = False
    only_full_future: bool = False
    allow_train_on_val: bool = False

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.num_workers < 0:
            raise ValueError(f"num_workers must be >= 0, got {self.num_workers}")
        if self.in_memory and self.num_workers > 0:
            raise ValueError("in_memory needs num_workers 0 (workers do not share the memory)")


@dataclass(frozen=True)
class OptimizerConfig:
    """AdamW and gradient handling.

    lr: peak learning rate; backbone_lr_factor multiplies it for the model's `backbone` group;
    grad_clip_norm: max global L2 norm of the gradients (None: no clipping, the norm is still
    logged); grad_accum_steps: micro-batches per optimizer step.
    """

    lr: float = 2e-4
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    backbone_lr_factor: float = 0.1
    grad_clip_norm: float | None = 35.0
    grad_accum_steps: int = 1

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.weight_decay < 0 or self.backbone_lr_factor < 0:
            raise ValueError("lr must be > 0, weight_decay and backbone_lr_factor >= 0")
        if not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"betas must be in [0, 1), got {self.betas}")
        if self.grad_clip_norm is not None and self.grad_clip_norm <= 0:
            raise ValueError(f"grad_clip_norm must be > 0 or null, got {self.grad_clip_norm}")
        if self.grad_accum_steps < 1:
            raise ValueError(f"grad_accum_steps must be >= 1, got {self.grad_accum_steps}")


@dataclass(frozen=True)
class ScheduleConfig:
    """Run length and the learning-rate schedule (per optimizer step).

    The run ends after max_steps optimizer steps or max_epochs epochs, whichever comes first
    (null: no limit of that kind; at least one must be set, checked when training starts); an
    epoch is floor(batches per process / grad_accum_steps) optimizer steps. The lr factor rises
    linearly from warmup_ratio to 1 over warmup_steps (mmcv `warmup='linear'`) on top of a
    cosine from 1 to min_lr_ratio over the run.
    """

    max_steps: int | None = None
    max_epochs: int | None = 60  # VAD e2e: 60 epochs
    warmup_steps: int = 500
    warmup_ratio: float = 1.0 / 3.0
    min_lr_ratio: float = 1e-3

    def __post_init__(self) -> None:
        for name, value in (("max_steps", self.max_steps), ("max_epochs", self.max_epochs)):
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1 or null, got {value}")
        if self.warmup_steps < 0:
            raise ValueError(f"warmup_steps must be >= 0, got {self.warmup_steps}")
        if not 0.0 < self.warmup_ratio <= 1.0 or not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError("warmup_ratio must be in (0, 1], min_lr_ratio in [0, 1]")


@dataclass(frozen=True)
class LoggingConfig:
    """What is written, how often (in optimizer steps). Rank 0 writes everything.

    log_every: TensorBoard scalars and the progress-bar postfix; val_every: validation on
    val_cache (0: only at the end); checkpoint_every: a checkpoint (0: only at the end);
    keep_checkpoints: the newest N step checkpoints are kept.
    """

    log_every: int = 10
    val_every: int = 0
    checkpoint_every: int = 1000
    keep_checkpoints: int = 3
    tensorboard: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.log_every < 1:
            raise ValueError(f"log_every must be >= 1, got {self.log_every}")
        if self.val_every < 0 or self.checkpoint_every < 0:
            raise ValueError("val_every and checkpoint_every must be >= 0")
        if self.keep_checkpoints < 1:
            raise ValueError(f"keep_checkpoints must be >= 1, got {self.keep_checkpoints}")


@dataclass(frozen=True)
class DistributedConfig:
    """torchrun DDP: the backend follows the device (nccl on CUDA, gloo on CPU) unless set."""

    backend: Literal["auto", "gloo", "nccl"] = "auto"
    find_unused_parameters: bool = False


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    device: `auto` (CUDA when available), `cpu` or `cuda`; cpu_threads: torch intra-op threads
    during the run (null: torch's default; 1 is fastest for small models on a busy CPU); bf16:
    autocast forward and loss to bfloat16, used only on CUDA (ignored on CPU); seed: model
    init and data order (rank r uses seed + r for dropout/noise); deterministic:
    `torch.use_deterministic_algorithms`;
    max_nonfinite_steps: optimizer steps skipped for a non-finite loss/gradient before the run
    stops; init_from: model weights of another checkpoint to start from (progressive
    schedules: stage 2 from stage 1), `init_strict` False allows missing/unexpected keys;
    frozen_prefixes: parameter-name prefixes that are not trained (e.g. `backbone.stem`);
    output_dir: checkpoints, `config.yaml`, `tb/` (TensorBoard) and `history.jsonl`.
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataSection = field(default_factory=DataSection)
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    distributed: DistributedConfig = field(default_factory=DistributedConfig)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    cpu_threads: int | None = None
    bf16: bool = False
    seed: int = 0
    deterministic: bool = False
    max_nonfinite_steps: int = 10
    init_from: Path | None = None
    init_strict: bool = True
    frozen_prefixes: tuple[str, ...] = ()
    output_dir: Path = Path("out/train/run")

    def __post_init__(self) -> None:
        if self.cpu_threads is not None and self.cpu_threads < 1:
            raise ValueError(f"cpu_threads must be >= 1 or null, got {self.cpu_threads}")
        if self.max_nonfinite_steps < 0:
            raise ValueError(f"max_nonfinite_steps must be >= 0, got {self.max_nonfinite_steps}")


# Sections that must equal the checkpoint's for `--resume` (anything else may change, e.g. a
# longer schedule or other logging; those differences are logged).
RESUME_MUST_MATCH: tuple[str, ...] = (
    "model",
    "data.data",
    "data.batch_size",
    "data.only_full_future",
    "optimizer.grad_accum_steps",
    "seed",
)
