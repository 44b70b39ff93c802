"""Whole-network benchmarks for `ppad bench model`: latency, training throughput, size.

- forward latency at batch 1 of a config (eval mode, `plan`), for the iterative PPAD planner
  and for the one-shot head at the same sizes, their calls alternated (the paper: 385 ms /
  224 ms = 1.72 on a GPU; target here <= 1.3), and of the planner stage alone on the same
  scene tokens, which says what one iteration costs against the whole one-shot head (the
  rest of the network is the same in both);
- the arithmetic of each stage (`arithmetic.stage_flops`: matrix-product FLOPs of the
  perception and of each planner, for the small and the large config, on the meta device),
  whose ratio is the latency ratio at equal FLOP rates, and the small config's measured rates;
- training samples/s (forward, loss, backward, AdamW step) at the config's batch size;
- parameter count and activation memory at batch 1 of a (large) config, on the meta device:
  nothing is allocated; the activations are the tensors autograd saves for backward in a
  training forward, counted once per storage, parameters excluded. On the meta device the
  spatial cross-attention cannot read which cameras see a BEV query, so it is told the most
  queries one camera of the synthetic rig sees, computed on the CPU beforehand.

Inputs are synthetic batches of the config's shapes (`synthetic_inputs`): random images,
N pinhole cameras in a ring (`ring_cameras`), agents and map slots filled with random boxes
and polylines. The work done does not depend on pixel values; it does on the camera rig,
which is nuScenes-like (6 cameras, 70 degree field of view).
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import torch

from learned.bench.arithmetic import (
    StageFlops,
    current_frame_only,
    meta_model,
    one_shot_config,
    stage_flops,
)
from learned.models.build import build_model
from learned.training.train_config import TrainConfig
from ppad_opt.data.batch import Batch

__all__ = [
    "ITERATIVE_RATIO_TARGET",
    "NetworkBench",
    "activation_estimate",
    "bench_network",
    "dispatched_ops",
    "format_network_bench",
    "network_record",
    "ring_cameras",
    "synthetic_inputs",
]

ITERATIVE_RATIO_TARGET = 1.3  # issue: iterative / one-shot forward latency, same sizes


def ring_cameras(num_cams: int, image_hw: tuple[int, int], fov_deg: float = 70.0) -> torch.Tensor:
    """(N, 4, 4) lidar2img of N pinhole cameras at the LiDAR origin, camera n looking along
    yaw n * 2 pi / N clockwise from straight ahead (+y), horizontal field of view fov_deg,
    principal point at the image centre."""
    h, w = image_hw
    f = (w / 2) / math.tan(math.radians(fov_deg) / 2)
    k = torch.tensor([[f, 0, w / 2, 0], [0, f, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    mats = []
    for n in range(num_cams):
        a = n * 2 * math.pi / num_cams
        cam_from_lidar = torch.eye(4)
        cam_from_lidar[:3, :3] = torch.tensor(
            [[math.cos(a), -math.sin(a), 0.0], [0.0, 0.0, -1.0], [math.sin(a), math.cos(a), 0.0]]
        )
        mats.append(k @ cam_from_lidar)
    return torch.stack(mats)


def synthetic_inputs(cfg: TrainConfig, batch_size: int, seed: int = 0) -> Batch:
    """A Batch with the shapes `cfg` trains on (module docstring), on the CPU."""
    g = torch.Generator().manual_seed(seed)
    d, b, t = cfg.data.data, batch_size, 6
    a, m, n = d.max_agents, d.max_map_vectors, 20
    q = d.queue_length + 1
    cams = cfg.model.ppad.camera.bev.num_cams if cfg.model.ppad is not None else 6
    centre = torch.cat([torch.rand(b, a, 2, generator=g) * 40 - 20, torch.zeros(b, a, 1)], -1)
    steps = torch.arange(1, t + 1, dtype=torch.float32)[:, None]
    fut = steps * torch.tensor([0.0, 2.0])
    lines = torch.rand(b, m, 1, 2, generator=g) * 40 - 20
    images = None
    if d.uses_images:
        images = torch.randn(b, q, cams, 3, *d.image_size, generator=g)
    return Batch(
        sample_token=tuple(f"bench-{i}" for i in range(b)),
        command=torch.full((b,), 2, dtype=torch.int64),
        fut_valid=torch.ones(b, dtype=torch.bool),
        ego_fut_xy=fut[None].expand(b, t, 2).clone(),
        ego_fut_valid=torch.ones(b, t, dtype=torch.bool),
        ego_past_xy=torch.zeros(b, 2, 2),
        ego_past_valid=torch.ones(b, 2, dtype=torch.bool),
        ego_status=torch.zeros(b, 9),
        can_bus=torch.zeros(b, 18),
        agent_center=centre,
        agent_size_wlh=torch.tensor([1.9, 4.5, 1.6]).expand(b, a, 3).clone(),
        agent_yaw=torch.rand(b, a, generator=g) * 6.28,
        agent_velocity=torch.zeros(b, a, 2),
        agent_velocity_valid=torch.ones(b, a, dtype=torch.bool),
        agent_label=torch.zeros(b, a, dtype=torch.int64),
        agent_valid=torch.ones(b, a, dtype=torch.bool),
        agent_fut_xy=centre[:, :, None, :2] + fut[None, None] * 0.5,
        agent_fut_yaw=torch.zeros(b, a, t),
        agent_fut_valid=torch.ones(b, a, t, dtype=torch.bool),
        map_points=lines + torch.linspace(0, 10, n)[None, None, :, None] * torch.tensor([0, 1.0]),
        map_label=torch.randint(0, 3, (b, m), generator=g),
        map_valid=torch.ones(b, m, dtype=torch.bool),
        queue_to_current=torch.eye(4).expand(b, q, 4, 4).clone(),
        queue_valid=torch.ones(b, q, dtype=torch.bool),
        lidar2img=ring_cameras(cams, d.image_size)[None, None].expand(b, q, cams, 4, 4).clone(),
        images=images,
    )


@dataclass(frozen=True)
class NetworkBench:
    """forward_ms / one_shot_forward_ms: median batch-1 `plan` latency [ms] of the small
    config with the iterative and the one-shot planner; ratio = forward_ms /
    one_shot_forward_ms; planner_ms / one_shot_planner_ms: the same for the planner stage
    alone (`model.planner` on the model's own scene tokens); planner_ops /
    one_shot_planner_ops: the tensor operations one call of each planner dispatches
    (`dispatched_ops`: the same on every machine, unlike the times, so a change of "fewer,
    larger kernels" shows in it whatever the noise); iterations: the iterative
    planner's number of iterations; train_samples_per_s at train_batch; large_params and
    large_activation_gb: the large config's parameter count and activation memory
    [GB = 1e9 bytes] of a training forward at batch 1, float32 (module docstring);
    small_flops / large_flops: the matrix-product arithmetic of each config's stages
    (`arithmetic.stage_flops`), whose ratio is the latency ratio if every FLOP took the same
    time; small_flops_current / large_flops_current: the same with the current frame only
    (`arithmetic.current_frame_only`: a kept previous BEV instead of the recomputed queue)."""

    small_config: str
    large_config: str
    repeats: int
    forward_ms: float
    one_shot_forward_ms: float
    ratio: float
    planner_ms: float
    one_shot_planner_ms: float
    planner_ops: int
    one_shot_planner_ops: int
    iterations: int
    train_batch: int
    train_samples_per_s: float
    large_params: int
    large_activation_gb: float
    small_flops: StageFlops
    large_flops: StageFlops
    small_flops_current: StageFlops
    large_flops_current: StageFlops
    threads: int
    target_ratio: float = ITERATIVE_RATIO_TARGET

    @property
    def iteration_vs_one_shot(self) -> float:
        """What one iteration of the iterative planner costs, in one-shot heads."""
        return self.planner_ms / self.iterations / self.one_shot_planner_ms

    @property
    def gflops_per_s(self) -> tuple[float, float, float]:
        """The small config's matrix-product rates [GFLOP/s]: the iterative planner, the
        one-shot head, and the rest of the iterative `plan` (its time less the planner's)."""
        f = self.small_flops
        rest_ms = self.forward_ms - self.planner_ms
        return (
            f.planner_gflop / self.planner_ms * 1e3,
            f.one_shot_planner_gflop / self.one_shot_planner_ms * 1e3,
            f.perception_gflop / rest_ms * 1e3 if rest_ms > 0 else float("nan"),
        )


def _alternated_ms(calls: list[Any], repeats: int) -> list[float]:
    """Median latency [ms] of each call, the calls alternated (0, 1, 0, 1, ...) after two
    warm-up rounds, so that a slow spell of a noisy machine hits all alike and their ratio
    stays meaningful."""
    for call in calls * 2:
        call()  # warm-up
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(repeats):
        for i, call in enumerate(calls):
            t0 = time.perf_counter()
            call()
            times[i].append((time.perf_counter() - t0) * 1e3)
    return [statistics.median(t) for t in times]


def dispatched_ops(call: Callable[[], Any]) -> int:
    """How many ATen operations `call()` dispatches from Python (views and copies included,
    the ops that others call inside themselves not counted), read with `torch.profiler`."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        call()
    events = [e for e in prof.events() if e.name.startswith("aten::")]
    return sum(
        1 for e in events if e.cpu_parent is None or not e.cpu_parent.name.startswith("aten::")
    )


def _latencies(
    a: TrainConfig, b: TrainConfig, batch: Batch, repeats: int
) -> tuple[list[float], list[float], list[int]]:
    """Batch-1 latencies [ms] of the models of `a` and `b`: `plan` of each (alternated), then
    the planner stage alone on each model's own scene tokens (alternated); and the ops one
    call of each planner dispatches."""
    models: list[Any] = []
    for cfg in (a, b):
        torch.manual_seed(0)
        models.append(build_model(cfg.model).eval())
    plan = _alternated_ms([lambda m=m: m.plan(batch) for m in models], repeats)
    with torch.no_grad():
        tokens = [m.scene_tokens(batch)[0] for m in models]
        calls = [lambda m=m, t=t: m.planner(t) for m, t in zip(models, tokens, strict=True)]
        planner = _alternated_ms(calls, repeats)
        ops = [dispatched_ops(call) for call in calls]
    return plan, planner, ops


def _train_rate(cfg: TrainConfig, steps: int) -> float:
    torch.manual_seed(0)
    model: Any = build_model(cfg.model).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batch = synthetic_inputs(cfg, cfg.data.batch_size, seed=1)
    times = []
    for _ in range(steps + 1):  # the first step warms up
        t0 = time.perf_counter()
        loss = model.loss(batch, model(batch))
        opt.zero_grad()
        loss.total.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return cfg.data.batch_size / statistics.median(times[1:])


def activation_estimate(cfg: TrainConfig) -> tuple[int, int]:
    """(parameters, activation bytes) of `cfg`'s model at batch 1 (module docstring)."""
    cpu_batch = synthetic_inputs(cfg, 1)
    model = meta_model(cfg, cpu_batch).train()
    params = {p.untyped_storage()._cdata for p in model.parameters()}
    seen: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        storage = t.untyped_storage()
        if storage._cdata not in params:
            seen[storage._cdata] = storage.nbytes()
        return t

    batch = cpu_batch.to("meta")
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        model(batch)
    return sum(p.numel() for p in model.parameters()), sum(seen.values())


def bench_network(
    small: TrainConfig,
    large: TrainConfig,
    small_name: str,
    large_name: str,
    repeats: int = 15,
    train_steps: int = 3,
) -> NetworkBench:
    """Measure `small` (latency iterative vs one-shot, training rate) and size `large`."""
    assert small.model.ppad is not None
    batch = synthetic_inputs(small, 1)
    ppad = small.model.ppad
    one_shot = one_shot_config(small)
    (forward, single), (planner, one_planner), (ops, one_ops) = _latencies(
        small, one_shot, batch, repeats
    )
    rate = _train_rate(small, train_steps)
    params, act = activation_estimate(large)
    flops = [
        stage_flops(c, name, synthetic_inputs(c, 1))
        for cfg, name in ((small, small_name), (large, large_name))
        for c in (cfg, current_frame_only(cfg))
    ]
    return NetworkBench(
        small_config=small_name,
        large_config=large_name,
        repeats=repeats,
        forward_ms=forward,
        one_shot_forward_ms=single,
        ratio=forward / single,
        planner_ms=planner,
        one_shot_planner_ms=one_planner,
        planner_ops=ops,
        one_shot_planner_ops=one_ops,
        iterations=ppad.prediction_planning.num_iterations,
        train_batch=small.data.batch_size,
        train_samples_per_s=rate,
        large_params=params,
        large_activation_gb=act / 1e9,
        small_flops=flops[0],
        large_flops=flops[2],
        small_flops_current=flops[1],
        large_flops_current=flops[3],
        threads=torch.get_num_threads(),
    )


def network_record(r: NetworkBench) -> dict[str, Any]:
    """`r` as the JSON object `ppad bench model` writes: its fields, plus the arithmetic
    ratios and the measured FLOP rates (properties, not fields)."""
    record = asdict(r)
    for key in ("small_flops", "large_flops", "small_flops_current", "large_flops_current"):
        record[key]["ratio"] = getattr(r, key).ratio
    rates = ("planner", "one_shot_planner", "rest_of_plan")
    record["gflops_per_s"] = dict(zip(rates, r.gflops_per_s, strict=True))
    return record


def format_network_bench(r: NetworkBench) -> str:
    """The table `ppad bench model` prints for a `NetworkBench`."""
    met = "met" if r.ratio <= r.target_ratio else "NOT met"
    return "\n".join(
        [
            f"network: {r.small_config} at batch 1, median of {r.repeats}, {r.threads} threads",
            f"  forward (plan), iterative PPAD      {r.forward_ms:10.1f} ms",
            f"  forward (plan), one-shot head       {r.one_shot_forward_ms:10.1f} ms",
            f"  ratio iterative / one-shot {r.ratio:.2f} (target <= {r.target_ratio:g}: {met}; "
            "paper 385 / 224 = 1.72 on a GPU)",
            f"  {f'planner alone, {r.iterations} iterations':34s}{r.planner_ms:10.1f} ms",
            f"  {'planner alone, one-shot head':34s}{r.one_shot_planner_ms:10.1f} ms",
            f"  one iteration costs {r.iteration_vs_one_shot:.2f} one-shot heads",
            f"  tensor ops per planner call: {r.planner_ops} iterative, "
            f"{r.one_shot_planner_ops} one-shot",
            *_format_flops(r),
            f"  training {r.train_samples_per_s:.2f} samples/s at batch {r.train_batch} "
            "(forward, loss, backward, AdamW)",
            f"size: {r.large_config} at batch 1: {r.large_params / 1e6:.1f} M parameters, "
            f"training activations {r.large_activation_gb:.1f} GB (meta device estimate)",
        ]
    )


def _format_flops(r: NetworkBench) -> list[str]:
    """The arithmetic lines of `format_network_bench`."""
    planner, one_shot, rest = r.gflops_per_s
    lines = []
    pairs = ((r.small_flops, r.small_flops_current), (r.large_flops, r.large_flops_current))
    for f, current in pairs:
        lines.append(
            f"  arithmetic, {f.config}: perception {f.perception_gflop:.4g} GFLOP, planner "
            f"{f.planner_gflop:.4g} iterative / {f.one_shot_planner_gflop:.4g} one-shot: "
            f"ratio {f.ratio:.3f} at equal FLOP rates ({current.ratio:.3f} with the current "
            f"frame only, perception {current.perception_gflop:.4g} GFLOP)"
        )
    lines.append(
        f"  GFLOP/s, {r.small_config}: iterative planner {planner:.1f}, one-shot head "
        f"{one_shot:.1f}, the rest of plan {rest:.1f}"
    )
    return lines
