"""The closed-loop part of `ppad report`: a short tiny run (constant velocity, raw + refined),
its report alone and appended to the open-loop report, the changed outcomes on hand-made
rows and on hand-made drives, and the CLI's errors."""

from __future__ import annotations

import csv
import json
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
from matplotlib import rcParams
from matplotlib.image import imread

from ppad_opt.cli import main
from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.job import ClosedLoopJob, run_job
from ppad_opt.closedloop.npz import write_npz
from ppad_opt.report.build import build_closedloop_report
from ppad_opt.report.closedloop_part import OutcomeChange, outcome_changes
from ppad_opt.report.closedloop_plots import MP4_EVERY, strip_steps
from tests.planners.tiny_cache import convert_tiny_world

SCENARIO = "scene-0103@2s"  # the tiny world's one val scene, 2 s in
SECTIONS = ("What was driven", "Per scenario", "Each kinematic constraint",
            "Where refinement changed the outcome", "The refiner in the loop")  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s tiny run, raw and refined (nothing changes between them: 1.9 m at walking pace)."""
    out = tmp_path_factory.mktemp("cl") / "run"
    job = ClosedLoopJob("tiny", planner="constant-velocity", refine=True,
                        cfg=ClosedLoopConfig(duration_s=3.0))  # fmt: skip
    run_job(job, out, progress=False)
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_report_of_a_short_run_has_every_section_and_its_pngs(run_dir, tmp_path) -> None:
    res = build_closedloop_report(run_dir, tmp_path / "r", progress=False)
    md, page = res.markdown.read_text(), res.html.read_text()
    for text in SECTIONS:
        assert text in md and text in page, text
    assert [p.name for p in res.part.images] == ["closedloop_histograms.png"]
    assert f"({res.part.images[0].name})" in md and 'src="closedloop_histograms.png"' in page
    assert imread(res.part.images[0]).shape[:2] == (792, 1848)
    assert res.part.changes == () and "0 changed outcomes" in md
    # the numbers are the files' numbers
    summary = json.loads((run_dir / "closedloop.json").read_text())
    raw, refined = summary["variants"]["raw"], summary["variants"]["refined"]
    assert f"| nuPlan closed-loop score | {raw['score_nuplan']:.3f} | " in md
    assert f"| {refined['score_nuplan']:.3f} |" in md
    assert f"| solved | {refined['refine_status_counts']['solved']} |" in md
    calls = [c for c in _rows(run_dir / "calls.csv") if c["refine_status"]]
    ms = np.array([float(c["refine_ms"]) for c in calls])
    timing = f"| refiner (refined drive) | {len(calls)} | {np.median(ms):.2f} | "
    assert timing + f"{np.percentile(ms, 95):.2f} | {ms.max():.2f} |" in md
    row = next(r for r in _rows(run_dir / "per_scenario.csv") if r["variant"] == "raw")
    assert f"| {SCENARIO} | {float(row['score_nuplan']):.3f} \\| " in md
    assert sorted(p.name for p in res.out_dir.iterdir()) == [
        "closedloop_histograms.png", "summary.html", "summary.md"]  # fmt: skip


def _write_rows(run: Path, values: dict[str, tuple[str, str]]) -> None:
    """Set per_scenario.csv's (collisions_at_fault, drivable_area_compliance) per variant."""
    rows = _rows(run / "per_scenario.csv")
    for r in rows:
        r["collisions_at_fault"], r["drivable_area_compliance"] = values[r["variant"]]
    with open(run / "per_scenario.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def _row(scenario: str, variant: str, collisions: int, dac: float) -> dict[str, str]:
    return {"scenario": scenario, "variant": variant, "collisions_at_fault": str(collisions),
            "drivable_area_compliance": str(dac)}  # fmt: skip


def test_changed_outcomes_of_hand_made_rows() -> None:
    rows = [
        *(_row("collision_avoided", v, c, 1.0) for v, c in (("raw", 2), ("refined", 0))),
        *(_row("collision_caused", v, c, 1.0) for v, c in (("raw", 0), ("refined", 1))),
        *(_row("kerb_strike_avoided", v, 0, d) for v, d in (("raw", 0.0), ("refined", 1.0))),
        *(_row("nothing_changed", v, 1, 0.0) for v in ("raw", "refined")),
        _row("raw_only", "raw", 3, 0.0),
    ]
    assert outcome_changes(rows) == (
        OutcomeChange("collision_avoided", "collision", "avoided", 2.0, 0.0),
        OutcomeChange("collision_caused", "collision", "caused", 0.0, 1.0),
        OutcomeChange("kerb_strike_avoided", "kerb strike", "avoided", 0.0, 1.0),
    )
    assert outcome_changes(rows)[0].variant_with_event == "raw"
    assert outcome_changes(rows)[1].variant_with_event == "refined"


def test_strip_steps_hold_the_event_and_stay_in_the_drive() -> None:
    assert strip_steps(50, 151) == [30, 40, 45, 50, 60]
    assert strip_steps(2, 31) == [2, 7, 12, 17, 22]
    assert strip_steps(30, 31) == [10, 15, 20, 25, 30]
    assert strip_steps(0, 1) == [0]


def _edit_drive(run: Path, variant: str, edit) -> None:
    path = run / "trajectories" / f"{SCENARIO}_{variant}.npz"
    with np.load(path) as z:
        tr = {k: z[k] for k in z.files}
    edit(tr)
    write_npz(path, tr)


def _barrier_on_the_ego_at_1_5s(tr: dict[str, np.ndarray]) -> None:
    """A 1 m barrier appears at step 15 on the ego's box centre: an at-fault collision."""
    k, yaw = 15, float(tr["ego_yaw"][15])
    centre = tr["ego_xy"][k] + 1.44 * np.array([np.cos(yaw), np.sin(yaw)])
    n = tr["ego_xy"].shape[0]
    tr["agent_xy"] = np.concatenate([tr["agent_xy"], np.tile(centre, (1, n, 1))])
    tr["agent_yaw"] = np.concatenate([tr["agent_yaw"], np.full((1, n), yaw)])
    tr["agent_speed_mps"] = np.concatenate([tr["agent_speed_mps"], np.zeros((1, n))])
    tr["agent_present"] = np.concatenate([tr["agent_present"], (np.arange(n) >= k)[None]])
    tr["agent_size_wlh_m"] = np.concatenate([tr["agent_size_wlh_m"], [[1.0, 1.0, 1.0]]])
    tr["agent_static"] = np.concatenate([tr["agent_static"], [True]])
    tr["agent_category"] = np.concatenate([tr["agent_category"], ["movable_object.barrier"]])


def _ego_off_the_map_from_2_0s(tr: dict[str, np.ndarray]) -> None:
    """The ego jumps 200 m to its left at step 20: no drivable area there."""
    yaw = float(tr["ego_yaw"][20])
    tr["ego_xy"][20:] += 200.0 * np.array([-np.sin(yaw), np.cos(yaw)])


@pytest.fixture
def fake_ffmpeg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An `ffmpeg` that writes the number of bytes piped to it into its output file."""
    exe = tmp_path / "bin" / "ffmpeg"
    exe.parent.mkdir()
    exe.write_text('#!/bin/sh\nfor out; do :; done\nwc -c | tr -d " " > "$out"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setitem(rcParams, "animation.ffmpeg_path", str(exe))
    return exe


def test_a_collision_avoided_and_a_kerb_strike_caused_are_drawn(
    run_dir, tmp_path, monkeypatch
) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    _edit_drive(run, "raw", _barrier_on_the_ego_at_1_5s)
    _edit_drive(run, "refined", _ego_off_the_map_from_2_0s)
    _write_rows(run, {"raw": ("1", "1.0"), "refined": ("0", "0.0")})
    monkeypatch.setitem(rcParams, "animation.ffmpeg_path", str(tmp_path / "no-ffmpeg"))
    res = build_closedloop_report(run, tmp_path / "r", progress=False)
    assert [(c.event, c.change) for c in res.part.changes] == [
        ("collision", "avoided"), ("kerb strike", "caused")]  # fmt: skip
    md = res.markdown.read_text()
    assert "first at-fault collision of raw at t=1.5 s" in md
    assert "first step off the drivable area of refined at t=2.0 s" in md
    strips = res.part.images[1:]
    names = [f"closedloop_scene-0103_2s_{e}.png" for e in ("collision", "kerb_strike")]
    assert [p.name for p in strips] == names
    for png in strips:
        assert f"({png.name})" in md
        assert imread(png).shape[:2] == (780, 1650)  # 2 rows of 5 frames, legend below
    assert res.part.videos == () and "ffmpeg is not available" in res.part.mp4_message
    assert "No mp4 of the drives: ffmpeg is not available" in md


def test_with_ffmpeg_the_report_writes_an_mp4_of_both_drives(
    run_dir, tmp_path, fake_ffmpeg
) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    _edit_drive(run, "raw", _barrier_on_the_ego_at_1_5s)
    _write_rows(run, {"raw": ("1", "1.0"), "refined": ("0", "1.0")})
    res = build_closedloop_report(run, tmp_path / "r", progress=False)
    (video,) = res.part.videos
    assert video.name == "closedloop_scene-0103_2s.mp4" and res.part.mp4_message == ""
    frames = -(-31 // MP4_EVERY)  # 3 s at 0.1 s: 31 steps
    assert int(video.read_text()) == frames * 1280 * 680 * 4  # raw beside refined, RGBA
    assert video.name in res.markdown.read_text()
    assert not [p for p in res.out_dir.iterdir() if p.name.startswith(".")]


def test_cli_errors(run_dir, tmp_path, capsys) -> None:
    out = tmp_path / "r"
    assert main(["report", "--closedloop", str(tmp_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"ppad report: error: --closedloop {tmp_path}: no closedloop.json "
        "(not a closed-loop run folder)\n"
    )
    assert main(["report", "--data", str(tmp_path), "--out", str(out)]) == 2
    assert "--data needs --plans" in capsys.readouterr().err
    assert main(["report", "--closedloop", str(run_dir), "--out", str(run_dir.parent)]) == 2
    assert "holds the input --closedloop" in capsys.readouterr().err
    assert main(["report", "--closedloop", str(run_dir), "--out", str(run_dir), "--overwrite"]) == 2
    assert "is also the input --closedloop" in capsys.readouterr().err
    assert main(["report", "--closedloop", str(run_dir), "--worst", "2", "--out", str(out)]) == 2
    assert "--worst is for the open-loop part" in capsys.readouterr().err
    assert not out.exists()
    assert main(["report", "--closedloop", str(run_dir), "--out", str(out)]) == 0
    assert "report:" in capsys.readouterr().out and (out / "summary.html").is_file()


def test_report_with_an_open_loop_part_appends_the_closed_loop_one(
    run_dir, tiny_world, tmp_path, capsys
) -> None:
    cache = convert_tiny_world(tiny_world, tmp_path / "val", "mini_val")
    plans = tmp_path / "cv.jsonl"
    assert main(["plan", "--data", str(cache.path), "--planner", "constant-velocity",
                 "--out", str(plans)]) == 0  # fmt: skip
    out = tmp_path / "r"
    assert main(["report", "--plans", str(plans), "--out", str(out)]) == 2
    assert "--plans needs --data" in capsys.readouterr().err
    args = ["report", "--data", str(cache.path), "--plans", str(plans), "--worst", "1",
            "--closedloop", str(run_dir), "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    assert "closed loop: constant-velocity" in capsys.readouterr().out
    md = (out / "summary.md").read_text()
    assert md.index("Every table of ppad eval") < md.index("## Closed loop: constant-velocity")
    for text in ("Raw vs refined", "worst samples", *SECTIONS):
        assert text in md, text
    assert "(closedloop_histograms.png)" in md and (out / "closedloop_histograms.png").is_file()
    assert (out / "samples.csv").is_file()
    assert "The refiner in the loop" in (out / "summary.html").read_text()
