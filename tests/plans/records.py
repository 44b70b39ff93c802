"""Plans for the plans tests: the GT plans of a cache and records with every optional part
filled (the caches are fixtures: `tests/plans/conftest.py`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ppad_opt.data.cache import Cache
from ppad_opt.jobs.plan import plans_header
from ppad_opt.planners import GTPlanner
from ppad_opt.plans.format import (
    AgentForecasts,
    MapVectors,
    PlanRecord,
    PlansHeader,
)
from ppad_opt.types import Command


def gt_plans(cache: Cache) -> tuple[PlansHeader, list[PlanRecord]]:
    planner = GTPlanner()
    header = plans_header(cache, planner)
    return header, list(planner.plan_cache(cache, range(len(cache))))


def forecasts(a: int = 2, m: int = 3) -> AgentForecasts:
    rng = np.random.default_rng(1)
    return AgentForecasts(
        center_m=rng.normal(size=(a, 3)), size_wlh_m=rng.uniform(1, 4, size=(a, 3)),
        yaw_rad=rng.normal(size=a), label=np.arange(a, dtype=np.int64),
        modes_xy=rng.normal(size=(a, m, 6, 2)), scores=rng.uniform(size=(a, m)),
        velocity_mps=rng.normal(size=(a, 2)), detection_score=rng.uniform(size=a),
    )  # fmt: skip


def map_vectors(m: int = 3, p: int = 4) -> MapVectors:
    rng = np.random.default_rng(3)
    return MapVectors(
        points_m=rng.normal(size=(m, p, 2)), label=np.arange(m, dtype=np.int64) % 3,
        score=rng.uniform(size=m),
    )  # fmt: skip


def full_record(token: str) -> PlanRecord:
    rng = np.random.default_rng(2)
    return PlanRecord(
        sample_token=token, command=Command.LEFT, ego_plan=rng.normal(size=(6, 2)),
        ego_plans_per_command=rng.normal(size=(3, 6, 2)),
        ego_plan_refined=rng.normal(size=(6, 2)), refine_status="solved",
        agent_forecasts=forecasts(), map_vectors=map_vectors(),
    )  # fmt: skip


def assert_records_equal(a: PlanRecord, b: PlanRecord) -> None:
    for f in dataclasses.fields(PlanRecord):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        elif isinstance(x, AgentForecasts | MapVectors):
            assert type(x) is type(y), f.name
            for g in dataclasses.fields(x):
                u, v = getattr(x, g.name), getattr(y, g.name)
                assert (u is None) == (v is None), f"{f.name}.{g.name}"
                if u is not None:
                    np.testing.assert_array_equal(u, v, err_msg=f"{f.name}.{g.name}")
                    assert u.shape == v.shape, f"{f.name}.{g.name}"
        else:
            assert x == y, f.name
