"""The baseline planners: `gt` is the GT future, `constant-velocity` and `go-straight` read only
the ego status at t0 (changing the future leaves their plans unchanged)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.planners import (
    BASELINES,
    ConstantVelocityPlanner,
    GoStraightPlanner,
    GTPlanner,
    Planner,
    make_planner,
)
from ppad_opt.planners.gt import gt_plan
from ppad_opt.types import EgoState, SampleRecord, Trajectory
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("planners") / "cache")


def with_other_future(r: SampleRecord) -> SampleRecord:
    """`r` with everything that lies in the future (and the CAN vector) changed."""
    rng = np.random.default_rng(0)
    future = Trajectory(r.ego_future.xy + rng.normal(size=r.ego_future.xy.shape) * 5.0,
                        r.ego_future.valid, r.ego_future.dt_s)  # fmt: skip
    agents = dataclasses.replace(r.agent_futures, xy=r.agent_futures.xy + 3.0)
    return dataclasses.replace(
        r, ego_future=future, agent_futures=agents, can_bus=r.can_bus + 1.0, next_token="x"
    )


def with_velocity(r: SampleRecord, v: tuple[float, float]) -> SampleRecord:
    state: EgoState = dataclasses.replace(r.ego_state, velocity_mps=np.array(v))
    return dataclasses.replace(r, ego_state=state)


def test_gt_reproduces_the_ego_future_exactly(cache: Cache) -> None:
    for i in range(len(cache)):
        r = cache.record(i)
        plan = GTPlanner().plan(r)
        assert plan.sample_token == r.sample_token and plan.command == r.command
        valid = r.ego_future.valid
        np.testing.assert_array_equal(plan.ego_plan[valid], r.ego_future.xy[valid])
        assert plan.ego_plan.shape == (6, 2) and plan.ego_plan.dtype == np.float64


def test_gt_repeats_the_last_valid_point_where_the_future_ends(cache: Cache) -> None:
    r = cache.record(0)
    xy = np.arange(12, dtype=np.float64).reshape(6, 2)
    valid = np.array([True, True, False, False, False, False])
    partial = dataclasses.replace(r, ego_future=Trajectory(xy, valid))
    np.testing.assert_array_equal(gt_plan(partial, 6), [[0, 1], [2, 3], *[[2, 3]] * 4])
    none = dataclasses.replace(r, ego_future=Trajectory(xy, np.zeros(6, dtype=bool)))
    np.testing.assert_array_equal(gt_plan(none, 6), np.zeros((6, 2)))


def test_constant_velocity_is_v0_times_t(cache: Cache) -> None:
    r = with_velocity(cache.record(3), (1.5, -4.0))
    plan = ConstantVelocityPlanner().plan(r).ego_plan
    t = 0.5 * np.arange(1, 7)
    np.testing.assert_allclose(plan, np.stack([1.5 * t, -4.0 * t], axis=-1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("planner", [ConstantVelocityPlanner(), GoStraightPlanner()])
def test_status_planners_ignore_the_future(cache: Cache, planner: Planner) -> None:
    assert isinstance(planner, ConstantVelocityPlanner | GoStraightPlanner)
    for i in range(len(cache)):
        r = cache.record(i)
        same = planner.plan(with_other_future(r)).ego_plan
        np.testing.assert_array_equal(planner.plan(r).ego_plan, same)
    r = cache.record(2)
    moved = planner.plan(with_velocity(r, (0.0, 20.0))).ego_plan
    assert not np.allclose(moved, planner.plan(r).ego_plan)


def test_go_straight_is_speed_along_plus_y(cache: Cache) -> None:
    r = with_velocity(cache.record(1), (3.0, 4.0))  # 5 m/s, heading ignored
    plan = GoStraightPlanner().plan(r).ego_plan
    np.testing.assert_allclose(plan[:, 0], 0.0, atol=0)
    np.testing.assert_allclose(plan[:, 1], 5.0 * 0.5 * np.arange(1, 7), rtol=1e-12)


def test_make_planner_names_and_errors(tmp_path: Path) -> None:
    assert set(BASELINES) == {"gt", "constant-velocity", "go-straight", "pdm-closed"}
    for name in BASELINES:
        planner = make_planner(name)
        assert planner.name == name and isinstance(planner, Planner)
        assert planner.producer().planner == name
    hashes = {make_planner(n).producer().config_hash for n in BASELINES}
    assert len(hashes) == 4
    with pytest.raises(ValueError, match=r"unknown planner 'nope'.*constant-velocity"):
        make_planner("nope")
    with pytest.raises(ValueError, match="exactly one"):
        make_planner()
    with pytest.raises(FileNotFoundError, match=r"missing\.pt"):
        make_planner(checkpoint=tmp_path / "missing.pt")


def test_planners_import_without_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import ppad_opt.planners, ppad_opt.jobs.plan\n"
        "import ppad_opt.plans.format, ppad_opt.plans.validation\n"
        "import ppad_opt.planners.checkpoint\n"
        "print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
