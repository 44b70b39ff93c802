"""Networks in the loop: untrained (seed 0) checkpoints of the ego-MLP and of PPAD, oracle and
camera, drive a named scenario through `CheckpointPlanner.plan_frames` (the Dataset's
`make_item` on live records, live-rendered images for the camera model), raw and refined."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from learned.training.train_config import TrainConfig
from learned.training.untrained import untrained_checkpoint as untrained_checkpoint_of
from ppad_opt.closedloop.context import LoopContext
from ppad_opt.closedloop.loop_planners import make_loop_planner
from ppad_opt.closedloop.planning_step import LoopRefiner
from ppad_opt.closedloop.runner import drive
from ppad_opt.config import load_config
from refine.config import RefineConfig
from refine.factory import make_refiner
from tests.closedloop import named_scenarios as ns
from tests.planners.test_checkpoint_ppad import CAMERA_DATA, untrained_checkpoint

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "train"
CASES = {
    "ego-mlp": ("ego_mlp_tiny.yaml", ()),
    "ppad-oracle": ("ppad_oracle_tiny.yaml", ()),
    "ppad-camera": ("ppad_tiny.yaml", tuple(CAMERA_DATA)),
}


def _untrained_ego_mlp(config: Path, out: Path) -> Path:
    return untrained_checkpoint_of(load_config(config, TrainConfig, [f"output_dir={out}"]), out)


@pytest.mark.parametrize("case", sorted(CASES))
def test_checkpoint_drives_a_scenario_raw_and_refined(case: str, tmp_path: Path) -> None:
    config, overrides = CASES[case]
    if case == "ego-mlp":
        ckpt = _untrained_ego_mlp(CONFIGS / config, tmp_path / "run")
    else:
        ckpt = untrained_checkpoint(CONFIGS / config, tmp_path / "run", *overrides)
    planner = make_loop_planner(checkpoint=ckpt)
    road_map, _ = ns.world()
    uses_images = bool(planner.data_config and planner.data_config.uses_images)
    ctx = LoopContext.build(road_map, ns.CFG, ns.LOOP, 0, cameras=uses_images)  # type: ignore[arg-type]
    scenario = ns.empty_road(steps=10)
    raw = drive(scenario, planner, ctx)
    assert [c.status for c in raw.calls] == ["ok", "ok"], [c.status for c in raw.calls]
    assert np.isfinite(raw.trace.ego.xy).all()
    refiner = LoopRefiner(make_refiner(RefineConfig()), "predicted")
    refined = drive(scenario, planner, ctx, refiner=refiner)
    assert refined.variant == "refined"
    assert all(c.refine_status for c in refined.calls)
    assert planner.queue_length == planner.data_config.queue_length  # type: ignore[union-attr]


def test_a_network_of_another_camera_rig_is_a_clear_error(tmp_path: Path) -> None:
    """A PPAD trained for 5 cameras cannot read the world's 6: the job says so before driving
    (not a planner failure at every call)."""
    from ppad_opt.closedloop.config import ClosedLoopConfig
    from ppad_opt.closedloop.job import ClosedLoopJob, run_job

    ckpt = untrained_checkpoint(
        CONFIGS / "ppad_tiny.yaml",
        tmp_path / "run",
        *CAMERA_DATA,
        "model.ppad.camera.bev.num_cams=5",
    )
    job = ClosedLoopJob("tiny", checkpoint=str(ckpt), cfg=ClosedLoopConfig(duration_s=1.0))
    with pytest.raises(
        ValueError,
        match=r"--checkpoint .*cannot plan on the live frames of "
        r"world preset 'tiny'",
    ):
        run_job(job, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
