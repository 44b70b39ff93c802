"""`ppad_opt.outputs.check_output`: the output rule of every command."""

from pathlib import Path

import pytest

from ppad_opt.outputs import OutputError, check_output


def test_a_new_path_may_be_written(tmp_path: Path):
    assert check_output(tmp_path / "p.jsonl", overwrite=False) == tmp_path / "p.jsonl"


def test_an_existing_file_needs_overwrite(tmp_path: Path):
    out = tmp_path / "p.jsonl"
    out.write_text("old\n")
    with pytest.raises(OutputError, match=r"--out .*p.jsonl already exists: pass --overwrite"):
        check_output(out, overwrite=False)
    assert check_output(out, overwrite=True) == out
    assert out.read_text() == "old\n"  # checking never touches it


@pytest.mark.parametrize("overwrite", [False, True])
def test_an_input_is_never_an_output(tmp_path: Path, monkeypatch, overwrite: bool):
    plans = tmp_path / "p.jsonl"
    plans.write_text("x\n")
    monkeypatch.chdir(tmp_path)
    for out in (plans, Path("p.jsonl"), tmp_path / "." / "p.jsonl"):
        with pytest.raises(OutputError, match="is also the input --plans"):
            check_output(out, overwrite=overwrite, inputs={"--plans": plans})
    link = tmp_path / "link.jsonl"
    link.symlink_to(plans)
    with pytest.raises(OutputError, match="is also the input --plans"):
        check_output(link, overwrite=overwrite, inputs={"--plans": "p.jsonl"})


def test_a_folder_output_may_not_hold_an_input(tmp_path: Path):
    (tmp_path / "run").mkdir()
    plans = tmp_path / "run" / "p.jsonl"
    plans.write_text("x\n")
    with pytest.raises(OutputError, match=r"--out .*run holds the input --plans"):
        check_output(tmp_path / "run", overwrite=True, inputs={"--plans": plans}, kind="dir")
    assert check_output(tmp_path / "other", overwrite=False, inputs={"--plans": plans}, kind="dir")


def test_the_kind_of_an_existing_path_must_match(tmp_path: Path):
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a folder; expected the path of a file"):
        check_output(tmp_path / "folder", overwrite=True)
    with pytest.raises(OutputError, match="is a file; expected a folder"):
        check_output(tmp_path / "file", overwrite=True, kind="dir")


def test_the_flag_is_named(tmp_path: Path):
    (tmp_path / "w").mkdir()
    with pytest.raises(OutputError, match=r"^--dataroot-out .*w already exists"):
        check_output(tmp_path / "w", overwrite=False, kind="dir", flag="--dataroot-out")
