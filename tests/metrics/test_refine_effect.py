"""The "refine" block of metrics.json on three hand-made samples: two accepted, one fallback."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.kinematics import KinematicLimits, check_kinematics, densify
from ppad_opt.metrics.refine_effect import (
    predicted_summary,
    refine_summary,
    refine_times,
    status_kind,
)

FALLBACK = "fallback: kinematic re-check failed after 8 passes: curvature 0.5 > 0.2"


def _report(speed_mps: float):
    """The kinematic report of a straight plan at a constant speed (limit 16.7 m/s)."""
    plan = np.stack([np.zeros(6), speed_mps * 0.5 * np.arange(1, 7)], axis=1)
    return check_kinematics(densify(plan, np.array([0.0, speed_mps])), KinematicLimits())


def test_status_kinds_cut_a_fallback_reason_at_its_first_colon():
    assert status_kind("solved") == "solved"
    assert status_kind(FALLBACK) == "fallback: kinematic re-check failed after 8 passes"
    assert status_kind("fallback: osqp status 'primal infeasible'") == (
        "fallback: osqp status 'primal infeasible'"
    )


def test_summary_counts_times_shifts_and_accepted_violations_by_hand():
    fast = _report(20.0)  # over the speed limit
    assert fast.any_violation and not _report(5.0).any_violation
    got = refine_summary(
        ["solved", "solved", FALLBACK], [0.2, 0.4, 0.0],
        [_report(5.0), fast, fast],
    )  # fmt: skip
    assert got["samples"] == 3 and got["accepted"] == 2 and got["fallbacks"] == 1
    assert got["fallback_rate"] == pytest.approx(1 / 3)
    assert got["status_counts"] == {status_kind(FALLBACK): 1, "solved": 2}
    times = refine_times([2.0, 4.0, None])
    assert times["samples"] == 2 and times["median"] == pytest.approx(3.0)
    assert times["max"] == pytest.approx(4.0)
    assert got["l2_shift_m"]["all"]["mean"] == pytest.approx(0.2)
    assert got["l2_shift_m"]["accepted"]["mean"] == pytest.approx(0.3)
    assert got["l2_shift_m"]["all"]["max"] == pytest.approx(0.4)
    # only accepted samples count: the fallback's violation is the raw plan's
    assert got["kinematics_accepted"] == {
        "samples": 2, "violating": 1,
        "per_quantity": {q: int(q == "speed") for q in got["kinematics_accepted"]["per_quantity"]},
    }  # fmt: skip


def test_predicted_rates_per_horizon():
    hits = {"raw": [np.array([0, 0, 1, 0, 0, 0], bool), np.zeros(6, bool)],
            "refined": [np.zeros(6, bool), np.zeros(6, bool)]}  # fmt: skip
    got = predicted_summary(hits, (2, 4, 6), (1, 2, 3))
    assert got == {"raw": {"1s": 0.0, "2s": 0.5, "3s": 0.5},
                   "refined": {"1s": 0.0, "2s": 0.0, "3s": 0.0}}  # fmt: skip
