"""Issue 13 on the `ppad` command: outputs, inputs and flag messages (cases 2, 3, 5, 6, 11, 20,
21, 23, 24, 25). The rule: an output that exists is refused unless `--overwrite`, no command
writes over one of its own inputs, and every error is one line naming the flag.

Interruptions (cases 12, 26) are in test_cli_interrupts.py.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from ppad_opt.cli import main
from ppad_opt.jobs.plan import plan
from ppad_opt.planners import make_planner
from ppad_opt.plans.format import read_plans
from ppad_opt.report import build_report
from ppad_opt.viz.scene import frame_filename
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="module")
def env(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """The tiny world's mini_val cache (10 samples) with gt and constant-velocity plans."""
    tmp = tmp_path_factory.mktemp("cli_faults")
    cache = convert_tiny_world(tiny_world, tmp / "val", "mini_val")
    gt = plan(cache, make_planner(name="gt"), tmp / "gt.jsonl", progress=False)
    cv = plan(cache, make_planner(name="constant-velocity"), tmp / "cv.jsonl", progress=False)
    return SimpleNamespace(root=tiny_world, cache=cache, data=str(cache.path), gt=gt, cv=cv)


def digest(path: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under `path` (or of `path` itself)."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def run(argv: list[str | Path], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """(exit status, stderr) of `ppad argv`."""
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


# --------------------------------------------------------------- an existing output (2, 20, 21)


def _existing(env: SimpleNamespace, tmp: Path, command: str) -> tuple[list[str | Path], Path]:
    """(argv of `command`, the output it would write), that output made to exist first."""
    e = tmp / "existing"
    argv: dict[str, list[str | Path]] = {
        "world": ["world", "--out", e, "--preset", "tiny"],
        "convert": ["convert", "--dataroot", env.root, "--version", "v1.0-mini", "--out", e],
        "plan": ["plan", "--data", env.data, "--planner", "gt", "--out", e],
        "refine": ["refine", "--plans", env.cv, "--data", env.data, "--out", e],
        "eval": ["eval", "--data", env.data, "--plans", env.cv, "--out", e],
        "report": ["report", "--data", env.data, "--plans", env.cv, "--out", e, "--worst", "1"],
        "viz": ["viz", "--data", env.data, "--index", "0", "--out", e],
        "export": ["export", "--checkpoint", tmp / "step.pt", "--out", e],
        "bench": ["bench", "eval", "--out", e, "--data", env.data, "--samples", "3"],
    }
    target = {
        "viz": e / frame_filename(env.cache.record(0)),
        "bench": e / "bench_eval.json",
    }.get(command, e)
    if command in ("world", "convert", "eval", "report"):
        target.mkdir()
        (target / "keep.txt").write_text("mine")
    else:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("mine")
    (tmp / "step.pt").write_bytes(b"not loaded: the output is checked first")
    return argv[command], target


@pytest.mark.parametrize(
    "command",
    ["world", "convert", "plan", "refine", "eval", "report", "viz", "export", "bench"],
)
def test_an_existing_output_is_refused_without_overwrite(env, tmp_path, capsys, command: str):
    argv, target = _existing(env, tmp_path, command)
    before = digest(target)
    code, err = run(argv, capsys)
    assert code == 2
    refused = f"--out {target} already exists: pass --overwrite to replace it"
    assert err == f"ppad {command}: error: {refused}\n"
    assert digest(target) == before


@pytest.mark.parametrize("command", ["plan", "refine", "eval"])
def test_overwrite_replaces_an_existing_output(env, tmp_path, capsys, command: str):
    argv, target = _existing(env, tmp_path, command)
    code, err = run([*argv, "--overwrite"], capsys)
    assert code == 0 and "error" not in err
    if command == "eval":
        assert listing(target) == ["metrics.json", "per_sample.csv", "timing.json"]
    else:
        _, records = read_plans(target)
        assert [r.sample_token for r in records] == list(env.cache.tokens)


def test_world_names_the_flag_not_the_keyword(tmp_path, capsys):
    (tmp_path / "w").mkdir()
    code, err = run(["world", "--out", tmp_path / "w", "--preset", "tiny"], capsys)
    assert code == 2 and "--overwrite" in err and "overwrite=True" not in err


def test_eval_into_an_existing_file_says_it_is_a_file(env, tmp_path, capsys):
    out = tmp_path / "results"
    out.write_text("mine")
    code, err = run(["eval", "--data", env.data, "--plans", env.cv, "--out", out, "--overwrite"],
                    capsys)  # fmt: skip
    assert code == 2
    assert err == f"ppad eval: error: --out {out} is a file; expected a folder to write\n"
    assert out.read_text() == "mine"


# --------------------------------------------------------------- an input is never an output (3)


def _input_cases(env: SimpleNamespace, tmp: Path) -> dict[str, tuple[list[str | Path], Path]]:
    """name -> (argv, the input file it names as an output)."""
    plans = tmp / "p.jsonl"
    plans.write_bytes(env.cv.read_bytes())
    (tmp / "p.refine.csv").write_text("sample_token,refine_ms\n")
    (tmp / "link.jsonl").symlink_to(plans)
    refine: list[str | Path] = ["refine", "--plans", plans, "--data", env.data]
    data: list[str | Path] = ["--data", env.data, "--plans", plans]
    return {
        "refine into its plans": ([*refine, "--out", plans], plans),
        "refine into its plans by a link": ([*refine, "--out", tmp / "link.jsonl"], plans),
        "refine over the refine csv of its plans": ([*refine, "--out", tmp / "p.json"], plans),
        "report into the folder of its plans": (["report", *data, "--out", tmp], plans),
        "eval into the folder of its plans": (["eval", *data, "--out", tmp], plans),
    }


@pytest.mark.parametrize("overwrite", [False, True])
@pytest.mark.parametrize(
    "case",
    [
        "refine into its plans",
        "refine into its plans by a link",
        "refine over the refine csv of its plans",
        "report into the folder of its plans",
        "eval into the folder of its plans",
    ],
)
def test_no_command_writes_over_its_input(env, tmp_path, capsys, case: str, overwrite: bool):
    argv, protected = _input_cases(env, tmp_path)[case]
    before = digest(tmp_path)
    code, err = run([*argv, *(["--overwrite"] if overwrite else [])], capsys)
    assert code == 2
    assert "is also the input" in err or f"holds the input --plans ({protected})" in err
    assert err.count("\n") == 1
    assert digest(tmp_path) == before


# --------------------------------------------------------------- the report folder (5, 6)


def test_an_interrupted_report_leaves_the_old_report_as_it_was(env, tmp_path, monkeypatch):
    out = tmp_path / "report"
    build_report(env.cache, env.gt, out, worst=2, progress=False)
    before = digest(out)
    import ppad_opt.viz.camera

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt  # after eval/, samples.csv and histograms.png are written

    monkeypatch.setattr(ppad_opt.viz.camera, "render_camera", interrupted)
    with pytest.raises(KeyboardInterrupt):
        build_report(env.cache, env.cv, out, worst=2, progress=False)
    assert digest(out) == before
    assert listing(tmp_path) == ["report"]


def test_a_new_report_keeps_no_picture_of_the_old_one(env, tmp_path, capsys):
    out = tmp_path / "report"
    build_report(env.cache, env.cv, out, worst=3, progress=False)
    assert sum(name.startswith("worst_3_") for name in listing(out)) == 2  # BEV + CAM_FRONT
    code, _ = run(["report", "--data", env.data, "--plans", env.gt, "--out", out, "--worst", "1",
                   "--overwrite"], capsys)  # fmt: skip
    assert code == 0
    worst = [name for name in listing(out) if name.startswith("worst_")]
    assert len(worst) == 2 and all(name.startswith("worst_1_") for name in worst)
    html = (out / "summary.html").read_text()
    assert all(name in html for name in worst)
    assert listing(tmp_path) == ["report"]


# --------------------------------------------------------------- a folder for a file (11)


@pytest.mark.parametrize(
    ("command", "flag", "expected"),
    [
        ("eval", "--plans", "expected a plans file (JSON Lines)"),
        ("refine", "--plans", "expected a plans file (JSON Lines)"),
        ("report", "--plans", "expected a plans file (JSON Lines)"),
        ("plan", "--out", "expected the path of a file to write"),
    ],
)
def test_a_folder_where_a_file_belongs_is_one_line(
    env, tmp_path, capsys, command: str, flag: str, expected: str
):
    folder = tmp_path / "folder"
    folder.mkdir()
    argv: dict[str, list[str | Path]] = {
        "eval": ["eval", "--data", env.data, "--plans", folder, "--out", tmp_path / "e"],
        "refine": ["refine", "--data", env.data, "--plans", folder, "--out", tmp_path / "r.jsonl"],
        "report": ["report", "--data", env.data, "--plans", folder, "--out", tmp_path / "r"],
        "plan": ["plan", "--data", env.data, "--planner", "gt", "--out", folder],
    }
    code, err = run(argv[command], capsys)
    assert code == 2
    assert err == f"ppad {command}: error: {flag} {folder} is a folder; {expected}\n"
    assert listing(tmp_path) == ["folder"] and listing(folder) == []


# --------------------------------------------------------------- flag values (23, 24)

REFINE = ["refine", "--plans", "p", "--data", "c", "--out", "r"]


@pytest.mark.parametrize(
    ("argv", "flag", "low", "value"),
    [
        (["world", "--out", "w", "--seed", "-1"], "--seed", 0, "-1"),
        (["demo", "--out", "d", "--seed", "-1"], "--seed", 0, "-1"),
        ([*REFINE, "--workers", "0"], "--workers", 1, "0"),
        ([*REFINE, "--workers", "-3"], "--workers", 1, "-3"),
        (["plan", "--data", "c", "--planner", "gt", "--out", "p", "--refine", "--workers", "0"],
         "--workers", 1, "0"),
        (["report", "--data", "c", "--plans", "p", "--out", "r", "--worst", "-1"],
         "--worst", 0, "-1"),
        (["bench", "eval", "--out", "b", "--data", "c", "--samples", "0"], "--samples", 1, "0"),
        (["bench", "refine", "--out", "b", "--data", "c", "--nlp-samples", "-1"], "--nlp-samples",
         0, "-1"),
    ],
)  # fmt: skip
def test_a_bad_number_names_its_flag(tmp_path, monkeypatch, capsys, argv, flag, low, value):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"error: argument {flag}: expected an integer >= {low}, got {value}\n" in err
    assert listing(tmp_path) == []


# --------------------------------------------------------------- several plans files (25)


def test_eval_of_several_plans_files_names_the_bad_one_and_writes_nothing(env, tmp_path, capsys):
    bad = tmp_path / "bad.jsonl"
    lines = env.cv.read_text().splitlines()
    record = json.loads(lines[3])
    record["ego_plan"] = record["ego_plan"][:4]  # 4 waypoints instead of 6
    bad.write_text("\n".join([*lines[:3], json.dumps(record), *lines[4:]]) + "\n")
    out = tmp_path / "results"
    code, err = run(["eval", "--data", env.data, "--plans", env.gt, bad, "--out", out], capsys)
    assert code == 2
    assert err.startswith(f"ppad eval: error: --plans {bad}: ")
    assert record["sample_token"] in err and "ego_plan" in err
    assert not out.exists()


def test_eval_refuses_two_plans_files_of_the_same_name(env, tmp_path, capsys):
    (tmp_path / "a").mkdir()
    twin = tmp_path / "a" / env.cv.name
    twin.write_bytes(env.cv.read_bytes())
    code, err = run(["eval", "--data", env.data, "--plans", env.cv, twin, "--out", tmp_path / "e"],
                    capsys)  # fmt: skip
    assert code == 2 and "have the same name 'cv'" in err
    assert listing(tmp_path) == ["a"]


# --------------------------------------------------------------- bench --out is not scratch


def test_bench_data_leaves_the_rest_of_its_out_folder_alone(tmp_path, monkeypatch, capsys):
    import ppad_opt.data.converter
    import ppad_opt.world.generate

    out = tmp_path / "bench"
    out.mkdir()
    (out / "bench_eval.json").write_text("{}\n")  # an earlier `ppad bench eval`

    def fake_world(cfg, seed, dataroot, overwrite=False, progress=True):
        dataroot.mkdir()
        return SimpleNamespace(samples=40, simulate_s=1.0, export_s=1.0, samples_per_s=20.0)

    def fake_convert(dataroot, version, cache, progress=True, overwrite=False):
        Path(cache).mkdir()
        return SimpleNamespace(load_seconds=0.5, samples_per_s=40.0, convert_samples_per_s=80.0)

    monkeypatch.setattr(ppad_opt.world.generate, "generate_world", fake_world)
    monkeypatch.setattr(ppad_opt.data.converter, "convert", fake_convert)
    code, _ = run(["bench", "data", "--out", out, "--scenes", "1"], capsys)
    assert code == 0
    assert listing(out) == ["bench_data.json", "bench_eval.json", "cache", "world"]
    assert (out / "bench_eval.json").read_text() == "{}\n"
