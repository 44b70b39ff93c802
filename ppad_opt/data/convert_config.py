"""Configuration of `ppad convert` (devkit dataroot -> SampleRecord cache).

Mirrored field by field by `configs/data/convert.yaml`. Every value names its source; the
VAD converter is `tools/data_converter/vad_nuscenes_converter.py` and its map code
`VectorizedLocalMap` (see ../shared/research/metrics_and_data.md §2).
"""

from dataclasses import dataclass

from ppad_opt.types import CAMERA_CHANNELS


@dataclass(frozen=True)
class ConvertConfig:
    """What the converter extracts per keyframe, and the ego-vehicle constants it needs."""

    # VAD `fut_ts=6`: 6 keyframes at 2 Hz = 3 s of future.
    future_steps: int = 6
    # VAD `his_ts=2`: the 2 previous keyframes.
    past_steps: int = 2
    # VAD / ST-P3 / UniAD command rule on the last future waypoint's lateral x [m].
    command_threshold_m: float = 2.0
    # VAD `patch_size` from pc_range [-15, -30, -2, 15, 30, 2]: 60 m along y (forward, +-30 m)
    # and 30 m along x (lateral, +-15 m).
    map_patch_forward_m: float = 60.0
    map_patch_lateral_m: float = 30.0
    # VAD `map_fixed_ptsnum_per_gt_line = 20`, uniform in arc length.
    map_points: int = 20
    # VAD `poly_geoms_to_instances`: road boundaries are clipped to the patch shrunk by 0.2 m.
    boundary_shrink_m: float = 0.2
    # VAD `ped_poly_geoms_to_instances`: crossings are clipped to the patch enlarged by 0.2 m.
    crossing_expand_m: float = 0.2
    # Grid [m] of the polygon unions (GEOS snap rounding); ours, not VAD's: it makes polygons
    # that share an edge up to float noise merge reproducibly (see map_vectors._ring_lines).
    map_grid_m: float = 1e-6
    # Renault Zoe wheelbase, VAD's `gt_ego_lcf_feat` curvature (2.588 m).
    wheelbase_m: float = 2.588
    # Steering-wheel angle / road-wheel angle; matches the world's EgoVehicleConfig.
    steering_ratio: float = 15.0
    # VAD's ego box (`gt_ego_lcf_feat` [5:7], the collision metric's 4.084 x 1.85 m).
    ego_length_m: float = 4.084
    ego_width_m: float = 1.85
    # Pose-difference fallback (no CAN): curvature = yaw rate / forward speed above this speed,
    # else 0 [m/s]; ours, a walking pace below which the ratio is mostly noise.
    min_speed_for_curvature_mps: float = 1.0
    # nuscenes-devkit `box_velocity(max_time_diff=1.5)` default [s].
    max_velocity_time_diff_s: float = 1.5
    # The camera channels stored per sample, in this order.
    cameras: tuple[str, ...] = CAMERA_CHANNELS

    def __post_init__(self) -> None:
        for name in ("future_steps", "past_steps", "map_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.map_points < 2:
            raise ValueError(f"map_points must be >= 2, got {self.map_points}")
        for name in (
            "command_threshold_m",
            "map_patch_forward_m",
            "map_patch_lateral_m",
            "map_grid_m",
            "wheelbase_m",
            "steering_ratio",
            "ego_length_m",
            "ego_width_m",
            "max_velocity_time_diff_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        smallest = min(self.map_patch_forward_m, self.map_patch_lateral_m)
        if not 0 <= 2 * self.boundary_shrink_m < smallest:
            raise ValueError(f"boundary_shrink_m {self.boundary_shrink_m} does not fit the patch")
        if not self.cameras:
            raise ValueError("cameras must name at least one channel")
