"""The tree shows the architecture (ARCHITECTURE.md, issue 14): packages by concept, a small
core at the top of `ppad_opt/`, `refine/` on the core only, and no file over 400 lines."""

from __future__ import annotations

import subprocess
from pathlib import Path

from tests.import_scan import module_imports

REPO = Path(__file__).resolve().parents[1]
# the shared core: what `learned/` and `refine/` may build on, plus the CLI entry point
CORE = {"__init__", "types", "geometry", "boxes", "config", "kinematics", "atomic", "outputs",
        "stage_marker", "refine_status", "strict_yaml", "cli"}  # fmt: skip
MAX_LINES = 400


def test_ppad_opt_keeps_only_the_core_and_the_cli_at_its_top():
    top = {p.stem for p in (REPO / "ppad_opt").glob("*.py")}
    assert top <= CORE, sorted(top - CORE)
    packages = {p.name for p in (REPO / "ppad_opt").iterdir() if (p / "__init__.py").is_file()}
    assert {"plans", "evaluation", "jobs", "data", "metrics", "world"} <= packages


def test_learned_has_no_loose_module_besides_its_package_face():
    assert [p.name for p in (REPO / "learned").glob("*.py")] == ["__init__.py"]
    packages = {p.name for p in (REPO / "learned").iterdir() if (p / "__init__.py").is_file()}
    assert packages == {"perception", "heads", "planning", "models", "training", "bench"}


def test_refine_builds_on_the_core_only():
    for path in sorted((REPO / "refine").rglob("*.py")):
        for name in module_imports(path):
            parts = name.split(".")
            if parts[0] == "ppad_opt":
                assert len(parts) == 2 and parts[1] in CORE - {"cli"}, f"{path} imports {name}"


def test_no_python_file_is_over_400_lines():
    tracked = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    long = {f: n for f in tracked if (n := len((REPO / f).read_text().splitlines())) > MAX_LINES}
    assert not long, long
