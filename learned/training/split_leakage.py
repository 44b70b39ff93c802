"""Refuse to validate on the training samples (`data.allow_train_on_val` overrides it).

Training on `tc/val` and validating on `tc/val` gives validation numbers that measure
memorisation, with nothing to say so. Two caches leak into each other when their manifests
name the same split of the same dataset (dataroot, version, split), when they hold the same
converted content (same digest, e.g. a copied cache), or when they share any sample token
(e.g. a cache of every scene against the val split).
"""

from __future__ import annotations

from learned.training.train_config import TrainConfig
from ppad_opt.data.cache import Cache, content_digest, open_cache

__all__ = ["DataLeakageError", "check_train_val_split"]

_OVERRIDE = "use another data.val_cache, or set data.allow_train_on_val=true to train on it anyway"


class DataLeakageError(ValueError):
    """The train and val caches are the same split or share samples."""


def _split_name(cache: Cache) -> str:
    m = cache.manifest
    split = m.get("split") or "every scene"
    return f"split {split!r} of {m.get('version')} at {m.get('dataroot')}"


def check_train_val_split(cfg: TrainConfig) -> None:
    """Raise DataLeakageError (naming both caches and why) when the val cache of `cfg` is the
    train cache's split or shares samples with it, unless `data.allow_train_on_val`."""
    d = cfg.data
    if d.val_cache is None or d.allow_train_on_val:
        return
    train, val = open_cache(d.train_cache, verify=False), open_cache(d.val_cache, verify=False)
    names = f"data.train_cache {d.train_cache} and data.val_cache {d.val_cache}"
    tm, vm = train.manifest, val.manifest
    same_split = all(tm.get(k) == vm.get(k) for k in ("dataroot", "version", "split"))
    same_content = content_digest(tm) == content_digest(vm)
    if same_split or same_content:
        raise DataLeakageError(f"{names} are the same data ({_split_name(val)}): {_OVERRIDE}")
    shared = sorted(set(train.tokens) & set(val.tokens))
    if shared:
        raise DataLeakageError(
            f"{names} share {len(shared)} of the {len(val)} val samples (e.g. sample "
            f"{shared[0]}; train: {_split_name(train)}, val: {_split_name(val)}): {_OVERRIDE}"
        )
