"""The `ppad` command: world -> convert -> summary, and clear errors for bad input."""

import shutil
from pathlib import Path

import pytest

from ppad_opt.cli import main


def test_world_convert_summary_through_the_cli(tiny_world: Path, tmp_path: Path, capsys):
    cache = tmp_path / "cache"
    assert main(["convert", "--dataroot", str(tiny_world), "--version", "v1.0-mini",
                 "--out", str(cache), "--split", "val"]) == 0  # fmt: skip
    assert main(["summary", str(cache)]) == 0
    out = capsys.readouterr().out
    assert "samples 10 in 1 scenes" in out and "commands:" in out


def test_world_config_with_an_unknown_key_names_key_and_file(tmp_path: Path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nroad_map:\n  grid: [2, 2]\n  lane_widht_m: [3.0, 3.5]\n")
    assert main(["world", "--out", str(tmp_path / "w"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "road_map.lane_widht_m" in err and str(bad) in err
    assert not (tmp_path / "w").exists()


def test_world_override_with_an_unknown_key_fails(tmp_path: Path, capsys):
    assert main(["world", "--out", str(tmp_path / "w"), "--preset", "tiny", "traffic.speed=3"]) == 2
    assert "traffic.speed" in capsys.readouterr().err


def test_world_refuses_to_overwrite_an_existing_dataroot(tiny_world: Path, tmp_path: Path, capsys):
    out = tmp_path / "w"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["world", "--out", str(out), "--preset", "tiny"]) == 2
    assert str(out) in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"


def test_convert_of_a_broken_dataroot_names_the_missing_file(
    tiny_world: Path, tmp_path: Path, capsys
):
    root = Path(shutil.copytree(tiny_world, tmp_path / "root"))
    (root / "v1.0-mini" / "sample_annotation.json").unlink()
    code = main(["convert", "--dataroot", str(root), "--version", "v1.0-mini",
                 "--out", str(tmp_path / "cache")])  # fmt: skip
    assert code == 2
    assert "sample_annotation.json" in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()


def test_convert_of_a_wrong_version_lists_the_versions_present(
    tiny_world: Path, tmp_path: Path, capsys
):
    code = main(["convert", "--dataroot", str(tiny_world), "--version", "v1.0-trainval",
                 "--out", str(tmp_path / "cache")])  # fmt: skip
    assert code == 2
    assert "v1.0-mini" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["bench", "nothing"], ["world"]])
def test_argparse_rejects_bad_usage(argv: list[str]):
    with pytest.raises(SystemExit):
        main(argv)


def test_train_plan_eval_through_the_cli(tiny_world: Path, tmp_path: Path, capsys):
    """`ppad train` (ego-MLP, tiny) -> `ppad plan --checkpoint` -> `ppad eval`, with baselines."""
    caches = {}
    for split in ("train", "val"):
        caches[split] = tmp_path / split
        assert main(["convert", "--dataroot", str(tiny_world), "--version", "v1.0-mini",
                     "--out", str(caches[split]), "--split", split]) == 0  # fmt: skip
    run = tmp_path / "run"
    assert main(["train", "--config", "configs/train/ego_mlp_tiny.yaml",
                 f"data.train_cache={caches['train']}", f"data.val_cache={caches['val']}",
                 f"output_dir={run}"]) == 0  # fmt: skip
    plans = [tmp_path / "mlp.jsonl", tmp_path / "cv.jsonl"]
    assert main(["plan", "--data", str(caches["val"]), "--checkpoint", str(run),
                 "--out", str(plans[0])]) == 0  # fmt: skip
    assert main(["plan", "--data", str(caches["val"]), "--planner", "constant-velocity",
                 "--out", str(plans[1])]) == 0  # fmt: skip
    capsys.readouterr()
    out = tmp_path / "eval"
    assert main(["eval", "--data", str(caches["val"]), "--plans", *map(str, plans),
                 "--out", str(out)]) == 0  # fmt: skip
    table = capsys.readouterr().out
    assert "mlp" in table and "cv" in table and "GT floor" in table
    assert (out / "mlp" / "metrics.json").exists() and (out / "cv" / "per_sample.csv").exists()


def test_plan_needs_exactly_one_planner(tiny_world: Path, tmp_path: Path, capsys):
    assert main(["plan", "--data", str(tmp_path), "--out", str(tmp_path / "p.jsonl")]) == 2
    assert "exactly one of --planner" in capsys.readouterr().err
