"""`ppad viz --closedloop RUN --scene SCENARIO`: the frames of a driven scenario."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import pytest

from ppad_opt.cli import main
from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.job import ClosedLoopJob, run_job


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cl") / "run"
    job = ClosedLoopJob("tiny", planner="constant-velocity", cfg=ClosedLoopConfig(duration_s=2.0))
    run_job(job, out, progress=False)
    return out


def test_frames_of_a_scenario_are_written(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "viz"
    args = [
        "viz",
        "--closedloop",
        str(run_dir),
        "--scene",
        "scene-0103@2s",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    frames = sorted(out.glob("scene-0103@2s_raw_*.png"))
    assert [f.name for f in frames] == [
        f"scene-0103@2s_raw_{k:04d}.png" for k in (0, 5, 10, 15, 20)
    ]
    assert mpimg.imread(frames[0]).shape[:2] == (640, 640)
    assert main(args) == 2  # the frames exist: --overwrite replaces them
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_an_unknown_scenario_or_variant_names_what_exists(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["viz", "--closedloop", str(run_dir), "--out", str(tmp_path / "v"), "--no-progress"]
    assert main([*args, "--scene", "scene-9999@2s"]) == 2
    assert "scene-0103@2s_raw" in capsys.readouterr().err
    assert main([*args, "--scene", "scene-0103@2s", "--variant", "refined"]) == 2
    assert (
        main(["viz", "--closedloop", str(tmp_path), "--scene", "x", "--out", str(tmp_path / "w")])
        == 2
    )
    assert "not a closed-loop run" in capsys.readouterr().err
