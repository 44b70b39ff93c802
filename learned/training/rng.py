"""Seeding and the RNG states a checkpoint carries (python, numpy, torch CPU and CUDA)."""

from __future__ import annotations

import random
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

__all__ = ["capture_rng_state", "restore_rng_state", "seed_everything", "stream_seed"]


def stream_seed(seed: int, *keys: int) -> int:
    """A 63-bit seed for the stream (`seed`, keys...) (e.g. the DataLoader of an epoch/rank)."""
    mixed = np.random.SeedSequence([seed, *keys]).generate_state(2, dtype=np.uint32)
    return int(mixed[0]) << 31 ^ int(mixed[1])


def seed_everything(seed: int) -> None:
    """Seed python's `random`, numpy's global RNG and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - the global RNG is what we must seed
    torch.manual_seed(seed)  # also seeds every CUDA device


def capture_rng_state() -> dict[str, Any]:
    """The global RNG states of this process (picklable; torch states as uint8 tensors)."""
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": _numpy_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng_state(state: Mapping[str, Any]) -> None:
    """Inverse of `capture_rng_state` (a CUDA state is restored only where CUDA is in use)."""
    random.setstate(_python_state(state["python"]))
    n = state["numpy"]
    key = np.asarray(torch.as_tensor(n["key"]).numpy(), dtype=np.uint32)
    legacy = ("MT19937", key, int(n["pos"]), int(n["has_gauss"]), float(n["gauss"]))
    np.random.set_state(legacy)  # noqa: NPY002 - restores the global RNG
    torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8).cpu())
    cuda = state.get("cuda")
    if cuda is not None and torch.cuda.is_available():
        n = min(len(cuda), torch.cuda.device_count())
        torch.cuda.set_rng_state_all([torch.as_tensor(s, dtype=torch.uint8) for s in cuda[:n]])


def _numpy_state() -> dict[str, Any]:
    """numpy's legacy global MT19937 state with the key as a torch tensor, so that checkpoints
    load with `torch.load(weights_only=True)` (which refuses numpy arrays)."""
    name, key, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002
    if name != "MT19937":
        raise RuntimeError(f"unexpected numpy global bit generator {name}")
    key64 = torch.from_numpy(np.asarray(key, dtype=np.int64))
    return {"key": key64, "pos": int(pos), "has_gauss": int(has_gauss), "gauss": float(gauss)}


def _python_state(value: Any) -> Any:
    """`random.setstate` wants tuples; a round trip through some loaders gives lists."""
    if isinstance(value, list):
        return tuple(_python_state(v) for v in value)
    return value
