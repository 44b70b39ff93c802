"""The thresholds of the closed-loop metrics, with their sources.

nuPlan values are those of nuplan-devkit `planning/script/config/common/simulation_metric/`
(`high_level/*.yaml`, `low_level/*.yaml`) and the metric classes' defaults in
`planning/metrics/evaluation_metrics/common/`; NAVSIM's are `PDMScorerConfig`
(`navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ppad_opt.kinematics import KinematicLimits

__all__ = ["MetricsConfig"]


@dataclass(frozen=True)
class MetricsConfig:
    """Every threshold the closed-loop metrics use (module docstring for the sources)."""

    # collisions (no_ego_at_fault_collisions.py, observation/idm/utils.py)
    stopped_speed_mps: float = 0.05  # [m/s] ego / agent counted as stopped (nuPlan 5e-2)
    agent_behind_deg: float = 150.0  # [deg] agent centre this far off the ego heading: behind
    agent_ahead_deg: float = 30.0  # [deg] agent centre within this of the ego heading: ahead
    object_collision_score: float = 0.5  # NC after an at-fault hit of a static object (NAVSIM)
    # drivable area (drivable_area_compliance_statistics.yaml)
    dac_max_violation_m: float = 0.3  # [m] a corner this far outside the drivable area
    # driving direction (driving_direction_compliance_statistics.yaml)
    ddc_window_s: float = 1.0  # [s] window of the movement along the lane direction
    ddc_compliance_m: float = 2.0  # [m] against the lane below this: score 1
    ddc_violation_m: float = 6.0  # [m] against the lane below this: 0.5, else 0
    # progress (ego_progress_along_expert_route / ego_is_making_progress yaml)
    ep_min_progress_m: float = 2.0  # [m] progress floor of the ratio; below -this: EP = 0
    making_progress_min_ratio: float = 0.2  # EP needed to count as making progress
    # time to collision (time_to_collision_within_bound_statistics.yaml)
    ttc_step_s: float = 0.1  # [s] projection step
    ttc_horizon_s: float = 3.0  # [s] projection horizon
    ttc_least_min_s: float = 0.95  # [s] every step's TTC must exceed this
    ttc_stopped_speed_mps: float = 5e-3  # [m/s] a slower ego has no TTC
    # speed limit (speed_limit_compliance_statistics.yaml)
    slc_max_overspeed_mps: float = 2.23  # [m/s] mean overspeed over the scenario giving score 0
    # comfort (low_level/ego_*_statistics.yaml)
    min_lon_accel_mps2: float = -4.05
    max_lon_accel_mps2: float = 2.40
    max_abs_lat_accel_mps2: float = 4.89
    max_abs_yaw_rate_rps: float = 0.95
    max_abs_yaw_accel_rps2: float = 1.93
    max_abs_lon_jerk_mps3: float = 4.13
    max_abs_jerk_mps3: float = 8.37
    # kinematic violations of the executed trajectory (ppad_opt.kinematics)
    kinematic_limits: KinematicLimits = field(default_factory=KinematicLimits)

    def __post_init__(self) -> None:
        for name in ("ttc_step_s", "ttc_horizon_s", "ddc_window_s", "slc_max_overspeed_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MetricsConfig.{name}: expected > 0, got {getattr(self, name)}")
        if not self.ddc_compliance_m <= self.ddc_violation_m:
            raise ValueError(
                f"MetricsConfig: ddc_compliance_m {self.ddc_compliance_m} > "
                f"ddc_violation_m {self.ddc_violation_m}"
            )
        if not self.min_lon_accel_mps2 < self.max_lon_accel_mps2:
            raise ValueError(
                f"MetricsConfig: min_lon_accel_mps2 {self.min_lon_accel_mps2} >= "
                f"max_lon_accel_mps2 {self.max_lon_accel_mps2}"
            )
