"""Issue 13, cases 12 and 26: Ctrl-C is one line and exit status 130 with no partial output;
the temporaries of a killed (SIGKILL) run are cleaned by the next one.

The real-signal tests start `ppad` in a child process that is held mid-write (a hook makes
the world exporter or the converter wait inside its temporary folder), signal it, and look at
what it printed and left on disk.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ppad_opt
from ppad_opt.cli import main

# Runs `ppad ARGV` in a child with SIGINT as in a terminal, `module.function` replaced by a
# wait, so a signal finds the command inside its temporary output folder.
HELD = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
import {module} as m
m.{function} = lambda *args, **kwargs: time.sleep(300)
from ppad_opt.cli import main
sys.exit(main(sys.argv[1:]))
"""
HOLDS = {
    "world": ("ppad_opt.world.exporter", "write_can_bus"),
    "convert": ("ppad_opt.data.converter", "convert_scene"),
}
REPO = Path(ppad_opt.__file__).resolve().parents[1]  # the checkout under test, for the child


def argv_of(command: str, tiny_world: Path, out: Path) -> list[str]:
    if command == "world":
        return ["world", "--out", str(out), "--preset", "tiny", "num_train_scenes=0"]
    return ["convert", "--dataroot", str(tiny_world), "--version", "v1.0-mini", "--out", str(out)]


def start_held(command: str, argv: list[str], cwd: Path) -> subprocess.Popen[bytes]:
    module, function = HOLDS[command]
    script = HELD.format(module=module, function=function)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-c", script, *argv], cwd=cwd, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip


def wait_for_partial(proc: subprocess.Popen[bytes], out: Path, timeout_s: float = 120) -> Path:
    """The child's `.NAME.partial-PID-*` folder, once it exists (it is writing the output)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = list(out.parent.glob(f".{out.name}.partial-{proc.pid}-*"))
        if found:
            return found[0]
        if proc.poll() is not None:
            pytest.fail(f"ppad ended ({proc.returncode}) before writing: {proc.communicate()}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"no partial folder of {out} after {timeout_s} s")


def message_lines(stderr: bytes) -> list[str]:
    """stderr without progress bars (tqdm redraws each with a leading carriage return)."""
    lines = stderr.decode().split("\n")
    return [line for line in lines if line.strip() and not line.startswith("\r")]


@pytest.mark.parametrize("command", ["world", "convert"])
def test_ctrl_c_is_one_line_status_130_and_no_output(tiny_world, tmp_path, command: str):
    out = tmp_path / "out"
    proc = start_held(command, argv_of(command, tiny_world, out), tmp_path)
    wait_for_partial(proc, out)
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 130, err
    assert message_lines(err) == [f"ppad {command}: interrupted"]
    assert list(tmp_path.iterdir()) == []  # no output, no temporary folder


def test_a_killed_conversion_leaves_nothing_after_the_next_run(tiny_world, tmp_path, capsys):
    cache = tmp_path / "cache"
    proc = start_held("convert", argv_of("convert", tiny_world, cache), tmp_path)
    partial = wait_for_partial(proc, cache)
    proc.kill()  # SIGKILL: no cleanup
    proc.wait(timeout=60)
    assert partial.is_dir()
    assert main(argv_of("convert", tiny_world, cache)) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]


@pytest.mark.parametrize(
    ("command", "module", "function"),
    [
        ("world", "ppad_opt.world.generate", "generate_world"),
        ("convert", "ppad_opt.data.converter", "convert"),
        ("demo", "ppad_opt.jobs.demo", "run_demo"),
        ("train", "learned.training.train", "run_train"),
        ("plan", "ppad_opt.jobs.plan", "plan"),
    ],
)
def test_ctrl_c_in_any_command_is_caught(
    tiny_world, tmp_path, monkeypatch, capsys, caplog, command: str, module: str, function: str
):
    import importlib

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib.import_module(module), function, interrupted)
    argv = {
        "world": ["world", "--out", str(tmp_path / "w"), "--preset", "tiny"],
        "convert": argv_of("convert", tiny_world, tmp_path / "c"),
        "demo": ["demo", "--out", str(tmp_path / "d")],
        "train": ["train", "--config", "configs/train/ego_mlp_tiny.yaml"],
        "plan": ["plan", "--data", str(tmp_path), "--planner", "gt", "--out", str(tmp_path / "p")],
    }[command]
    if command == "plan":
        import ppad_opt.data.cache

        monkeypatch.setattr(ppad_opt.data.cache, "open_cache", lambda path: None)
    try:
        code = main(argv)
    except KeyboardInterrupt:
        pytest.fail(f"ppad {command}: KeyboardInterrupt escaped main")
    assert code == 130
    err = capsys.readouterr().err
    if command == "train":  # logged by learned.training.train
        assert [r.getMessage() for r in caplog.records if r.levelname == "ERROR"] == ["interrupted"]
        assert err == ""
    else:
        assert err == f"ppad {command}: interrupted\n"
    assert list(tmp_path.iterdir()) == []


def test_the_interrupt_line_is_not_appended_to_an_open_progress_bar(monkeypatch, capsys):
    """A bar drawn when Ctrl-C arrives is closed first (its line ended), so the message is a
    line of its own (the real-signal test above catches the bar only when it was drawn)."""
    from tqdm import tqdm

    import ppad_opt.cli as cli

    def interrupted(argv):
        bar = tqdm(total=3, desc="convert", mininterval=0)
        bar.update(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_run", interrupted)
    assert main(["convert"]) == 130
    err = capsys.readouterr().err
    assert "convert:" in err  # the bar was drawn
    assert err.split("\n")[-2:] == ["ppad convert: interrupted", ""]
