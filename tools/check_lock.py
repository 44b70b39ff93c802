"""Compare the installed environment with `requirements/lock.txt`, or write the lock from it.

`python tools/check_lock.py LOCK` exits 1, naming each package, when the environment and the lock
differ (a package missing, an extra one, another version) or when a range of `pyproject.toml`
is not met by the lock. `--write LOCK` freezes the running environment into LOCK (atomically),
which is what `make lock` does in a fresh venv. The project itself (installed editable) is left
out of both.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
import tempfile
from importlib import metadata
from pathlib import Path

import tomllib
from packaging.requirements import Requirement

PROJECT = "ppad-opt"
ROOT = Path(__file__).resolve().parent.parent
HEADER = """\
# The whole resolved environment (runtime + dev), exact versions, pip constraints format.
# Installed with `pip install -c requirements/lock.txt ...` (see the Makefile); checked by
# `make check-lock`. Regenerate on purpose with `make lock` after changing pyproject.toml.
"""
_LINE = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)$")


def canonical(name: str) -> str:
    """PEP 503 normalised distribution name (`Foo_bar.baz` -> `foo-bar-baz`)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def installed() -> dict[str, str]:
    """Every distribution in this interpreter's environment but the project: name -> version."""
    out: dict[str, str] = {}
    for dist in metadata.distributions():
        name = canonical(dist.metadata["Name"])
        if name != PROJECT:
            out[name] = dist.version
    return out


def read_lock(path: Path) -> dict[str, str]:
    """Parse LOCK (`name==version` lines, `#` comments); a malformed line is an error."""
    if not path.is_file():
        raise SystemExit(f"{path}: no lock file (run `make lock`)")
    pins: dict[str, str] = {}
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = _LINE.match(line)
        if match is None:
            raise SystemExit(f"{path}:{number}: expected `name==version`, got {raw!r}")
        name = canonical(match.group(1))
        if name in pins:
            raise SystemExit(f"{path}:{number}: {name} is pinned twice")
        pins[name] = match.group(2)
    return pins


def locked_python(path: Path) -> str | None:
    """The Python version LOCK was made with (its `# made with Python X.Y.Z` line), if any."""
    match = re.search(r"^# made with Python (\S+)", path.read_text(), flags=re.MULTILINE)
    return match.group(1) if match else None


def project_requirements(pyproject: Path) -> list[Requirement]:
    """The runtime dependencies and every optional group of `pyproject.toml`."""
    project = tomllib.loads(pyproject.read_text())["project"]
    groups = [project.get("dependencies", [])]
    groups += list(project.get("optional-dependencies", {}).values())
    return [Requirement(text) for group in groups for text in group]


def differences(pins: dict[str, str], have: dict[str, str], reqs: list[Requirement]) -> list[str]:
    """One line per way the environment or pyproject's ranges disagree with the lock."""
    problems = []
    for name in sorted(pins.keys() | have.keys()):
        want, got = pins.get(name), have.get(name)
        if got is None:
            problems.append(f"{name}: locked at {want}, not installed")
        elif want is None:
            problems.append(f"{name}: {got} installed, not in the lock")
        elif want != got:
            problems.append(f"{name}: locked at {want}, {got} installed")
    for req in reqs:
        name = canonical(req.name)
        if name not in pins:
            problems.append(f"{name}: pyproject.toml asks for {req}, the lock has no pin")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{name}: pyproject.toml asks for {req}, the lock has {pins[name]}")
    return problems


def write_lock(path: Path, have: dict[str, str]) -> None:
    """Write `name==version` lines, sorted, atomically (a temporary file renamed over LOCK)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    made_with = f"# made with Python {platform.python_version()} on {platform.system()} "
    made_with += f"{platform.machine()}\n"
    body = HEADER + made_with + "".join(f"{name}=={have[name]}\n" for name in sorted(have))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(body)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("lock", type=Path, help="the lock file, e.g. requirements/lock.txt")
    parser.add_argument("--write", action="store_true", help="freeze this environment into it")
    parser.add_argument("--pyproject", type=Path, default=ROOT / "pyproject.toml")
    args = parser.parse_args(argv)
    have = installed()
    if args.write:
        write_lock(args.lock, have)
        print(f"{args.lock}: {len(have)} packages locked")
    pins = read_lock(args.lock)
    python = locked_python(args.lock)
    minor = ".".join(platform.python_version_tuple()[:2])
    if python is not None and not python.startswith(f"{minor}."):
        print(
            f"{args.lock} was made with Python {python}, this is {platform.python_version()}:"
            " versions may differ (`PYTHON=python3.11 make clean install`)",
            file=sys.stderr,
        )
    problems = differences(pins, have, project_requirements(args.pyproject))
    if problems:
        print(f"the environment ({sys.prefix}) differs from {args.lock}:", file=sys.stderr)
        for line in problems:
            print(f"  {line}", file=sys.stderr)
        print(
            "  fix: `make clean install` to reinstall from the lock, or `make lock` after "
            "changing pyproject.toml (commit both)",
            file=sys.stderr,
        )
        return 1
    print(f"{args.lock}: {len(pins)} packages, the environment matches")
    return 0


if __name__ == "__main__":
    sys.exit(main())
