"""`ppad refine` / `ppad report`: the console tells what the written file holds, and errors
suggest only flags the command has (issue 13, cases 18 and 19).

Plans: the constant-velocity baseline of the tiny val split, stretched to 150 m in 3 s (50 m/s,
within the plausibility bounds, three times the speed limit). OSQP solves every QP ("solved"),
but most answers fail the kinematic re-check and fall back to the raw plan.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.cli import main
from ppad_opt.data.cache import Cache
from ppad_opt.metrics.refine_effect import status_kind
from ppad_opt.plans.format import read_plans, write_plans
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="module")
def val(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Cache, Path]:
    """(tiny val cache, its constant-velocity plans file)."""
    tmp = tmp_path_factory.mktemp("statuses")
    cache = convert_tiny_world(tiny_world, tmp / "val", "mini_val")
    plans = tmp / "cv.jsonl"
    assert main(["plan", "--data", str(cache.path), "--planner", "constant-velocity",
                 "--out", str(plans)]) == 0  # fmt: skip
    return cache, plans


def _stretched(plans: Path, out: Path, reach_m: float) -> Path:
    """The plans with every plan scaled (or, standing still, set straight ahead) to end
    `reach_m` [m] from the ego after 3 s."""
    header, records = read_plans(plans)
    stretched = []
    for r in records:
        xy = np.asarray(r.ego_plan)
        end = float(np.linalg.norm(xy[-1]))
        if end < 1e-3:
            xy = np.stack([np.zeros(6), np.arange(1, 7) / 6.0], axis=1)
            end = 1.0
        stretched.append(dataclasses.replace(r, ego_plan=xy * reach_m / end))
    return write_plans(out, header, stretched)


def _printed_statuses(printed: str) -> dict[str, int]:
    """The "status: N kind; N kind" part of `ppad refine`'s summary line."""
    (line,) = [x for x in printed.splitlines() if x.startswith("refined ")]
    counts = {}
    for part in line.split("status: ", 1)[1].split("; "):
        m = re.fullmatch(r"(\d+) (.+)", part)
        assert m, f"not 'N status' in {line!r}"
        counts[m.group(2)] = int(m.group(1))
    return counts


def test_console_statuses_and_fallbacks_are_what_the_file_holds(val, tmp_path, capsys) -> None:
    cache, cv = val
    plans = _stretched(cv, tmp_path / "fast.jsonl", 150.0)
    out = tmp_path / "refined.jsonl"
    capsys.readouterr()
    # escape_passes=0: no passes from the brake, which would make these plans feasible
    assert main(["refine", "--data", str(cache.path), "--plans", str(plans),
                 "--out", str(out), "escape_passes=0"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    _, refined = read_plans(out)
    in_file = Counter(status_kind(r.refine_status or "") for r in refined)
    fallbacks = sum(r.refine_status.startswith("fallback: ") for r in refined)
    with open(out.with_suffix(".refine.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    # the case that disagreed: OSQP said "solved", the re-check made it a fallback
    assert any(r["found"] == "0" and r["status"] == "solved" for r in rows), rows
    assert _printed_statuses(printed) == dict(in_file), printed
    assert f"({fallbacks});" in printed and fallbacks > 0
    assert f"fallback {100 * fallbacks / len(refined):.1f}%" in printed


def _flags_suggested(message: str) -> set[str]:
    return set(re.findall(r"--[a-z][a-z-]*", message))


def _flags_of(command: str, capsys) -> str:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    return capsys.readouterr().out


def _bad_plans(cv: Path, out: Path) -> tuple[Path, str]:
    """The plans with a null (NaN) waypoint in sample 1 (a bad sample); (file, its token)."""
    lines = cv.read_text().splitlines()
    record = json.loads(lines[2])
    record["ego_plan"][2] = [None, 1.0]
    out.write_text("\n".join([lines[0], lines[1], json.dumps(record), *lines[3:]]) + "\n")
    return out, str(record["sample_token"])


@pytest.mark.parametrize("command", ["refine", "report", "eval"])
def test_errors_on_bad_plans_suggest_only_the_commands_flags(val, tmp_path, capsys, command):
    cache, cv = val
    bad, token = _bad_plans(cv, tmp_path / "bad.jsonl")
    out = tmp_path / ("out.jsonl" if command == "refine" else "out")
    capsys.readouterr()
    assert main([command, "--data", str(cache.path), "--plans", str(bad),
                 "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert token in err and "--skip-invalid" in err, err
    flags = _flags_of(command, capsys)
    for flag in _flags_suggested(err):
        assert re.search(rf"{flag}\b", flags), f"ppad {command} suggests {flag}, has no such flag"


def test_refine_skip_invalid_drops_and_counts_the_bad_sample(val, tmp_path, capsys) -> None:
    cache, cv = val
    bad, token = _bad_plans(cv, tmp_path / "bad.jsonl")
    out = tmp_path / "refined.jsonl"
    capsys.readouterr()
    assert main(["refine", "--data", str(cache.path), "--plans", str(bad), "--out", str(out),
                 "--skip-invalid"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    _, refined = read_plans(out)
    tokens = [r.sample_token for r in refined]
    assert tokens == [t for t in cache.tokens if t != token]
    assert all(r.refine_status is not None for r in refined)
    assert "skipped 1 invalid samples" in printed and "ego_plan: non_finite" in printed, printed
    with open(out.with_suffix(".refine.csv"), newline="") as f:
        assert [r["sample_token"] for r in csv.DictReader(f)] == tokens
    # eval of the result sees the dropped sample as missing: counted again with its flag
    assert main(["eval", "--data", str(cache.path), "--plans", str(out),
                 "--out", str(tmp_path / "eval"), "--skip-invalid"]) == 0  # fmt: skip
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["samples"]["skipped"] == 1
    assert metrics["samples"]["evaluated"] == len(cache) - 1


def test_report_skip_invalid_drops_and_counts_the_bad_sample(val, tmp_path, capsys) -> None:
    cache, cv = val
    bad, token = _bad_plans(cv, tmp_path / "bad.jsonl")
    out = tmp_path / "report"
    assert main(["report", "--data", str(cache.path), "--plans", str(bad), "--out", str(out),
                 "--worst", "1", "--skip-invalid"]) == 0  # fmt: skip
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    assert metrics["samples"]["skipped"] == 1
    assert metrics["samples"]["skipped_reasons"] == {"ego_plan: non_finite": 1}
    assert metrics["samples"]["evaluated"] == len(cache) - 1
    with open(out / "samples.csv", newline="") as f:
        assert token not in {r["sample_token"] for r in csv.DictReader(f)}
    assert "1 invalid samples skipped" in (out / "summary.md").read_text()
