# MetricsConfig (ppad_opt/metrics/metrics_config.py): planning-metric constants with sources
# (research/metrics_and_data.md §1). Planning frame: x right, y forward [m].
horizons_s: [1, 2, 3] # [s] reported horizons (VAD / ST-P3 / UniAD)
step_dt_s: 0.5 # [s] future keyframe spacing (nuScenes 2 Hz)
ego_length_m: 4.084 # [m] VAD metric_stp3.py ego_length / ST-P3 EGO.HEIGHT
ego_width_m: 1.85 # [m] VAD metric_stp3.py ego_width / ST-P3 EGO.WIDTH
ego_center_ahead_m: 0.5 # [m] ego box centre ahead of the LiDAR origin (VAD evaluate_single_coll)
grid_range_m: 50.0 # [m] grid half extent, X_BOUND = Y_BOUND = [-50, 50] (VAD / ST-P3 / UniAD)
grid_cell_m: 0.5 # [m] cell size -> 200 x 200 (VAD / ST-P3 / UniAD)
perception_range_m: [15.0, 30.0] # [m] |x|, |y| of agent centres kept at t0, inclusive (VAD CustomObjectRangeFilter)
grid_category_prefixes: [vehicle., human.] # VAD/ST-P3 classes, by category name (not index)
grid_detection_classes_only: true # VAD CustomObjectNameFilter keeps the 10 detection classes
min_lidar_pts: 1 # [-] VAD LoadAnnotations3D keeps num_lidar_pts > 0 (grid only)
uniad_vehicle_classes: [car, bus, construction_vehicle, bicycle, motorcycle, truck, trailer] # UniAD occflow only_vehicle
box_category_prefixes: [vehicle., human.] # exact box detector classes (ours, as grid)
heading_min_step_m: 1.0 # [m] segment heading held below this step (BEV-Planner)
predicted_min_prob: 0.1 # [-] forecast modes with P(detection) x P(mode) below it are not obstacles (as refine)
speed_bucket_edges_mps: [5.0, 10.0] # [m/s] speed slices 0-5, 5-10, 10+ (ours)
knot_dt_s: 0.1 # [s] densification step for the kinematic checks (REFINE.md)
kinematics:
  max_speed_mps: 16.7 # [m/s] 60 km/h: 50 km/h urban limit plus margin (ours)
  max_accel_mps2: 2.40 # [m/s^2] nuPlan ego_is_comfortable max_lon_accel
  max_decel_mps2: 4.05 # [m/s^2] nuPlan min_lon_accel = -4.05
  max_lat_accel_mps2: 4.89 # [m/s^2] nuPlan max_abs_lat_accel
  max_jerk_mps3: 8.37 # [m/s^3] |jerk vector|, nuPlan max_abs_mag_jerk
  max_curvature_per_m: 0.2 # [1/m] 5 m turning radius ~ tan(30 deg) / 2.588 m wheelbase
  max_yaw_rate_rps: 0.95 # [rad/s] nuPlan max_abs_yaw_rate
