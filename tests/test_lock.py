"""`tools/check_lock.py`: the lock parser, the environment/lock comparison and the shipped lock."""

import re
from pathlib import Path

import pytest
import tomllib
from packaging.requirements import Requirement

from tools.check_lock import (
    ROOT,
    differences,
    main,
    project_requirements,
    read_lock,
    write_lock,
)

LOCK = ROOT / "requirements" / "lock.txt"


def test_a_matching_environment_has_no_differences():
    pins = {"numpy": "1.26.4", "osqp": "1.1.3"}
    assert differences(pins, dict(pins), [Requirement("numpy>=1.24,<2")]) == []


def test_every_kind_of_drift_is_named():
    pins = {"numpy": "1.26.4", "osqp": "1.1.3", "ruff": "0.17.8"}
    have = {"numpy": "1.26.4", "osqp": "1.2.0", "mypy": "2.5.0"}
    reqs = [Requirement("numpy>=2"), Requirement("tqdm>=4.60")]
    assert differences(pins, have, reqs) == [
        "mypy: 2.5.0 installed, not in the lock",
        "osqp: locked at 1.1.3, 1.2.0 installed",
        "ruff: locked at 0.17.8, not installed",
        "numpy: pyproject.toml asks for numpy>=2, the lock has 1.26.4",
        "tqdm: pyproject.toml asks for tqdm>=4.60, the lock has no pin",
    ]


def test_names_are_compared_normalised(tmp_path: Path):
    lock = tmp_path / "lock.txt"
    lock.write_text("# comment\nPyYAML==6.0.5\ntypes_PyYAML==6.0.12  # trailing\n\n")
    pins = read_lock(lock)
    assert pins == {"pyyaml": "6.0.5", "types-pyyaml": "6.0.12"}
    assert differences(pins, {"pyyaml": "6.0.5", "types-pyyaml": "6.0.12"}, []) == []


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("numpy>=1.24\n", "lock.txt:1: expected `name==version`"),
        ("numpy==1.26.4\nosqp\n", "lock.txt:2: expected `name==version`"),
        ("numpy==1.26.4\nNumPy==1.26.4\n", "lock.txt:2: numpy is pinned twice"),
    ],
)
def test_a_malformed_lock_is_refused_with_its_line(tmp_path: Path, text: str, message: str):
    lock = tmp_path / "lock.txt"
    lock.write_text(text)
    with pytest.raises(SystemExit, match=message):
        read_lock(lock)


def test_a_missing_lock_says_how_to_make_one(tmp_path: Path):
    with pytest.raises(SystemExit, match=re.escape("no lock file (run `make lock`)")):
        read_lock(tmp_path / "lock.txt")


def test_write_then_read_is_the_identity(tmp_path: Path):
    have = {"b-pkg": "2.0", "a-pkg": "1.0+cpu"}
    lock = tmp_path / "requirements" / "lock.txt"
    write_lock(lock, have)
    assert read_lock(lock) == have
    lines = [line for line in lock.read_text().splitlines() if not line.startswith("#")]
    assert lines == ["a-pkg==1.0+cpu", "b-pkg==2.0"]  # sorted, so a diff shows what changed
    assert [p.name for p in lock.parent.iterdir()] == ["lock.txt"]  # no temporary left behind


def test_the_shipped_lock_pins_every_range_of_pyproject_and_the_cpu_torch():
    pins = read_lock(LOCK)
    reqs = project_requirements(ROOT / "pyproject.toml")
    assert {r.name for r in reqs} >= {"torch", "osqp", "casadi", "python-fcl", "mypy", "ruff"}
    assert differences(pins, pins, reqs) == []
    assert pins["torch"] == "2.13.0+cpu"
    assert {"pip", "setuptools", "wheel"} <= pins.keys()  # the install tools are locked too


def test_the_check_fails_on_an_environment_that_is_not_the_lock(tmp_path: Path, capsys):
    lock = tmp_path / "lock.txt"
    lock.write_text(LOCK.read_text() + "not-a-real-package-xyz==1.0\n")
    assert main([str(lock)]) == 1
    err = capsys.readouterr().err
    assert "not-a-real-package-xyz: locked at 1.0, not installed" in err
    assert "make clean install" in err


def test_the_license_is_an_spdx_string():
    """A TOML-table license is deprecated by setuptools (builds break after 2027-02-18)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "Apache-2.0"
    build = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]
    assert "setuptools>=77" in build["requires"]  # the first release that reads SPDX strings
