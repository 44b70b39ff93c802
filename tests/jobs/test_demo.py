"""`ppad demo` end to end on the real demo preset with the shipped PPAD checkpoint (slow: about
2 minutes on 2 cores). One demo run, and one rerun into the same folder, are shared by the tests
of this module."""

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from ppad_opt.jobs.demo import run_demo
from ppad_opt.world.presets import DEMO

pytestmark = pytest.mark.slow

CLOSEDLOOP_ROWS = ("expert", "pdm-closed", "constant-velocity", "ego-mlp", "ppad raw",
                   "ppad refined")  # fmt: skip
CLOSEDLOOP_FILES = ("closedloop/table.md", "closedloop/table.json",
                    "closedloop/ppad/closedloop.json", "closedloop/ppad/per_scenario.csv",
                    "closedloop/pdm-closed/closedloop.json")  # fmt: skip
KINEMATIC = ("speed", "accel", "decel", "lat_accel", "jerk", "curvature", "yaw_rate")


@dataclass(frozen=True)
class DemoRun:
    """A finished `run_demo` into `out` and what it printed to stdout."""

    out: Path
    printed: str

    def json(self, relative: str) -> Any:
        return json.loads((self.out / relative).read_text())


def _run(out: Path) -> DemoRun:
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert run_demo(out, seed=0) == 0
    return DemoRun(out, printed.getvalue())


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    return _run(tmp_path_factory.mktemp("demo"))


@pytest.fixture(scope="module")
def rerun(demo: DemoRun) -> tuple[DemoRun, dict[str, Any]]:
    """The files of the first run, then a second run into the same folder."""
    before = {
        name: demo.json(name)
        for name in ("summary.json", "eval/ego-mlp/metrics.json", "report/eval/metrics.json",
                     "closedloop/table.json", "closedloop/ppad/closedloop.json")
    }  # fmt: skip
    before_bytes = {name: (demo.out / name).read_bytes() for name in CLOSEDLOOP_FILES}
    return _run(demo.out), before | {f"bytes:{k}": v for k, v in before_bytes.items()}


def test_demo_world_has_turns_and_interactions_that_matter(demo: DemoRun):
    assert "demo train" in demo.printed and "demo val" in demo.printed
    summary = demo.json("summary.json")
    train, val = summary["train"], summary["val"]
    assert train["scenes"] == DEMO.num_train_scenes and val["scenes"] == DEMO.num_val_scenes
    samples = train["samples"] + val["samples"]
    turns = sum(s["commands"].get("LEFT", 0) + s["commands"].get("RIGHT", 0) for s in (train, val))
    assert turns / samples >= 0.20  # nuScenes has ~26%; the issue asks for >= 20%
    valid = train["fut_valid"] + val["fut_valid"]
    expert = (train["expert_collision_rate"] * train["fut_valid"]
              + val["expert_collision_rate"] * val["fut_valid"]) / valid  # fmt: skip
    straight = (train["straight_collision_rate"] * train["fut_valid"]
                + val["straight_collision_rate"] * val["fut_valid"]) / valid  # fmt: skip
    assert expert <= 0.005
    assert straight >= 0.02 and straight >= 4 * max(expert, 0.005)


def test_demo_baselines_table_has_the_gt_floor_and_the_open_loop_shortcut(demo: DemoRun):
    """GT floor 0 on val; the constant-velocity plan (ego status only) collides with GT agents;
    the ego-MLP beats it on L2."""
    assert "collision, box" in demo.printed and "GT floor" in demo.printed
    assert "ego-mlp" in demo.printed
    stp3 = {
        name: demo.json(f"eval/{name}/metrics.json")["convention"]["stp3"]["raw"]
        for name in ("gt", "constant-velocity", "go-straight", "ego-mlp")
    }
    assert stp3["gt"]["l2"]["avg"] == 0.0
    for detector in ("collision_grid", "collision_box"):
        assert stp3["gt"][detector]["avg"] == 0.0
        assert stp3["constant-velocity"][detector]["avg"] > 0.002  # > 0.2 %: several samples
    assert stp3["ego-mlp"]["l2"]["avg"] < stp3["constant-velocity"]["l2"]["avg"]


def test_demo_ppad_beats_the_baselines_and_its_refined_plans_meet_the_limits(demo: DemoRun):
    """The shipped checkpoint: better L2 than both kinematic baselines; its refined plans meet
    every kinematic limit wherever the refinement was accepted; the report is written."""
    ppad = demo.json("report/eval/metrics.json")
    for other in ("constant-velocity", "go-straight"):
        baseline = demo.json(f"eval/{other}/metrics.json")["convention"]["stp3"]["raw"]
        assert ppad["convention"]["stp3"]["raw"]["l2"]["avg"] < baseline["l2"]["avg"]
    assert ppad["refine"]["kinematics_accepted"]["violating"] == 0
    assert ppad["refine"]["accepted"] > 0.8 * ppad["refine"]["samples"]
    assert "ppad (refined)" in demo.printed and "refinement of ppad" in demo.printed
    for name in ("summary.md", "summary.html", "samples.csv", "histograms.png"):
        assert (demo.out / "report" / name).stat().st_size > 0, name
    pictures = list((demo.out / "report").glob("worst_*.png"))
    assert len(pictures) == 12 and sum(p.stem.endswith("_cam") for p in pictures) == 6


def test_demo_rerun_finds_everything_in_place_and_reproduces_it(rerun):
    again, before = rerun
    assert "up to date" in again.printed
    for planner in ("expert", "pdm-closed", "constant-velocity", "ego-mlp", "ppad"):
        assert f"closed loop: {again.out / 'closedloop' / planner} is up to date" in again.printed
    for name, value in before.items():
        if name.startswith("bytes:"):
            assert (again.out / name[6:]).read_bytes() == value, name
        else:
            assert again.json(name) == value, name


def test_demo_closed_loop_table_has_every_row_and_the_expert_drives(demo: DemoRun):
    """The closed-loop table (printed, table.md, table.json) has every row; the expert scores
    >= 0.95 nuPlan and pdm-closed (privileged, ground-truth agents) has no at-fault collision."""
    rows = demo.json("closedloop/table.json")
    assert set(rows) == set(CLOSEDLOOP_ROWS)
    table = (demo.out / "closedloop" / "table.md").read_text()
    at = [table.index(f"| {label} |") for label in CLOSEDLOOP_ROWS]
    assert at == sorted(at)  # in the order of the rows
    assert all(f"| {label} |" in demo.printed for label in CLOSEDLOOP_ROWS)  # fmt: skip
    assert rows["expert"]["score_nuplan"] >= 0.95
    assert rows["pdm-closed"]["collision_at_fault_rate"] == 0.0
    assert rows["constant-velocity"]["score_nuplan"] < rows["expert"]["score_nuplan"] - 0.3
    report = (demo.out / "report" / "summary.md").read_text()
    assert "Closed loop" in report and "ppad" in report


def test_demo_refined_ppad_executed_kinematics_as_measured(demo: DemoRun):
    """Measured facts of the refined PPAD drives (the issue expected no more violations than
    raw; that does not hold, README "Closed loop" says why): the raw drives break no kinematic
    limit; the refined ones break only the jerk limit, on at most 4 steps in all (the
    camera-only checkpoint: 2 in scene-0012, 2 in scene-0013, where the tracker hands the ego
    from one refined plan to the next; every accepted plan meets the limits itself)."""
    import csv

    rows = list(csv.DictReader((demo.out / "closedloop" / "ppad" / "per_scenario.csv").open()))
    steps = {v: {q: sum(int(r[f"kinematic_{q}_violating_steps"]) for r in rows
                        if r["variant"] == v) for q in KINEMATIC}
             for v in ("raw", "refined")}  # fmt: skip
    assert all(n == 0 for n in steps["raw"].values()), steps["raw"]
    assert all(n == 0 for q, n in steps["refined"].items() if q != "jerk"), steps["refined"]
    assert steps["refined"]["jerk"] <= 4
