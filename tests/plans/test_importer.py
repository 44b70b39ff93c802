"""Plans of a foreign planner: the cache's GT exported as a foreign file (jsonl, VAD's
results_nusc.pkl / .json) and imported through `ppad plans import` scores L2 0 in `ppad eval`;
an absent command is the cache's; bad input is refused naming file, line or entry, sample and
field; the output rule; `write_plans_for_cache` from per-sample arrays."""

from __future__ import annotations

import json
import os
import pickle
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from ppad_opt.cli import main
from ppad_opt.data.cache import Cache
from ppad_opt.evaluation.evaluate import evaluate
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.planners.gt import gt_plan
from ppad_opt.plans.format import PlanFlags, PlansError, dataset_fingerprint, read_plans
from ppad_opt.plans.importer import write_plans_for_cache
from ppad_opt.plans.vad import VAD_FLAGS
from ppad_opt.types import Command
from tests.planners.tiny_cache import convert_tiny_world

HORIZONS = ("1s", "2s", "3s", "avg")
OTHER_COMMAND_SHIFT_M = np.array([1.0, 0.0])  # the plans for the commands not given


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("import") / "cache")


def gt(cache: Cache) -> dict[str, np.ndarray]:
    """token -> (T, 2) [m] the cache's GT future, what the `gt` planner plans."""
    steps = cache.convert_config.future_steps
    return {t: gt_plan(cache.record(i), steps) for i, t in enumerate(cache.tokens)}


def gt_rows(cache: Cache, with_command: bool) -> list[dict[str, Any]]:
    """The GT as foreign jsonl rows (with the GT command by name, or without one)."""
    rows = []
    for i, (token, plan) in enumerate(gt(cache).items()):
        row: dict[str, Any] = {"sample_token": token, "ego_plan": plan.tolist()}
        if with_command:
            row["command"] = Command(int(cache.command[i])).name
        rows.append(row)
    return rows


def write_jsonl(path: Path, rows: list[Any]) -> Path:
    lines = [r if isinstance(r, str) else json.dumps(r) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def vad_entry(plan: np.ndarray, command: int) -> tuple[np.ndarray, np.ndarray]:
    """VAD's [ego_fut_preds, ego_fut_cmd] for a GT `plan` (T, 2): per-step offsets for the
    three commands (the given one the GT, the others shifted) and the (1, 1, 1, 3) one-hot."""
    offsets = np.diff(np.vstack([np.zeros(2), plan]), axis=0)
    preds = np.stack([offsets] * len(Command))
    preds[:, 0] += OTHER_COMMAND_SHIFT_M
    preds[command] = offsets
    one_hot = np.zeros((1, 1, 1, len(Command)), dtype=np.float32)
    one_hot[0, 0, 0, command] = 1.0
    return preds.astype(np.float32), one_hot


def vad_results(cache: Cache, as_tensors: bool) -> dict[str, Any]:
    """The dict VAD's format_results dumps (detections and map vectors abridged)."""
    plan_results: dict[str, list[Any]] = {}
    results, map_results = {}, {}
    for i, (token, plan) in enumerate(gt(cache).items()):
        preds, one_hot = vad_entry(plan, int(cache.command[i]))
        entry = [torch.from_numpy(preds), torch.from_numpy(one_hot)] if as_tensors else None
        plan_results[token] = entry or [preds.tolist(), one_hot.tolist()]
        box = {"sample_token": token, "translation": [1.0, 2.0, 0.5], "detection_name": "car",
               "detection_score": np.float32(0.7)}  # fmt: skip
        results[token] = [box]
        vector = {"pts": np.zeros((20, 2), np.float32), "pts_num": 20, "cls_name": "divider",
                  "type": np.int64(0), "confidence_level": np.float32(0.9)}  # fmt: skip
        map_results[token] = {"sample_token": token, "vectors": [vector]}
    if not as_tensors:
        return {"plan_results": plan_results}
    meta = {"use_camera": True, "use_lidar": False}
    return {"meta": meta, "results": results, "map_results": map_results,
            "plan_results": plan_results}  # fmt: skip


def write_vad(path: Path, data: Any) -> Path:
    """As mmcv.dump writes it: pickle protocol 2 for .pkl, JSON otherwise."""
    if path.suffix == ".pkl":
        path.write_bytes(pickle.dumps(data, protocol=2))
    else:
        path.write_text(json.dumps(data), encoding="utf-8")
    return path


def run_import(data: Path, src: Path, out: Path, *extra: str) -> int:
    return main(["plans", "import", "--data", str(data), "--in", str(src), "--out", str(out),
                 *extra])  # fmt: skip


def stp3_l2(cache: Cache, plans: Path, out: Path) -> dict[str, float]:
    res = evaluate(cache, plans, out, MetricsConfig(), progress=False)
    return res.metrics["convention"]["stp3"]["raw"]["l2"]


# ----------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("with_command", [True, False], ids=["command", "no-command"])
def test_jsonl_round_trip_scores_zero_l2(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str], with_command: bool
) -> None:
    src = write_jsonl(tmp_path / "mine.jsonl", gt_rows(cache, with_command)[::-1])
    out = tmp_path / "p.jsonl"
    assert run_import(cache.path, src, out) == 0
    derived = 0 if with_command else len(cache)
    printed = capsys.readouterr().out
    assert f"{len(cache)} plans of 'mine' ({derived} commands from the cache)" in printed
    header, records = read_plans(out)
    assert header.dataset == dataset_fingerprint(cache.manifest)
    assert header.producer.planner == "mine"
    assert header.flags == PlanFlags(False, False, "gt")
    assert [r.sample_token for r in records] == list(cache.tokens)  # cache order
    assert [int(r.command) for r in records] == cache.command.tolist()
    plans = gt(cache)
    for r in records:
        np.testing.assert_array_equal(r.ego_plan, plans[r.sample_token])
    assert stp3_l2(cache, out, tmp_path / "eval") == dict.fromkeys(HORIZONS, 0.0)


@pytest.mark.parametrize("suffix", [".pkl", ".json"])
def test_vad_round_trip_scores_zero_l2(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    src = write_vad(tmp_path / f"results_nusc{suffix}", vad_results(cache, suffix == ".pkl"))
    out = tmp_path / "vad.jsonl"
    assert run_import(cache.path, src, out, "--format", "vad") == 0
    assert f"{len(cache)} plans of 'vad' (0 commands from the cache)" in capsys.readouterr().out
    header, records = read_plans(out)
    assert header.flags == VAD_FLAGS and header.producer.planner == "vad"
    assert [int(r.command) for r in records] == cache.command.tolist()
    plans = gt(cache)
    for r in records:
        want = plans[r.sample_token]
        np.testing.assert_allclose(r.ego_plan, want, atol=1e-5)  # VAD's float32 offsets
        assert r.ego_plans_per_command is not None
        for c in Command:
            shift = 0.0 if c == r.command else OTHER_COMMAND_SHIFT_M
            np.testing.assert_allclose(r.ego_plans_per_command[c], want + shift, atol=1e-5)
    l2 = stp3_l2(cache, out, tmp_path / "eval")
    assert l2 == pytest.approx(dict.fromkeys(HORIZONS, 0.0), abs=1e-5)


def test_an_absent_command_is_the_caches_and_a_given_one_is_kept(
    cache: Cache, tmp_path: Path
) -> None:
    rows = gt_rows(cache, with_command=False)
    assert cache.command[0] == Command.LEFT  # the tiny world's first sample turns left
    rows[1]["command"] = "RIGHT"  # a planner's own (predicted) command; the GT is STRAIGHT
    rows[2]["command"] = 2  # VAD's index of STRAIGHT
    src = write_jsonl(tmp_path / "mine.jsonl", rows)
    out = tmp_path / "p.jsonl"
    assert run_import(cache.path, src, out, "--command-source", "predicted") == 0
    header, records = read_plans(out)
    assert header.flags.command_source == "predicted"
    want = cache.command.tolist()
    want[1] = Command.RIGHT
    assert [int(r.command) for r in records] == want


# ----------------------------------------------------------------------------- bad input


Edit = Callable[[Any, list[str]], Any]


def _replace(i: int, **fields: Any) -> Edit:
    def edit(rows: list[Any], tokens: list[str]) -> list[Any]:
        rows[i] = {**rows[i], **fields}
        return rows

    return edit


def _shorten_third(rows: list[Any], tokens: list[str]) -> list[Any]:
    rows[2]["ego_plan"] = rows[2]["ego_plan"][:5]
    return rows


def _null_in_third(rows: list[Any], tokens: list[str]) -> list[Any]:
    rows[2]["ego_plan"][4][1] = None
    return rows


def _add_unknown(rows: list[Any], tokens: list[str]) -> list[Any]:
    return [*rows, {"sample_token": "nope", "ego_plan": rows[0]["ego_plan"]}]


# (edit of the GT rows, pattern of the message; {i} is the i-th cache token; 20 samples)
JSONL_CASES = [
    pytest.param(lambda rows, t: [rows[0], "{oops", *rows[2:]],
                 r"mine\.jsonl:2: not valid JSON", id="not-json"),
    pytest.param(_replace(0, egoplan=[]),
                 r"mine\.jsonl:1: sample '{0}', field 'egoplan': unknown", id="unknown-field"),
    pytest.param(lambda rows, t: [{"sample_token": t[0]}, *rows[1:]],
                 r"mine\.jsonl:1: sample '{0}', field 'ego_plan': missing", id="no-ego-plan"),
    pytest.param(_shorten_third,
                 r"mine\.jsonl:3: sample '{2}', field 'ego_plan': expected shape \(6, 2\), "
                 r"got \(5, 2\)", id="short-plan"),
    pytest.param(_null_in_third,
                 r"mine\.jsonl:3: sample '{2}', field 'ego_plan': non-finite value at index "
                 r"\[4, 1\]", id="null-value"),
    pytest.param(_replace(1, command="UP"),
                 r"mine\.jsonl:2: sample '{1}', field 'command': expected RIGHT\|LEFT\|STRAIGHT",
                 id="bad-command"),
    pytest.param(_replace(1, command="LEFT"),
                 r"mine\.jsonl:2: sample '{1}', field 'command': LEFT but the GT command is "
                 r"STRAIGHT", id="not-the-gt-command"),
    pytest.param(_add_unknown,
                 r"mine\.jsonl:21: sample 'nope', field 'sample_token': not a sample of the "
                 r"cache", id="unknown-sample"),
    pytest.param(lambda rows, t: rows[1:],
                 r"mine\.jsonl: sample '{0}', field 'sample_token': in the cache but not in "
                 r"the plans", id="missing-sample"),
    pytest.param(lambda rows, t: [*rows, rows[0]],
                 r"mine\.jsonl:1, \S*mine\.jsonl:21: sample '{0}', field 'sample_token': "
                 r"appears 2 times", id="duplicate"),
    pytest.param(lambda rows, t: [{"format": "ppad-plans"}, *rows],
                 r"mine\.jsonl:1: already a ppad-plans file", id="a-ppad-plans-file"),
]  # fmt: skip


@pytest.mark.parametrize(("edit", "pattern"), JSONL_CASES)
def test_bad_jsonl_is_refused_naming_line_sample_and_field(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: Edit, pattern: str
) -> None:
    rows = edit(gt_rows(cache, with_command=False), list(cache.tokens))
    src = write_jsonl(tmp_path / "mine.jsonl", rows)
    out = tmp_path / "p.jsonl"
    assert run_import(cache.path, src, out) == 2
    err = capsys.readouterr().err
    assert re.search(pattern.format(*cache.tokens), err)
    assert "--skip-invalid" not in err  # `plans import` has no such flag
    assert not out.exists()


def _vad_entry_of_fourth(entry: Any) -> Edit:
    def edit(data: dict[str, Any], tokens: list[str]) -> Any:
        data["plan_results"][tokens[3]] = entry
        return data

    return edit


STRAIGHT = np.eye(3)[Command.STRAIGHT]
AT_FOURTH = r"results_nusc\.pkl: plan_results\['{3}'\]: sample '{3}'"
VAD_CASES = [
    pytest.param(_vad_entry_of_fourth([np.zeros((6, 2)), STRAIGHT]),
                 AT_FOURTH + r", field 'ego_fut_preds': expected \(3 commands, T steps, 2\)",
                 id="preds-of-one-command"),
    pytest.param(_vad_entry_of_fourth([np.zeros((3, 6, 2)), np.array([[[[1.0, 1.0, 0.0]]]])]),
                 AT_FOURTH + r", field 'ego_fut_cmd': expected a one-hot of 3 values .*"
                 r"got \[1\.0, 1\.0, 0\.0\]", id="two-commands-set"),
    pytest.param(_vad_entry_of_fourth(np.zeros((3, 6, 2))),
                 AT_FOURTH + r": expected \[ego_fut_preds, ego_fut_cmd\]", id="not-a-pair"),
    pytest.param(_vad_entry_of_fourth([np.zeros((3, 4, 2)), STRAIGHT]),
                 AT_FOURTH + r", field 'ego_plan': expected shape \(6, 2\), got \(4, 2\)",
                 id="wrong-horizon"),
    pytest.param(lambda data, t: {"results": {}},
                 r"results_nusc\.pkl: expected a dict with 'plan_results'", id="no-plan-results"),
    pytest.param(lambda data, t: [{"metric_results": {}}] * 2,
                 r"results_nusc\.pkl: a list of 2 results, as tools/test\.py --out saves them",
                 id="test-py-out-list"),
]  # fmt: skip


@pytest.mark.parametrize(("edit", "pattern"), VAD_CASES)
def test_bad_vad_results_are_refused_naming_entry_sample_and_field(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: Edit, pattern: str
) -> None:
    data = edit(vad_results(cache, as_tensors=True), list(cache.tokens))
    src = write_vad(tmp_path / "results_nusc.pkl", data)
    out = tmp_path / "p.jsonl"
    assert run_import(cache.path, src, out, "--format", "vad") == 2
    assert re.search(pattern.format(*cache.tokens), capsys.readouterr().err)
    assert not out.exists()


class _MakesADirectory:
    """A pickle payload that runs `os.mkdir` when unpickled by a plain `pickle.load`."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, ...]:
        return (os.mkdir, (str(self.path),))


def test_a_pickle_naming_another_global_is_refused_before_it_runs(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "ran"
    data = vad_results(cache, as_tensors=True)
    data["meta"] = _MakesADirectory(marker)
    src = write_vad(tmp_path / "results_nusc.pkl", data)
    assert run_import(cache.path, src, tmp_path / "p.jsonl", "--format", "vad") == 2
    err = capsys.readouterr().err
    assert f"global '{os.mkdir.__module__}.mkdir' is not allowed" in err
    assert not marker.exists()


# ----------------------------------------------------------------------------- output rule


def test_an_existing_out_needs_overwrite_and_the_input_is_never_the_output(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write_jsonl(tmp_path / "mine.jsonl", gt_rows(cache, with_command=True))
    before = src.read_bytes()
    out = tmp_path / "p.jsonl"
    out.write_text("old\n")
    assert run_import(cache.path, src, out) == 2
    assert "--out" in capsys.readouterr().err and out.read_text() == "old\n"
    assert run_import(cache.path, src, out, "--overwrite") == 0
    assert read_plans(out)[0].dataset == dataset_fingerprint(cache.manifest)
    for extra in ((), ("--overwrite",)):
        assert run_import(cache.path, src, src, *extra) == 2
        assert "is also the input --in" in capsys.readouterr().err
    assert src.read_bytes() == before


# ----------------------------------------------------------------------------- public API


def test_write_plans_for_cache_from_arrays(cache: Cache, tmp_path: Path) -> None:
    out = tmp_path / "api.jsonl"
    flags = PlanFlags(ego_status_in_bev=False, ego_status_in_planner=True)
    write_plans_for_cache(out, cache, gt(cache), planner="my-planner", flags=flags)
    header, records = read_plans(out)
    assert header.producer.planner == "my-planner" and header.flags == flags
    assert [int(r.command) for r in records] == cache.command.tolist()
    assert stp3_l2(cache, out, tmp_path / "eval") == dict.fromkeys(HORIZONS, 0.0)
    with pytest.raises(FileExistsError, match="already exists"):
        write_plans_for_cache(out, cache, gt(cache), planner="my-planner")


def test_write_plans_for_cache_names_the_bad_sample_and_writes_nothing(
    cache: Cache, tmp_path: Path
) -> None:
    out = tmp_path / "api.jsonl"
    plans = gt(cache)
    first, second = cache.tokens[:2]
    del plans[first]
    with pytest.raises(PlansError, match=f"sample '{first}', field 'sample_token': in the cache"):
        write_plans_for_cache(out, cache, plans, planner="mine")
    plans = gt(cache)
    where = rf"ego_plans\['{second}'\]: sample '{second}', field 'command': LEFT but"
    with pytest.raises(PlansError, match=where):
        write_plans_for_cache(out, cache, plans, planner="mine", commands={second: Command.LEFT})
    assert not out.exists()
