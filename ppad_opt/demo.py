"""`ppad demo` / `make demo`: the end-to-end job on the embedded demo world.

At this stage of the project: generate the seeded demo world (a nuScenes v1.0-trainval
dataroot), convert its train and val splits with the devkit, and summarise both caches. Each
stage is skipped when its output exists (resumable), unless `overwrite`.
"""

import json
from dataclasses import asdict
from pathlib import Path

from ppad_opt.atomic import atomic_write_json
from ppad_opt.config import config_hash
from ppad_opt.data.cache import CacheError, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.data.summary import dataset_summary, format_summary
from ppad_opt.world.generate import generate_world
from ppad_opt.world.presets import DEMO


def _world_is_current(dataroot: Path, seed: int) -> bool:
    meta = dataroot / "ppad_world.json"
    if not meta.exists():
        return False
    info = json.loads(meta.read_text())
    return bool(f"/{config_hash(DEMO)}/{seed}" in str(info.get("namespace", "")))


def run_demo(out: Path, seed: int = 0, overwrite: bool = False) -> int:
    """Run the demo into `out`; prints the summaries and returns the exit status."""
    dataroot = out / "world"
    new_world = overwrite or not _world_is_current(dataroot, seed)
    if new_world:
        stats = generate_world(DEMO, seed, dataroot, overwrite=True)
        print(f"world: {stats.samples} samples in {stats.scenes} scenes, "
              f"{stats.samples_per_s:.1f} samples/s -> {dataroot}")  # fmt: skip
    else:
        print(f"world: {dataroot} is up to date (seed {seed})")
    summaries = {}
    for split in ("train", "val"):
        cache_dir = out / "cache" / split
        try:
            cache = open_cache(cache_dir)
            fresh = new_world
        except CacheError:
            fresh = True
        if fresh:
            convert(dataroot, DEMO.version, cache_dir, split=split, overwrite=True)
            cache = open_cache(cache_dir)
        summary = dataset_summary(cache)
        summaries[split] = asdict(summary) | {"turn_fraction": summary.turn_fraction}
        print(format_summary(summary, title=f"demo {split} ({cache_dir})"))
    atomic_write_json(out / "summary.json", summaries, indent=2)
    print(f"summary written to {out / 'summary.json'}")
    return 0
