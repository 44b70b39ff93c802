# RefineConfig (refine/config.py): every limit, weight and solver setting of the refine layer,
# units in brackets. Planning frame: LiDAR_TOP at t0, x right, y forward [m]. Unknown keys are
# errors. Evidence behind the defaults: shared/research/refinement.md §1, §4, §5.
plan_dt_s: 0.5 # [s] spacing of the learned waypoints (nuScenes 2 Hz keyframes)
knot_dt_s: 0.1 # [s] QP knot spacing (research §1; the metrics' densification)
horizon_s: 3.0 # [s] planning horizon (6 waypoints x 0.5 s)
limits: # hard kinematic limits, the same KinematicLimits the metrics check
  max_speed_mps: 16.7 # [m/s] 60 km/h: a 50 km/h urban limit plus margin (ours)
  max_accel_mps2: 2.4 # [m/s^2] nuPlan max_lon_accel
  max_decel_mps2: 4.05 # [m/s^2] nuPlan min_lon_accel = -4.05
  max_lat_accel_mps2: 4.89 # [m/s^2] nuPlan max_abs_lat_accel
  max_jerk_mps3: 8.37 # [m/s^3] |jerk vector|, nuPlan max_abs_mag_jerk
  max_curvature_per_m: 0.2 # [1/m] 5 m turning radius ~ tan(30 deg) / 2.588 m (Zoe)
  max_yaw_rate_rps: 0.95 # [rad/s] nuPlan max_abs_yaw_rate
lat_accel_floor_mps2: 0.002 # [m/s^2] lateral row bound floor: kappa_max (0.1 m/s)^2
max_heading_deviation_rad: 0.35 # [rad] velocity cone about the linearisation heading per pass (20 deg; SCP passes move the heading further)
row_margin: 0.03 # [-] kinematic rows tightened by this fraction of each limit: they are linearised along a heading, and the re-check uses the result's own heading
first_pass_row_margin: 0.1 # [-] the same in the first pass, whose heading (the smoothed plan's, not an answer's) is the least sure: 0.03 -> 0.1 solves 60% -> 70% of the bench samples in one pass; later passes use row_margin
w_track_lon: 1.0 # [1/m^2] longitudinal (tangent) tracking error of the learned plan
w_track_lat: 4.0 # [1/m^2] lateral (normal) tracking error, > lon: drift costs more
w_jerk: 0.02 # [s^6/m^2] |jerk|^2 per interval
w_accel: 0.05 # [s^4/m^2] |accel - the learned plan's accel|^2 per knot
w_slack: 100.0 # [1/m^2] quadratic slack penalty (w (s^2 + s), research §1)
w_slack_linear: 300.0 # [1/m] linear slack penalty: exact while it exceeds the rows' multipliers (about 200 for a hard stop), so a slack is used only when unavoidable
agent_score_threshold: 0.1 # [-] modes with a lower score get no rows
max_agents: 10 # [-] agents considered (nearest to the plan first)
max_modes: 6 # [-] modes per agent considered (highest score first)
collision_slots: 10 # [-] (agent, mode) row blocks in the QP (fixed sparsity)
activation_radius_m: 10.0 # [m] a row is active when the agent is this close
ego_length_m: 4.084 # [m] ego footprint (VAD metric_stp3.py / ST-P3)
ego_width_m: 1.85 # [m] ego footprint (VAD metric_stp3.py / ST-P3)
ego_center_ahead_m: 0.5 # [m] footprint centre ahead of the LiDAR origin (VAD)
collision_margin_m: 0.3 # [m] clearance added to each collision half-plane (ours)
swerve_max_m: 1.0 # [m] largest push per knot to pass an agent on another side (ours)
boundary_margin_m: 0.2 # [m] clearance of the footprint from a boundary (ours)
boundary_activation_m: 3.0 # [m] a boundary row is active this close (ours)
boundary_rows_per_side: 2 # [-] nearest segments per side and knot with a row (a corner needs both)
scp_passes: 8 # [-] 1..8 QP solves, re-linearised around the last solution (acceleration bounds tightened where the re-check failed); stops at the first answer that passes the checks
stop_freeze_speed_mps: 1.5 # [m/s] passes >= 2: the final knots slower than this keep one heading (a stopping car moves straight; at low speed kappa = a_lat / v^2)
scp_speed_factor: 0.7 # [-] passes >= 2 bound lateral rows at this fraction of min(previous answer's, learned plan's) speed: curvature = a_lat / v^2 if it brakes further
trust_region_m: 2.0 # [m] |p_k - p_lin_k| per axis on passes after the first
escape_passes: 6 # [-] an answer that still overlaps an agent gets up to this many more passes from the first collision-free escape of the ego (refine/unavoidable.py; the brake when none is clear and no pass met the limits), each around the previous answer while that breaks a limit or collides; 0: none
escape_grid: 9 # [-] points per axis of the grid escapes tried when none of the named ones is clear (refine/unavoidable.py: 5 n^2 escapes); 0: the named ones only
escape_grid_fine: 21 # [-] the same for a finer grid tried when that one has none clear either but some escape stays clear of the agents for escape_fine_after_s (2205 escapes at 21); 0: none
escape_fine_after_s: 2.0 # [s] (see escape_grid_fine)
clear_margin_m: 0.2 # [m] the margin of the hard collision rows of an escape pass linearised around a collision-free answer (problem.Linearisation.hard_clear)
backend: osqp # "osqp" (persistent OSQP, the fast path) | "qpsolvers" | "nlp"
fcl_report: false # python-fcl discrete + continuous checks of the learned and the returned trajectory in the violation reports (slow: for reports, not the timed path)
qp_solver: osqp # qpsolvers backend: any name in qpsolvers.available_solvers
eps_abs: 1.0e-03 # [-] OSQP absolute tolerance (a solve that meets it but misses a hard row by > accept_tolerance continues with eps / 10, then eps / 100)
eps_rel: 1.0e-04 # [-] OSQP relative tolerance (at 1e-3 ~12% of the bench answers were > 1% above the optimum: |A z| is tens of metres, so eps_rel sets the residual)
polishing: true # OSQP solution polishing
osqp_alpha: 1.6 # [-] OSQP over-relaxation (its default; 1.8 saves ~15% iterations on the bench but fails a cold qpsolvers solve in tests/refine/test_backends.py)
osqp_adaptive_rho_interval: 25 # [-] OSQP iterations between rho updates (its default 0 times them by a share of the setup time: answers would depend on the clock)
osqp_adaptive_rho_tolerance: 2.0 # [-] OSQP rho update threshold (default 5; 2 needs ~20% fewer iterations on the bench problems)
max_iter: 400 # [-] OSQP iteration cap per solve (the deterministic limit); a pass whose OSQP answer is not "solved" with every hard row held then goes to stall_solver
stall_solver: piqp # the interior-point solver (a qpsolvers name) that solves a pass OSQP stalls on; "none": OSQP alone (its answer or fallback)
time_limit_s: 0.0 # [s] OSQP wall-clock limit per pass, 0 = none: a wall-clock limit makes answers depend on the machine's load; set it for real-time use
accept_tolerance: 1.0e-03 # [row units] hard-row violation allowed on accepted results
kinematic_fallback: true # an answer still failing the kinematic re-check after the last pass falls back to the learned plan (accepted = feasible); false returns it, flagged in its violation report
