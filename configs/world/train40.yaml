# WorldConfig, config_hash 2c212dbfb302
name: train40
version: v1.0-trainval
location: boston-seaport
num_train_scenes: 40
num_val_scenes: 0
scene_duration_s: 20.0
sim_dt_s: 0.1
keyframe_every: 5
min_ego_travel_m: 40.0
curation_attempts: 6
road_map:
  grid: [4, 4]
  spacing_m: [65.0, 105.0]
  jitter_m: 8.0
  origin_m: [150.0, 150.0]
  drop_edge_prob: 0.12
  curve_prob: 0.35
  curve_angle_deg: [12.0, 28.0]
  arterial_prob: 0.5
  lane_width_m: [3.3, 3.7]
  parking_prob: 0.5
  parking_width_m: 2.4
  sidewalk_width_m: 3.0
  crossing_width_m: 4.0
  crossing_prob: 0.85
  midblock_crossing_prob: 0.3
  speed_limit_mps: [11.2, 13.9]
  corner_radius_m: 5.0
traffic:
  vehicles_per_lane_km: 10.0
  vehicle_mix: {vehicle.car: 0.78, vehicle.truck: 0.07, vehicle.bus.rigid: 0.04, vehicle.motorcycle: 0.05,
    vehicle.bicycle: 0.04, vehicle.construction: 0.02}
  parked_fraction: 0.6
  parked_mix: {vehicle.car: 0.8, vehicle.truck: 0.07, vehicle.trailer: 0.04, vehicle.construction: 0.02,
    vehicle.motorcycle: 0.04, vehicle.bicycle: 0.03}
  construction_zones: 3
  pedestrians_per_sidewalk_km: 30.0
  pedestrian_speed_mps: [1.0, 1.6]
  pedestrian_wait_prob: 0.3
  jaywalk_prob: 0.03
  turn_probs: [0.5, 0.25, 0.25]
  driver:
    speed_factor: [0.85, 1.05]
    headway_s: [1.2, 1.8]
    min_gap_m: 2.0
    max_accel_mps2: 1.5
    comfort_decel_mps2: 2.0
    max_decel_mps2: 7.0
    max_lateral_accel_mps2: 2.0
    lane_change_duration_s: 3.5
    lane_change_safe_decel_mps2: 2.5
    discretionary_gain_mps: 1.5
    keep_lane_prob: 0.8
  warmup_s: 10.0
ego_expert:
  turn_probs: [0.1, 0.45, 0.45]
  driver:
    speed_factor: [0.9, 1.0]
    headway_s: [1.4, 1.6]
    min_gap_m: 2.0
    max_accel_mps2: 1.5
    comfort_decel_mps2: 2.0
    max_decel_mps2: 7.0
    max_lateral_accel_mps2: 2.0
    lane_change_duration_s: 3.5
    lane_change_safe_decel_mps2: 2.5
    discretionary_gain_mps: 1.5
    keep_lane_prob: 0.4
  parking_road_prob: 0.7
  showcase: true
sensors:
  image_width: 400
  jpeg_quality: 90
  lidar_beams: 32
  lidar_elevation_deg: [-30.67, 10.67]
  lidar_azimuth_steps: 1080
  lidar_max_range_m: 70.0
  lidar_sweeps_per_keyframe: 1
ego_vehicle: {length_m: 4.084, width_m: 1.85, height_m: 1.56, wheelbase_m: 2.588,
  rear_axle_to_center_m: 1.44, steering_ratio: 15.0}
