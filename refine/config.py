"""`RefineConfig`: every limit, weight and solver setting of the refine layer, with units.

Mirrored field by field by `configs/refine.yaml` (a test loads it and compares); load it with
``ppad_opt.config.load_config("configs/refine.yaml", RefineConfig)``. Frames: the planning frame
(LiDAR_TOP at t0: x right, y forward) [m]. Research and prototype numbers behind the defaults:
shared/research/refinement.md §1, §4, §5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ppad_opt.kinematics import KinematicLimits
from refine.exceptions import RefineConfigError

__all__ = ["BACKENDS", "RefineConfig"]

BACKENDS: tuple[str, ...] = ("osqp", "qpsolvers", "nlp")


@dataclass(frozen=True)
class RefineConfig:
    """Refinement QP settings (REFINE.md "Formulation").

    Time grid: knots k = 0..K-1 every `knot_dt_s` over `horizon_s` (K = 31 by default); the
    learned plan has waypoints every `plan_dt_s` (6 by default), read back at k = 5, 10, ..., 30.

    Hard rows (`limits`, the same `KinematicLimits` the metrics check): speed, longitudinal
    acceleration/deceleration, lateral acceleration (tightened per knot to
    min(max_lat_accel, max_curvature * v_lin^2, max_yaw_rate * v_lin), v_lin the linearisation
    speed) and the jerk vector (an inscribed octagon of radius `max_jerk_mps3`, exact in any
    heading). Curvature and yaw rate are re-checked on the result.
    """

    # --- time grid
    plan_dt_s: float = 0.5  # [s] spacing of the learned waypoints (nuScenes 2 Hz keyframes)
    knot_dt_s: float = 0.1  # [s] QP knot spacing (research §1; the metrics' densification)
    horizon_s: float = 3.0  # [s] planning horizon (6 waypoints x 0.5 s)

    # --- hard kinematic rows
    limits: KinematicLimits = field(default_factory=KinematicLimits)
    lat_accel_floor_mps2: float = 0.002  # [m/s^2] lateral row bound floor: kappa_max (0.1 m/s)^2
    # (curvature stays bounded down to a crawl; below it the yaw-rate rows hold a_lat)
    max_heading_deviation_rad: float = 0.35  # [rad] velocity cone about the linearisation
    # heading per pass (20 deg; SCP passes move the heading further)
    row_margin: float = 0.03  # [-] kinematic rows tightened by this fraction of each limit:
    # they are linearised along a heading, and the re-check uses the result's own heading
    first_pass_row_margin: float = 0.1  # [-] the same in the first pass, whose heading (the
    # smoothed plan's, not an answer's) is the least sure: 0.03 -> 0.1 solves 60% -> 70% of
    # the bench samples in one pass; later passes use row_margin

    # --- cost weights (0.5 z'Pz + q'z, per knot; research §1 prototype weights)
    w_track_lon: float = 1.0  # [1/m^2] longitudinal (tangent) tracking error of the learned plan
    w_track_lat: float = 4.0  # [1/m^2] lateral (normal) tracking error, > lon: drift costs more
    w_jerk: float = 0.02  # [s^6/m^2] |jerk|^2 per interval
    w_accel: float = 0.05  # [s^4/m^2] |accel - the learned plan's accel|^2 per knot
    w_slack: float = 100.0  # [1/m^2] quadratic slack penalty (w (s^2 + s), research §1)
    w_slack_linear: float = 300.0  # [1/m] linear slack penalty: exact while it exceeds the
    # rows' multipliers (about 200 for a hard stop), so a slack is used only when unavoidable

    # --- predicted agents
    agent_score_threshold: float = 0.1  # [-] modes with a lower score get no rows
    max_agents: int = 10  # [-] agents considered (nearest to the plan first)
    max_modes: int = 6  # [-] modes per agent considered (highest score first)
    collision_slots: int = 10  # [-] (agent, mode) row blocks in the QP (fixed sparsity)
    activation_radius_m: float = 10.0  # [m] a row is active when the agent is this close
    ego_length_m: float = 4.084  # [m] ego footprint (VAD metric_stp3.py / ST-P3)
    ego_width_m: float = 1.85  # [m] ego footprint (VAD metric_stp3.py / ST-P3)
    ego_center_ahead_m: float = 0.5  # [m] footprint centre ahead of the LiDAR origin (VAD)
    collision_margin_m: float = 0.3  # [m] clearance added to each collision half-plane (ours)
    swerve_max_m: float = 1.0  # [m] largest push per knot to pass an agent on another side (ours)

    # --- road boundaries
    boundary_margin_m: float = 0.2  # [m] clearance of the footprint from a boundary (ours)
    boundary_activation_m: float = 3.0  # [m] a boundary row is active this close (ours)
    boundary_rows_per_side: int = 2  # [-] nearest segments per side and knot with a row (a
    # corner needs both of its segments)

    # --- sequential convex programming
    scp_passes: int = 8  # [-] 1..8 QP solves, re-linearised around the last solution (the
    # acceleration bounds tightened where the re-check failed); stops at the first answer that
    # passes the checks (most samples need one)
    stop_freeze_speed_mps: float = 1.5  # [m/s] passes >= 2: the final knots slower than this
    # keep one heading (a stopping car moves straight; at low speed kappa = a_lat / v^2)
    scp_speed_factor: float = 0.7  # [-] passes >= 2 bound lateral rows at this fraction of
    # min(previous answer's, learned plan's) speed: curvature = a_lat / v^2 if it brakes further
    trust_region_m: float = 2.0  # [m] |p_k - p_lin_k| per axis on passes after the first
    escape_passes: int = 6  # [-] an answer that still overlaps an agent gets up to this many
    # more passes from the first collision-free escape of the ego (`refine/unavoidable.py`;
    # the brake when none is clear and no pass met the limits), each around the previous
    # answer while that breaks a limit or collides; 0: none
    escape_grid: int = 9  # [-] points per axis of the grid escapes tried when none of the
    # named ones is clear (`refine/unavoidable.py`: 5 n^2 escapes); 0: the named ones only
    escape_grid_fine: int = 21  # [-] the same for a finer grid tried when that one has none
    # clear either but some escape stays clear of the agents for escape_fine_after_s (2205
    # escapes at 21); 0: none
    escape_fine_after_s: float = 2.0  # [s] (see escape_grid_fine)
    clear_margin_m: float = 0.2  # [m] the margin of the hard collision rows of an escape pass
    # linearised around a collision-free answer (`problem.Linearisation.hard_clear`)

    # --- backend
    backend: str = "osqp"  # "osqp" (persistent OSQP, the fast path) | "qpsolvers" | "nlp"
    fcl_report: bool = False  # python-fcl discrete + continuous checks of the learned and the
    # returned trajectory in the violation reports (slow: for reports, not the timed path)
    qp_solver: str = "osqp"  # qpsolvers backend: any name in qpsolvers.available_solvers

    # --- OSQP (research §3; tolerances are in unscaled row units, research §5)
    eps_abs: float = 1e-3  # [-] OSQP absolute tolerance (a solve that meets it but misses a
    # hard row by > accept_tolerance continues with eps / 10, then eps / 100)
    eps_rel: float = 1e-4  # [-] OSQP relative tolerance (at 1e-3 ~12% of the bench answers
    # were > 1% above the optimum: |A z| is tens of metres, so eps_rel sets the residual)
    polishing: bool = True  # OSQP solution polishing
    osqp_alpha: float = 1.6  # [-] OSQP over-relaxation (its default; 1.8 saves ~15% iterations
    # on the bench but fails a cold qpsolvers solve in tests/refine/test_backends.py)
    osqp_adaptive_rho_interval: int = 25  # [-] OSQP iterations between rho updates (its
    # default 0 times them by a share of the setup time: answers would depend on the clock)
    osqp_adaptive_rho_tolerance: float = 2.0  # [-] OSQP rho update threshold (default 5;
    # 2 needs ~20% fewer iterations on the bench problems)
    max_iter: int = 400  # [-] OSQP iteration cap per solve (the deterministic limit); a pass
    # whose OSQP answer is not "solved" with every hard row held then goes to stall_solver
    stall_solver: str = "piqp"  # the interior-point solver (a qpsolvers name) that solves a
    # pass OSQP stalls on (`osqp_workspace.rescue`); "none": OSQP alone (its answer or fallback)
    time_limit_s: float = 0.0  # [s] OSQP wall-clock limit per pass, 0 = none: a wall-clock
    # limit makes answers depend on the machine's load; set it for real-time use
    accept_tolerance: float = 1e-3  # [row units] hard-row violation allowed on accepted results
    kinematic_fallback: bool = True  # an answer still failing the kinematic re-check after the
    # last pass falls back to the learned plan (the contract: accepted = feasible); false
    # returns it, its violations in `violations_after` (QP studies, tests)

    def __post_init__(self) -> None:
        positive = (
            "plan_dt_s",
            "knot_dt_s",
            "horizon_s",
            "lat_accel_floor_mps2",
            "w_track_lon",
            "w_track_lat",
            "w_slack",
            "ego_length_m",
            "ego_width_m",
            "eps_abs",
            "osqp_alpha",
            "osqp_adaptive_rho_tolerance",
            "accept_tolerance",
            "trust_region_m",
            "activation_radius_m",
            "scp_speed_factor",
            "max_heading_deviation_rad",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise RefineConfigError(
                    f"RefineConfig.{name}: expected > 0, got {getattr(self, name)}"
                )
        non_negative = (
            "row_margin",
            "first_pass_row_margin",
            "w_jerk",
            "w_accel",
            "w_slack_linear",
            "stop_freeze_speed_mps",
            "collision_margin_m",
            "clear_margin_m",
            "escape_fine_after_s",
            "swerve_max_m",
            "boundary_margin_m",
            "boundary_activation_m",
            "eps_rel",
            "time_limit_s",
            "agent_score_threshold",
            "ego_center_ahead_m",
        )
        for name in non_negative:
            if not getattr(self, name) >= 0:
                raise RefineConfigError(
                    f"RefineConfig.{name}: expected >= 0, got {getattr(self, name)}"
                )
        for name, lo in (
            ("max_agents", 0),
            ("max_modes", 1),
            ("collision_slots", 0),
            ("escape_passes", 0),
            ("escape_grid", 0),
            ("escape_grid_fine", 0),
            ("boundary_rows_per_side", 1),
            ("max_iter", 1),
            ("osqp_adaptive_rho_interval", 1),
        ):
            if getattr(self, name) < lo:
                raise RefineConfigError(
                    f"RefineConfig.{name}: expected >= {lo}, got {getattr(self, name)}"
                )
        if not self.stall_solver:
            raise RefineConfigError(
                "RefineConfig.stall_solver: expected a qpsolvers solver name or 'none', got ''"
            )
        if self.backend not in BACKENDS:
            raise RefineConfigError(
                f"RefineConfig.backend: expected one of {BACKENDS}, got {self.backend!r}"
            )
        if not self.max_heading_deviation_rad < 1.5:
            raise RefineConfigError(
                "RefineConfig.max_heading_deviation_rad: expected < 1.5, got "
                f"{self.max_heading_deviation_rad}"
            )
        for name in ("row_margin", "first_pass_row_margin"):
            if not getattr(self, name) < 0.5:
                raise RefineConfigError(
                    f"RefineConfig.{name}: expected < 0.5, got {getattr(self, name)}"
                )
        if not 0.0 < self.osqp_alpha < 2.0:
            raise RefineConfigError(
                f"RefineConfig.osqp_alpha: expected in (0, 2), got {self.osqp_alpha}"
            )
        if not 1 <= self.scp_passes <= 8:
            raise RefineConfigError(
                f"RefineConfig.scp_passes: expected 1..8, got {self.scp_passes}"
            )
        for name, step in (("horizon_s", self.knot_dt_s), ("plan_dt_s", self.knot_dt_s)):
            ratio = getattr(self, name) / step
            if abs(ratio - round(ratio)) > 1e-9:
                raise RefineConfigError(
                    f"RefineConfig.{name}: {getattr(self, name)} is not a multiple of "
                    f"knot_dt_s {step}"
                )
        ratio = self.horizon_s / self.plan_dt_s
        if abs(ratio - round(ratio)) > 1e-9:
            raise RefineConfigError(
                f"RefineConfig.horizon_s: {self.horizon_s} is not a multiple of "
                f"plan_dt_s {self.plan_dt_s}"
            )

    @property
    def num_knots(self) -> int:
        """K: knots from t = 0 to `horizon_s` inclusive (31 by default)."""
        return round(self.horizon_s / self.knot_dt_s) + 1

    @property
    def num_waypoints(self) -> int:
        """T: learned waypoints at t = plan_dt_s .. horizon_s (6 by default)."""
        return round(self.horizon_s / self.plan_dt_s)

    @property
    def knots_per_waypoint(self) -> int:
        """Knot stride between waypoints (5 by default): waypoint i is knot (i + 1) * stride."""
        return round(self.plan_dt_s / self.knot_dt_s)

    @property
    def ego_half_diagonal_m(self) -> float:
        """[m] bounding-circle radius of the ego footprint."""
        return 0.5 * math.hypot(self.ego_length_m, self.ego_width_m)
