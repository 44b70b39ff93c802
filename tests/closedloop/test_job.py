"""`ppad closedloop`: the result files, their determinism (same seed, any number of workers),
and the errors of bad flags."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.cli import main
from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.job import ClosedLoopJob, run_job
from ppad_opt.closedloop.scenario import ScenarioWorld
from ppad_opt.config import load_config
from ppad_opt.world import presets

REPO = Path(__file__).resolve().parents[2]
RESULT_FILES = ("closedloop.json", "per_scenario.csv")
SHORT = ClosedLoopConfig(duration_s=4.0)


def _files(out: Path) -> dict[str, bytes]:
    names = [*RESULT_FILES, *(f"trajectories/{p.name}" for p in (out / "trajectories").iterdir())]
    return {name: (out / name).read_bytes() for name in sorted(names)}


def test_the_cli_writes_every_result_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cl"
    args = ["closedloop", "--world-preset", "tiny", "--planner", "constant-velocity",
            "--refine", "--out", str(out), "duration_s=4.0"]  # fmt: skip
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "nuPlan" in table and "\n    raw " in table and "\nrefined " in table
    summary = json.loads((out / "closedloop.json").read_text())
    assert set(summary["variants"]) == {"raw", "refined"}
    for values in summary["variants"].values():
        for key in ("score_nuplan", "score_pdms", "route_completion", "collision_at_fault_rate",
                    "collisions_per_km", "no_ego_at_fault_collisions", "drivable_area_compliance",
                    "driving_direction_compliance", "ego_is_making_progress",
                    "time_to_collision_within_bound", "ego_progress_along_expert_route",
                    "speed_limit_compliance", "ego_is_comfortable"):  # fmt: skip
            assert key in values, key
    assert summary["variants"]["refined"]["refine_status_counts"]
    assert summary["config"]["duration_s"] == 4.0
    rows = list(csv.DictReader((out / "per_scenario.csv").open()))
    assert [(r["scenario"], r["variant"]) for r in rows] == [
        ("scene-0103@2s", "raw"), ("scene-0103@2s", "refined")]  # fmt: skip
    calls = list(csv.DictReader((out / "calls.csv").open()))
    assert len(calls) == 2 * 8  # 4 s at 0.5 s, two variants
    npz = np.load(out / "trajectories" / "scene-0103@2s_raw.npz")
    assert npz["ego_xy"].shape == (41, 2) and npz["agent_xy"].shape[1] == 41
    assert main(args) == 2  # exists: refused without --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_the_same_seed_gives_byte_identical_results(tmp_path: Path) -> None:
    job = ClosedLoopJob("tiny", seed=0, planner="constant-velocity", cfg=SHORT)
    run_job(job, tmp_path / "a", progress=False)
    run_job(job, tmp_path / "b", progress=False)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    other = run_job(replace(job, seed=1), tmp_path / "c", progress=False)
    assert other["scenarios"] and _files(tmp_path / "c") != _files(tmp_path / "a")


def test_two_workers_write_what_one_process_writes(tmp_path: Path) -> None:
    job = ClosedLoopJob("demo", seed=0, planner="go-straight", cfg=SHORT, scenarios=(0, 1))
    run_job(job, tmp_path / "one", workers=1, progress=False)
    run_job(job, tmp_path / "two", workers=2, progress=False)
    assert _files(tmp_path / "one") == _files(tmp_path / "two")


def test_a_refined_scenario_drives_the_same_after_another_in_the_same_process(
    tmp_path: Path,
) -> None:
    """A worker drives whichever scenario comes next: the refiner it keeps must not carry one
    scenario's state into the next (it did: OSQP's workspace kept the last sample's scaling)."""
    job = ClosedLoopJob("demo", seed=0, planner="constant-velocity", refine=True, cfg=SHORT)
    run_job(replace(job, scenarios=(0, 1)), tmp_path / "both", progress=False)
    run_job(replace(job, scenarios=(1,)), tmp_path / "alone", progress=False)
    alone = _files(tmp_path / "alone")
    both = _files(tmp_path / "both")
    names = [name for name in alone if name.startswith("trajectories/")]
    assert names and all(alone[name] == both[name] for name in names), names


def test_a_world_without_val_scenes_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"world preset 'tiny' has no val scenes"):
        ScenarioWorld(replace(presets.TINY, num_val_scenes=0), 0, 4, 15.0)


def test_a_start_past_the_scene_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"start_keyframe: 20 is outside the 5 s scenes"):
        ScenarioWorld(presets.TINY, 0, 20, 15.0)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--checkpoint", "configs/train/ppad_tiny.yaml"], "cannot read checkpoint"),
        (["--checkpoint", "nope/run"], "--checkpoint: nope/run does not exist"),
        (["--planner", "nope"], "--planner: unknown planner 'nope'"),
        (["--planner", "expert", "--obstacles", "gt"], "--obstacles and --refine-config need"),
        (["--planner", "expert", "unknown_key=1"], "unknown_key"),
    ],
)
def test_bad_flags_are_one_line_errors(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.chdir(REPO)
    out = tmp_path / "cl"
    assert main(["closedloop", "--world-preset", "tiny", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("ppad closedloop: error:")
    assert not out.exists()


def test_configs_closedloop_yaml_mirrors_the_defaults() -> None:
    assert load_config(REPO / "configs" / "closedloop.yaml", ClosedLoopConfig) == ClosedLoopConfig()


def test_torchrun_with_two_processes_writes_what_one_process_writes(tmp_path: Path) -> None:
    job = ClosedLoopJob("demo", seed=0, planner="go-straight", cfg=SHORT, scenarios=(0, 1))
    run_job(job, tmp_path / "one", progress=False)
    script = tmp_path / "run_cl.py"
    script.write_text(
        textwrap.dedent("""
        import sys
        from pathlib import Path
        from ppad_opt.closedloop.config import ClosedLoopConfig
        from ppad_opt.closedloop.job import ClosedLoopJob, run_job
        job = ClosedLoopJob("demo", seed=0, planner="go-straight",
                            cfg=ClosedLoopConfig(duration_s=4.0), scenarios=(0, 1))
        summary = run_job(job, Path(sys.argv[1]), progress=False)
        assert len(summary["scenarios"]) == 2, summary["scenarios"]
    """)
    )
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["PYTHONPATH"] = str(REPO)
    env["OMP_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(script), str(tmp_path / "two")]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert _files(tmp_path / "one") == _files(tmp_path / "two")
