"""Tests for ppad_opt.atomic: failed writes leave the old content and no temporary files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ppad_opt.atomic import (
    atomic_directory,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
)


def listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_write_creates_parents_and_replaces(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "plans.txt"
    assert atomic_write_text(target, "first") == target
    atomic_write_text(target, "second, longer")
    assert target.read_text() == "second, longer"
    atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert listing(target.parent) == ["plans.txt"]


def test_failure_during_fsync_keeps_old_content_and_no_temp_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "result.json"
    atomic_write_text(target, "old")

    def broken_fsync(fd: int) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new content that never lands")
    assert target.read_text() == "old"
    assert listing(tmp_path) == ["result.json"]


def test_interrupt_during_replace_keeps_old_content(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "result.bin"
    atomic_write_bytes(target, b"old")

    def interrupted(src: object, dst: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old"
    assert listing(tmp_path) == ["result.bin"]


def test_json_round_trip_and_unserialisable_object_touches_nothing(tmp_path: Path) -> None:
    target = tmp_path / "metrics.json"
    obj = {"l2_m": [0.1, 0.25, 0.5], "name": "straight_road_no_agents", "n": 3, "ok": True}
    atomic_write_json(target, obj, indent=2)
    assert json.loads(target.read_text()) == obj
    assert target.read_text().endswith("}\n")
    with pytest.raises(TypeError):
        atomic_write_json(target, {"bad": object()})
    assert json.loads(target.read_text()) == obj
    assert listing(tmp_path) == ["metrics.json"]


def test_directory_appears_only_on_success(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    with atomic_directory(final) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".cache.partial-")
        (tmp / "manifest.json").write_text("{}")
        assert not final.exists()
    assert listing(final) == ["manifest.json"]
    assert listing(tmp_path) == ["cache"]


def test_directory_exception_leaves_nothing(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    with pytest.raises(RuntimeError, match="conversion failed"), atomic_directory(final) as tmp:
        (tmp / "half_written.bin").write_bytes(b"x")
        raise RuntimeError("conversion failed")
    assert listing(tmp_path) == []


def test_directory_exists_without_overwrite_raises_and_keeps_old(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with pytest.raises(FileExistsError, match="cache"), atomic_directory(final):
        pytest.fail("the body must not run when the target exists")
    assert listing(final) == ["old.txt"]
    assert listing(tmp_path) == ["cache"]


def test_directory_created_concurrently_is_detected_on_exit(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    with pytest.raises(FileExistsError), atomic_directory(final) as tmp:
        (tmp / "new.txt").write_text("new")
        final.mkdir()  # someone else finished first
    assert listing(final) == []
    assert listing(tmp_path) == ["cache"]


def test_directory_overwrite_replaces_and_removes_old(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with atomic_directory(final, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
        assert listing(final) == ["old.txt"]  # untouched until the block ends
    assert listing(final) == ["new.txt"]
    assert listing(tmp_path) == ["cache"]


def test_directory_overwrite_with_exception_keeps_old(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with pytest.raises(ValueError), atomic_directory(final, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
        raise ValueError
    assert listing(final) == ["old.txt"]
    assert listing(tmp_path) == ["cache"]


def dead_pid() -> int:
    """The id of a process that has just ended (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def leftovers(folder: Path, name: str, pid: int) -> list[Path]:
    """What a run of process `pid` killed while writing `name` would leave in `folder`."""
    partial = folder / f".{name}.partial-{pid}-0123abcd"
    partial.mkdir()
    (partial / "half_written.bin").write_bytes(b"x")
    tmp = folder / f".{name}.tmp-{pid}-89abcdef"
    tmp.write_bytes(b"x")
    return [partial, tmp]


@pytest.mark.parametrize("write", ["atomic_directory", "atomic_write_bytes"])
def test_the_next_write_removes_the_temporaries_of_dead_processes_only(
    tmp_path: Path, write: str
) -> None:
    dead = leftovers(tmp_path, "out", dead_pid())
    live = leftovers(tmp_path, "out", os.getpid())  # e.g. a concurrent write of this process
    other = leftovers(tmp_path, "other", dead_pid())  # another output's: not ours to clean
    final = tmp_path / "out"
    if write == "atomic_directory":
        with atomic_directory(final) as tmp:
            (tmp / "new.txt").write_text("new")
    else:
        atomic_write_bytes(final, b"new")
    assert not any(p.exists() for p in dead)
    assert listing(tmp_path) == sorted(["out", *(p.name for p in live + other)])


def test_a_previous_output_moved_aside_by_a_killed_swap_is_restored(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    old = tmp_path / f".cache.old-{dead_pid()}-0123abcd"  # killed between the two renames
    old.mkdir()
    (old / "old.txt").write_text("old")
    with pytest.raises(FileExistsError, match="cache"), atomic_directory(final):
        pytest.fail("the restored output exists: the body must not run")
    assert listing(tmp_path) == ["cache"]
    assert (final / "old.txt").read_text() == "old"


def test_a_stale_copy_of_a_replaced_output_is_deleted(tmp_path: Path) -> None:
    final = tmp_path / "cache"
    final.mkdir()
    (final / "new.txt").write_text("new")
    (tmp_path / f".cache.old-{dead_pid()}-0123abcd").mkdir()  # killed while deleting it
    with atomic_directory(final, overwrite=True) as tmp:
        (tmp / "newer.txt").write_text("newer")
    assert listing(tmp_path) == ["cache"]
    assert listing(final) == ["newer.txt"]
