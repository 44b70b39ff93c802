"""`ppad ablate` on the tiny world: the rows are the paper's, every row is trained and
evaluated, Table 4's equal-compute column gives the cheaper rows more steps, and a rerun
resumes instead of retraining."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from learned.bench.train_cost import train_step_cost
from learned.training.train_config import TrainConfig
from ppad_opt.ablate.run import run_ablation
from ppad_opt.ablate.tables import TABLES, rows_of
from ppad_opt.cli import main
from ppad_opt.config import load_config
from tests.learned.models.test_ppad_model import ORACLE, SMALL
from tests.planners.tiny_cache import convert_tiny_world

RUN = ["logging.progress=false", "logging.tensorboard=false", "logging.val_every=0",
       "logging.checkpoint_every=0", "cpu_threads=1", "data.batch_size=2",
       "schedule.warmup_steps=1"]  # fmt: skip


@pytest.fixture(scope="module")
def overrides(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, ...]:
    base = tmp_path_factory.mktemp("ablate_caches")
    convert_tiny_world(tiny_world, base / "train", split="mini_train")
    convert_tiny_world(tiny_world, base / "val", split="mini_val")
    paths = [f"data.train_cache={base / 'train'}", f"data.val_cache={base / 'val'}"]
    return (*SMALL, *RUN, *paths)


def _cfg(row_overrides: tuple[str, ...], overrides: tuple[str, ...]) -> TrainConfig:
    return load_config(ORACLE, TrainConfig, [*overrides, *row_overrides])


def test_table_4_rows_are_the_papers_switches(overrides):
    """Table 4's check marks, row by row, read back from the configs the rows build."""
    paper = [  # PPAD, key objects attention, CA collision loss, noisy trajectory
        (0, 0, 0, 0), (1, 0, 0, 0), (1, 1, 0, 0), (1, 0, 1, 1), (1, 1, 1, 0), (1, 1, 0, 1),
        (1, 1, 1, 1),
    ]  # fmt: skip
    rows = rows_of(4)
    assert [r.number for r in rows] == list(range(1, 8))
    for row, marks in zip(rows, paper, strict=True):
        assert row.marks == tuple(bool(m) for m in marks)
        ppad = _cfg(row.overrides, overrides).model.ppad
        assert ppad is not None
        got = (ppad.planner == "iterative", ppad.prediction_planning.key_object_attention,
               ppad.planning_loss.use_ca_collision, ppad.noisy_trajectory.enabled)  # fmt: skip
        assert got == row.marks, row.number


def test_table_5_and_6_rows_set_the_interactions_and_iterations(overrides):
    t5 = [_cfg(r.overrides, overrides).model.ppad for r in rows_of(5)]
    inter = [(p.prediction_planning.interactions.ego_agent, p.prediction_planning.interactions.map,
              p.prediction_planning.interactions.bev,
              p.prediction_planning.interactions.agent_agent) for p in t5]  # fmt: skip
    assert inter == [(True, False, False, True), (True, True, False, True),
                     (True, True, True, True), (True, True, True, False)]  # fmt: skip
    assert [r.in_paper for r in rows_of(5)] == [True, True, True, False]
    for p in t5:  # Table 4 row 5's setting: no noisy branch
        assert p.prediction_planning.key_object_attention and not p.noisy_trajectory.enabled
    t6 = [_cfg(r.overrides, overrides).model.ppad for r in rows_of(6)]
    assert [p.prediction_planning.num_iterations for p in t6] == [2, 3, 6]
    assert all(p.noisy_trajectory.enabled for p in t6)


def test_an_override_of_a_row_switch_or_an_unknown_table_is_refused():
    with pytest.raises(ValueError, match=r"Table 4's rows set 'model\.ppad\.planner'"):
        rows_of(4, ("seed=1", "model.ppad.planner=one_shot"))
    with pytest.raises(ValueError, match="--table must be one of"):
        rows_of(7)
    assert rows_of(6, ("model.ppad.prediction_planning.key_object_shared_layers=true",))


def test_shared_range_layers_cost_the_parameters_of_one_range(overrides):
    row2, row3 = rows_of(4)[1:3]  # without and with key-object attention
    shared = (*overrides, "model.ppad.prediction_planning.key_object_shared_layers=true")
    per_range = train_step_cost(_cfg(row3.overrides, overrides))
    one = train_step_cost(_cfg(row2.overrides, overrides))
    assert per_range.params > one.params
    assert train_step_cost(_cfg(row3.overrides, shared)).params == one.params


def test_table_4_trains_every_row_twice_budgeted_and_resumes(overrides, tmp_path, capsys):
    out = tmp_path / "t4"
    result = run_ablation(4, ORACLE, 1, out, overrides, progress=False)
    printed = capsys.readouterr().out
    assert "parameters" in printed and "GFLOP per training step" in printed
    steps, compute = result.columns["equal_steps"], result.columns["equal_compute"]
    assert [r.steps for r in steps] == [1] * 7
    flops = [r.flops_per_step for r in steps]
    top = max(flops)
    assert [r.steps for r in compute] == [max(1, round(top / f)) for f in flops]
    assert compute[0].steps > 5 * compute[6].steps  # the one-shot head is far cheaper per step
    for r in (*steps, *compute):
        assert r.samples > 0 and all(math.isfinite(v) for v in r.metrics["l2"].values())
        assert Path(r.checkpoint).is_file()
    md = (out / "table4.md").read_text()
    assert md.count("\n| ") == 2 * (1 + 7) and "## equal compute" in md
    saved = json.loads((out / "table4.json").read_text())
    assert [r["steps"] for r in saved["columns"]["equal_compute"]] == [r.steps for r in compute]
    costs = json.loads((out / "costs.json").read_text())
    assert [costs[f"row{i}"]["flops"] for i in range(1, 8)] == flops  # kept for a resume
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*.pt")}
    again = run_ablation(4, ORACLE, 1, out, overrides, progress=False)
    assert "resuming" in capsys.readouterr().out
    assert again.columns == result.columns
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.pt")} == stamps  # nothing retrained


def test_cli_refuses_a_folder_of_another_request(overrides, tmp_path, capsys):
    out = tmp_path / "t6"
    args = ["ablate", "--table", "6", "--config", str(ORACLE), "--steps", "1", "--out", str(out),
            "--no-progress", *overrides]  # fmt: skip
    assert main(args) == 0
    assert len(json.loads((out / "table6.json").read_text())["columns"]["equal_steps"]) == 3
    other = [*args[:6], "2", *args[7:]]
    assert main(other) == 2
    assert "already exists: pass --overwrite" in capsys.readouterr().err
    assert main([*other, "--overwrite"]) == 0
    assert json.loads((out / "ablate.json").read_text())["key"]["steps"] == 2
    assert main(["ablate", "--table", "6", "--config", str(tmp_path / "none.yaml"), "--out",
                 str(tmp_path / "x")]) == 2  # fmt: skip
    assert "--config" in capsys.readouterr().err
    assert TABLES[6][0] == ()
