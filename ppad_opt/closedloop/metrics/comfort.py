"""ego_is_comfortable (C): six comfort quantities of the executed ego stay within bounds.

Source: nuplan-devkit `planning/metrics/evaluation_metrics/common/ego_is_comfortable.py`, the
six `ego_*_statistics` it combines and `planning/metrics/utils/state_extractors.py` (the
Savitzky-Golay derivatives, `scipy.signal.savgol_filter`, windows clipped to the track
length). From the rear-axle track (speed v, longitudinal acceleration a, yaw psi, step dt):

- lon accel = savgol(a, window 8, order 2), within (-4.05, 2.40) m/s^2;
- yaw rate = savgol(unwrap(psi), 5, 2, 1st derivative), |.| < 0.95 rad/s;
- yaw accel = savgol(unwrap(psi), 5, 3, 2nd derivative), |.| < 1.93 rad/s^2;
- lat accel = savgol(v * yaw rate, 8, 2), |.| < 4.89 m/s^2;
- lon jerk = savgol(lon accel, 15, 2, 1st derivative), |.| < 4.13 m/s^3;
- jerk = savgol(savgol(|(a, v * yaw rate)|, 8, 2), 15, 2, 1st derivative), |.| < 8.37 m/s^3.

Bounds are strict, as in nuPlan's `WithinBoundMetricBase`. C = 1 if all six hold at every
step, else 0. Differences from nuPlan: nuPlan filters the acceleration of the box centre, and
its closed-loop bicycle model has no lateral acceleration at the rear axle, so its lateral
acceleration there is 0; here the rear axle's longitudinal acceleration and the centripetal
v * yaw rate are used.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.tracks import EgoTrack

__all__ = ["COMFORT_QUANTITIES", "comfort_values", "ego_is_comfortable"]

COMFORT_QUANTITIES: tuple[str, ...] = (
    "lon_accel",
    "lat_accel",
    "yaw_rate",
    "yaw_accel",
    "lon_jerk",
    "jerk",
)
ACCEL_WINDOW, ACCEL_ORDER = 8, 2  # state_extractors.extract_ego_acceleration
JERK_WINDOW, JERK_ORDER = 15, 2  # extract_ego_jerk
YAW_WINDOW = 5  # approximate_derivatives' default (extract_ego_yaw_rate passes no window)
YAW_RATE_ORDER, YAW_ACCEL_ORDER = 2, 3  # ego_yaw_rate / ego_yaw_acceleration


def _savgol(y: np.ndarray, window: int, order: int, deriv: int = 0, dt: float = 1.0) -> np.ndarray:
    """savgol_filter with the window clipped to len(y); a track too short for the polynomial
    gives y itself (deriv 0) or zeros."""
    w = min(window, y.shape[0])
    if w <= order:
        return y.copy() if deriv == 0 else np.zeros_like(y)
    return np.asarray(savgol_filter(y, w, order, deriv=deriv, delta=dt))


def comfort_values(ego: EgoTrack) -> dict[str, np.ndarray]:
    """Quantity (`COMFORT_QUANTITIES`) -> (N,) values (module docstring), SI units."""
    dt = ego.dt_s
    yaw = np.unwrap(ego.yaw)
    lon = _savgol(ego.accel_mps2, ACCEL_WINDOW, ACCEL_ORDER)
    yaw_rate = _savgol(yaw, YAW_WINDOW, YAW_RATE_ORDER, 1, dt)
    centripetal = ego.speed_mps * yaw_rate
    magnitude = _savgol(np.hypot(ego.accel_mps2, centripetal), ACCEL_WINDOW, ACCEL_ORDER)
    return {
        "lon_accel": lon,
        "lat_accel": _savgol(centripetal, ACCEL_WINDOW, ACCEL_ORDER),
        "yaw_rate": yaw_rate,
        "yaw_accel": _savgol(yaw, YAW_WINDOW, YAW_ACCEL_ORDER, 2, dt),
        "lon_jerk": _savgol(lon, JERK_WINDOW, JERK_ORDER, 1, dt),
        "jerk": _savgol(magnitude, JERK_WINDOW, JERK_ORDER, 1, dt),
    }


def ego_is_comfortable(ego: EgoTrack, cfg: MetricsConfig) -> tuple[float, dict[str, bool]]:
    """(C in {0, 1}, quantity -> within its bounds at every step)."""
    v = comfort_values(ego)
    bounds = {
        "lon_accel": (cfg.min_lon_accel_mps2, cfg.max_lon_accel_mps2),
        "lat_accel": (-cfg.max_abs_lat_accel_mps2, cfg.max_abs_lat_accel_mps2),
        "yaw_rate": (-cfg.max_abs_yaw_rate_rps, cfg.max_abs_yaw_rate_rps),
        "yaw_accel": (-cfg.max_abs_yaw_accel_rps2, cfg.max_abs_yaw_accel_rps2),
        "lon_jerk": (-cfg.max_abs_lon_jerk_mps3, cfg.max_abs_lon_jerk_mps3),
        "jerk": (-cfg.max_abs_jerk_mps3, cfg.max_abs_jerk_mps3),
    }
    within = {q: bool(np.all((v[q] > lo) & (v[q] < hi))) for q, (lo, hi) in bounds.items()}
    return float(all(within.values())), within
