"""`ppad report` on the tiny world, whose dataroot is named v1.0-mini: the code path a user's
nuScenes mini (or trainval) cache takes. Constant-velocity plans refined against the road
boundaries (the baseline makes no forecasts)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from matplotlib.image import imread

from ppad_opt.cli import main
from ppad_opt.data.cache import Cache
from ppad_opt.kinematics import KINEMATIC_QUANTITIES
from ppad_opt.report import build_report
from ppad_opt.viz import BevStyle
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="module")
def plans(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Cache, Path, Path]:
    """(cache, raw plans, raw + refined plans) of the tiny world's mini_val split."""
    tmp = tmp_path_factory.mktemp("report")
    cache = convert_tiny_world(tiny_world, tmp / "val", "mini_val")
    raw, both = tmp / "cv.jsonl", tmp / "cv_refined.jsonl"
    assert main(["plan", "--data", str(cache.path), "--planner", "constant-velocity",
                 "--out", str(raw)]) == 0  # fmt: skip
    assert main(["plan", "--data", str(cache.path), "--planner", "constant-velocity",
                 "--out", str(both), "--refine"]) == 0  # fmt: skip
    return cache, raw, both


def test_report_of_refined_plans_has_csv_summary_and_readable_pngs(plans, tmp_path) -> None:
    cache, _, both = plans
    assert cache.manifest["version"] == "v1.0-mini"
    res = build_report(cache, both, tmp_path / "r", worst=3, progress=False)
    with open(res.samples_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(cache)
    for kind in ("raw", "refined"):
        for column in ("l2_avg_m", "collision_box", "curb", "kinematic_any",
                       *(f"{q}_excess" for q in KINEMATIC_QUANTITIES)):  # fmt: skip
            assert f"{kind}_{column}" in rows[0], f"{kind}_{column}"
    assert all(r["refine_status"] for r in rows) and all(float(r["refine_ms"]) > 0 for r in rows)
    # the raw plan's excess over a limit is what the CSV says the evaluation found
    first = res.evaluation.samples[0]
    assert float(rows[0]["raw_jerk_excess"]) == pytest.approx(
        first.kinematics["raw"].excess["jerk"], abs=1e-6
    )
    md, page = res.markdown.read_text(), res.html.read_text()
    for text in ("Raw vs refined", "Refinement", "fallback rate", "worst samples", "L2 stp3"):
        assert text in md and text in page, text
    assert len(res.images) == 7  # histograms + 3 worst samples in BEV and in CAM_FRONT
    for png in res.images:
        assert f"({png.name})" in md and f'src="{png.name}"' in page
    width, height = BevStyle().pixels
    assert imread(res.images[1]).shape[:2] == (height, width)
    assert res.images[2].name.endswith("_cam.png") and imread(res.images[2]).shape[1] >= 900
    assert imread(res.images[0]).shape[0] > 500


def test_report_of_raw_plans_says_there_is_no_refinement(plans, tmp_path, capsys) -> None:
    cache, raw, _ = plans
    assert main(["report", "--data", str(cache.path), "--plans", str(raw),
                 "--out", str(tmp_path / "r"), "--worst", "1"]) == 0  # fmt: skip
    assert "report:" in capsys.readouterr().out
    md = (tmp_path / "r" / "summary.md").read_text()
    assert "carry no refined plans" in md
    header = (tmp_path / "r" / "samples.csv").read_text().splitlines()[0]
    assert "raw_l2_avg_m" in header and "refined_" not in header


def test_report_of_plans_for_another_cache_is_refused(plans, tiny_world, tmp_path, capsys):
    _, raw, _ = plans
    other = convert_tiny_world(tiny_world, tmp_path / "train", "mini_train")
    assert main(["report", "--data", str(other.path), "--plans", str(raw),
                 "--out", str(tmp_path / "r")]) == 2  # fmt: skip
    assert "ppad report: error" in capsys.readouterr().err
    assert not (tmp_path / "r" / "summary.md").exists()
