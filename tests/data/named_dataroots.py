"""Dataroots written by the procedural world (ppad_opt.world) for the data-pipeline tests.

Imported only by tests that first `pytest.importorskip` the world exporter and the named
scenes, so the data tests also run in a tree where those are not there yet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ppad_opt.world.export_map import write_map
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.world_config import RoadMapConfig

WORLD_LOCATION = "singapore-onenorth"


def world_dataroot(tmp_path: Path, seed: int = 3) -> tuple[Path, str]:
    """A map-only dataroot with a curvy 3 x 3 world road network (junctions, crossings)."""
    cfg = RoadMapConfig(grid=(3, 3), curve_prob=0.6, drop_edge_prob=0.2)
    road_map = generate_road_map(cfg, WORLD_LOCATION, np.random.default_rng(seed))
    root = tmp_path / "world_map"
    write_map(root, road_map, "ppad-data-tests", "mask")
    return root, WORLD_LOCATION
