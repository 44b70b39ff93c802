# ConvertConfig (ppad_opt/data/convert_config.py): what `ppad convert` extracts per keyframe.
future_steps: 6 # [keyframes at 2 Hz] VAD fut_ts
past_steps: 2 # [keyframes] VAD his_ts
command_threshold_m: 2.0 # [m] last future waypoint |x| for a turn command (VAD/ST-P3/UniAD)
map_patch_forward_m: 60.0 # [m] along y, +-30 m (VAD pc_range)
map_patch_lateral_m: 30.0 # [m] along x, +-15 m (VAD pc_range)
map_points: 20 # [points per vector] VAD map_fixed_ptsnum_per_gt_line
boundary_shrink_m: 0.2 # [m] boundary clip box shrink (VAD poly_geoms_to_instances)
crossing_expand_m: 0.2 # [m] crossing clip box enlargement (VAD ped_poly_geoms_to_instances)
map_grid_m: 1.0e-6 # [m] snap-rounding grid of polygon unions (ours: reproducible merges)
wheelbase_m: 2.588 # [m] Renault Zoe (VAD gt_ego_lcf_feat)
steering_ratio: 15.0 # [-] steering-wheel / road-wheel angle (world EgoVehicleConfig)
ego_length_m: 4.084 # [m] VAD ego box
ego_width_m: 1.85 # [m] VAD ego box
min_speed_for_curvature_mps: 1.0 # [m/s] pose fallback: curvature = yaw rate / speed above it
max_velocity_time_diff_s: 1.5 # [s] nuscenes-devkit box_velocity default
cameras: [CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT, CAM_BACK_RIGHT]
