"""`MetricsConfig`: every constant of the planning metrics, with its source.

Mirrored by `configs/metrics.yaml` (a test loads it and compares it with the defaults).
Sources: VAD `projects/mmdet3d_plugin/VAD/planner/metric_stp3.py` and its test pipeline,
ST-P3 `stp3/config.py`, UniAD `planning_metrics.py` / `occflow_label.py`, BEV-Planner
`metric_stp3.py` (research/metrics_and_data.md §1).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from ppad_opt.kinematics import KinematicLimits

__all__ = ["CONVENTIONS", "DETECTORS", "MetricsConfig"]

# Collision detectors (collision.py): VAD/ST-P3 grid, UniAD grid, exact oriented boxes.
DETECTORS: tuple[str, ...] = ("grid", "grid_uniad", "box")
# Aggregation conventions (aggregate.py).
CONVENTIONS: tuple[str, ...] = ("stp3", "uniad")


@dataclass(frozen=True)
class MetricsConfig:
    """Planning-metric constants (frames: planning frame, x right / y forward, metres)."""

    # --- time
    horizons_s: tuple[int, ...] = (1, 2, 3)  # [s] reported horizons (VAD/ST-P3/UniAD)
    step_dt_s: float = 0.5  # [s] future keyframe spacing (nuScenes 2 Hz)
    # --- ego footprint
    ego_length_m: float = 4.084  # [m] VAD metric_stp3.py L14 / ST-P3 EGO.HEIGHT
    ego_width_m: float = 1.85  # [m] VAD metric_stp3.py L14 / ST-P3 EGO.WIDTH
    ego_center_ahead_m: float = 0.5  # [m] box centre ahead of the LiDAR origin (VAD L159-240)
    # --- BEV grid (grid, grid_uniad)
    grid_range_m: float = 50.0  # [m] half extent, X_BOUND = Y_BOUND = [-50, 50] (VAD L19-21)
    grid_cell_m: float = 0.5  # [m] cell size -> 200 x 200 (VAD / ST-P3 / UniAD)
    # --- VAD occupancy (grid)
    # [m] |x|, |y| of the centre at t0, inclusive (VAD CustomObjectRangeFilter, pc_range)
    perception_range_m: tuple[float, float] = (15.0, 30.0)
    grid_category_prefixes: tuple[str, ...] = ("vehicle.", "human.")  # by name (ST-P3; §1.5)
    grid_detection_classes_only: bool = True  # VAD CustomObjectNameFilter: the 10 classes
    min_lidar_pts: int = 1  # [-] VAD LoadAnnotations3D keeps num_lidar_pts > 0 (grid only)
    # --- UniAD occupancy (grid_uniad): detection names (occflow_label.py only_vehicle=True)
    uniad_vehicle_classes: tuple[str, ...] = (
        "car",
        "bus",
        "construction_vehicle",
        "bicycle",
        "motorcycle",
        "truck",
        "trailer",
    )
    # --- exact box detector (box) and curb
    box_category_prefixes: tuple[str, ...] = ("vehicle.", "human.")  # as grid (ours)
    heading_min_step_m: float = 1.0  # [m] BEV-Planner: segment heading held below this step
    # --- collisions with the plans' own forecasts (predicted_collision.py)
    predicted_min_prob: float = 0.1  # [-] P(det) x P(mode) to count (refine agent_score_threshold)
    # --- slices
    speed_bucket_edges_mps: tuple[float, ...] = (5.0, 10.0)  # [m/s] -> 0-5, 5-10, 10+ (ours)
    # --- kinematics of the densified plan (kinematics.py)
    knot_dt_s: float = 0.1  # [s] densification step (REFINE.md)
    kinematics: KinematicLimits = field(default_factory=KinematicLimits)

    def __post_init__(self) -> None:
        if not self.horizons_s or any(h <= 0 for h in self.horizons_s):
            raise ValueError(f"horizons_s: expected positive horizons, got {self.horizons_s}")
        for name in ("step_dt_s", "ego_length_m", "ego_width_m", "grid_range_m", "grid_cell_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")
        if not 0.0 <= self.predicted_min_prob <= 1.0:
            raise ValueError(
                f"predicted_min_prob: expected in [0, 1], got {self.predicted_min_prob}"
            )
        steps = [h / self.step_dt_s for h in self.horizons_s]
        if any(abs(s - round(s)) > 1e-9 for s in steps):
            raise ValueError(f"horizons_s {self.horizons_s} are not multiples of step_dt_s")
        cells = 2 * self.grid_range_m / self.grid_cell_m
        if abs(cells - round(cells)) > 1e-9:
            raise ValueError("grid_range_m * 2 must be a multiple of grid_cell_m")
        edges = self.speed_bucket_edges_mps
        if any(b <= a for a, b in itertools.pairwise(edges)) or any(e <= 0 for e in edges):
            raise ValueError(f"speed_bucket_edges_mps: expected increasing > 0, got {edges}")

    @property
    def horizon_steps(self) -> tuple[int, ...]:
        """Step count 2k of each horizon k s (1-based index of the last step)."""
        return tuple(round(h / self.step_dt_s) for h in self.horizons_s)

    @property
    def num_steps(self) -> int:
        """T: plan / GT steps the metrics use (the longest horizon)."""
        return max(self.horizon_steps)

    @property
    def grid_size(self) -> int:
        """Cells per side (200)."""
        return round(2 * self.grid_range_m / self.grid_cell_m)

    @property
    def horizon_keys(self) -> tuple[str, ...]:
        """Result keys "1s", "2s", "3s" and "avg"."""
        return (*(f"{h}s" for h in self.horizons_s), "avg")

    def speed_bucket(self, speed_mps: float) -> str:
        """Slice name of an ego speed, e.g. "speed:0-5", "speed:10+"."""
        lo = 0.0
        for edge in self.speed_bucket_edges_mps:
            if speed_mps < edge:
                return f"speed:{lo:g}-{edge:g}"
            lo = edge
        return f"speed:{lo:g}+"

    def speed_buckets(self) -> tuple[str, ...]:
        """All speed slice names, slowest first."""
        lows = (0.0, *self.speed_bucket_edges_mps)
        return tuple(self.speed_bucket(v) for v in lows)
