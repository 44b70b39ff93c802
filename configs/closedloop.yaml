# ClosedLoopConfig (ppad_opt/closedloop/config.py): how `ppad closedloop` drives and scores the
# val scenes, units in brackets. Unknown keys are errors. Design: shared/design/CLOSEDLOOP.md.
start_keyframe: 4 # [keyframes] start 2 s into each val scene (the queue and past exist)
duration_s: 15.0 # [s] simulated per scenario
replan_every_s: 0.5 # [s] between planner calls (the networks' 2 Hz keyframes)
command_horizon_s: 3.0 # [s] route look-ahead of the live command (the converter's 3 s future)
bicycle: # the ego's kinematic bicycle (nuScenes Renault Zoe), nuPlan's delays
  wheelbase_m: 2.588 # [m]
  max_steer_rad: 0.59 # [rad] road-wheel angle (10.56 m kerb-to-kerb turning circle)
  max_steer_rate_rps: 0.4 # [rad/s] road-wheel rate (CommonRoad vehicle models)
  max_accel_mps2: 3.5 # [m/s^2] 0-50 km/h in about 4 s
  max_decel_mps2: 7.0 # [m/s^2] the world's physical braking limit
  accel_time_constant_s: 0.2 # [s] nuPlan accel_time_constant
  steer_time_constant_s: 0.05 # [s] nuPlan steering_angle_time_constant
tracker: # nuPlan's LQR tracker
  q_longitudinal: 30.0 # [-] speed error weight (nuPlan 10 at 10 Hz replanning; 30 at 2 Hz)
  r_longitudinal: 1.0 # [-] acceleration weight
  q_lateral: [1.0, 10.0, 0.0] # [-] lateral error, heading error, steering angle weights
  r_lateral: 1.0 # [-] steering-rate weight
  tracking_horizon: 10 # [steps] LQR horizon
  discretization_s: 0.1 # [s] LQR step
  jerk_penalty: 0.0001 # [-] speed-profile fit regularisation
  curvature_rate_penalty: 0.01 # [-] curvature-profile fit regularisation
  stopping_proportional_gain: 0.5 # [1/s] P gain below the stopping speed
  stopping_velocity: 0.2 # [m/s] the stopping controller takes over below this
  steer_delay_compensation: true # divide the rate by the bicycle's steering lag (off: nuPlan's)
  knot_speed_gain_per_s: 1.0 # [1/s] speed feedback on knot references (refined plans), acceleration fed forward
metrics: # thresholds of the closed-loop metrics (ppad_opt/closedloop/metrics/)
  stopped_speed_mps: 0.05 # [m/s] ego / agent counted as stopped (nuPlan 5e-2)
  agent_behind_deg: 150.0 # [deg] agent centre this far off the ego heading: behind
  agent_ahead_deg: 30.0 # [deg] agent centre within this of the ego heading: ahead
  object_collision_score: 0.5 # [-] NC after an at-fault hit of a static object (NAVSIM)
  dac_max_violation_m: 0.3 # [m] a corner this far outside the drivable area
  ddc_window_s: 1.0 # [s] window of the movement along the lane direction
  ddc_compliance_m: 2.0 # [m] against the lane below this: score 1
  ddc_violation_m: 6.0 # [m] against the lane below this: 0.5, else 0
  ep_min_progress_m: 2.0 # [m] progress floor of the ratio (nuPlan score_progress_threshold)
  making_progress_min_ratio: 0.2 # [-] EP needed to count as making progress
  ttc_step_s: 0.1 # [s] projection step
  ttc_horizon_s: 3.0 # [s] projection horizon
  ttc_least_min_s: 0.95 # [s] every step's TTC must exceed this
  ttc_stopped_speed_mps: 0.005 # [m/s] a slower ego has no TTC
  slc_max_overspeed_mps: 2.23 # [m/s] mean overspeed over the scenario giving score 0
  min_lon_accel_mps2: -4.05 # [m/s^2] nuPlan ego_is_comfortable
  max_lon_accel_mps2: 2.4 # [m/s^2]
  max_abs_lat_accel_mps2: 4.89 # [m/s^2]
  max_abs_yaw_rate_rps: 0.95 # [rad/s]
  max_abs_yaw_accel_rps2: 1.93 # [rad/s^2]
  max_abs_lon_jerk_mps3: 4.13 # [m/s^3]
  max_abs_jerk_mps3: 8.37 # [m/s^3]
  kinematic_limits: # the executed trajectory's kinematic check (the refine layer's limits)
    max_speed_mps: 16.7 # [m/s]
    max_accel_mps2: 2.4 # [m/s^2]
    max_decel_mps2: 4.05 # [m/s^2]
    max_lat_accel_mps2: 4.89 # [m/s^2]
    max_jerk_mps3: 8.37 # [m/s^3]
    max_curvature_per_m: 0.2 # [1/m]
    max_yaw_rate_rps: 0.95 # [rad/s]
