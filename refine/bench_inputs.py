"""Bench samples for `ppad bench refine`: world records turned into noisy-plan RefineInputs.

Draw d of record i takes the GT future plus noise as the "learned" plan (per-waypoint Gaussian
noise, sigma drawn uniformly in `noise_m` per sample, and with probability `jump_prob` an
impossible 1 s jump: every waypoint from a random one on is pushed ahead by one second of
travel, >= 2 m); the <= `max_agents` vehicles / pedestrians nearest to the GT ego path as
forecasts with `modes` modes (mode 0 the GT future, the others that future bent by growing
longitudinal / lateral offsets; scores 0.5 for the GT mode, the rest shared); the map's
BOUNDARY polylines. More draws than records cycle through the records with new noise.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ppad_opt.types import MapClass, SampleRecord
from refine.inputs import RefineInput

__all__ = ["bench_inputs"]

_AGENT_PREFIXES = ("vehicle.", "human.")


def _noisy_plan(record: SampleRecord, rng: np.random.Generator, noise_m: tuple[float, float],
                jump_prob: float) -> np.ndarray:  # fmt: skip
    """(T, 2) [m] the GT future with per-waypoint noise and an occasional 1 s jump."""
    gt = np.asarray(record.ego_future.xy, dtype=np.float64)
    plan = gt + rng.normal(scale=rng.uniform(*noise_m), size=gt.shape)
    if rng.random() < jump_prob:
        j = int(rng.integers(1, gt.shape[0]))
        v = np.asarray(record.ego_state.velocity_mps, dtype=np.float64)
        step = v if np.hypot(*v) >= 2.0 else np.array([0.0, 2.0])  # one second of travel
        plan[j:] += step
    return plan


def _forecasts(record: SampleRecord, rng: np.random.Generator, max_agents: int,
               modes: int) -> dict[str, np.ndarray]:  # fmt: skip
    """RefineInput agent fields: the nearest agents to the GT ego path, GT + perturbed modes."""
    a, fut = record.agents, record.agent_futures
    keep = np.array([c.startswith(_AGENT_PREFIXES) for c in a.category], dtype=bool)
    keep &= fut.valid.any(axis=1) if len(a) else keep
    idx = np.nonzero(keep)[0]
    path = np.vstack([np.zeros((1, 2)), record.ego_future.xy])
    if idx.size:
        d = np.linalg.norm(a.center_m[idx, None, :2] - path[None], axis=-1).min(axis=1)
        idx = idx[np.argsort(d, kind="stable")[:max_agents]]
    n, t = idx.size, fut.xy.shape[1]
    xy = np.where(fut.valid[idx][..., None], fut.xy[idx], np.nan)  # (N, T, 2)
    yaw = np.where(fut.valid[idx], fut.yaw_rad[idx], np.nan)
    frac = (np.arange(1, t + 1) / t)[None, None, :]  # offsets grow to their value at 3 s
    d_lon = rng.normal(scale=2.0, size=(n, modes, 1))
    d_lat = rng.normal(scale=1.0, size=(n, modes, 1))
    d_lon[:, 0] = d_lat[:, 0] = 0.0
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    mxy = np.repeat(xy[:, None], modes, axis=1)
    mxy[..., 0] += frac * (d_lon * c - d_lat * s)
    mxy[..., 1] += frac * (d_lon * s + d_lat * c)
    myaw = np.repeat(yaw[:, None], modes, axis=1) + rng.normal(scale=0.05, size=(n, modes, t))
    myaw[:, 0] = yaw
    scores = np.full((n, modes), 0.5 / max(modes - 1, 1))
    scores[:, 0] = 0.5 if modes > 1 else 1.0
    return {
        "agent_xy": mxy,
        "agent_yaw_rad": myaw,
        "agent_size_lw_m": a.size_wlh_m[idx][:, [1, 0]],
        "agent_scores": scores,
        "agent_current_xy": a.center_m[idx, :2],
        "agent_current_yaw_rad": a.yaw_rad[idx],
    }


def bench_inputs(
    records: Sequence[SampleRecord],
    num_samples: int,
    seed: int = 0,
    noise_m: tuple[float, float] = (0.15, 0.5),
    jump_prob: float = 0.1,
    max_agents: int = 10,
    modes: int = 6,
) -> list[RefineInput]:
    """`num_samples` noisy-plan RefineInputs from `records` (module docstring); records
    without a complete GT future are skipped. noise_m: [m] range of the per-sample sigma."""
    usable = [r for r in records if r.fut_valid]
    if not usable:
        raise ValueError("bench_inputs: no record with a complete GT future")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(num_samples):
        r = usable[i % len(usable)]
        mv = r.map_vectors
        out.append(
            RefineInput(
                plan_xy=_noisy_plan(r, rng, noise_m, jump_prob),
                ego_velocity_mps=r.ego_state.velocity_mps,
                ego_accel_mps2=r.ego_state.accel_mps2,
                boundaries_xy=mv.points_m[mv.label == MapClass.BOUNDARY],
                sample_token=f"{r.sample_token}#{i // len(usable)}",
                **_forecasts(r, rng, max_agents, modes),
            )
        )
    return out
