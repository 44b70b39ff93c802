"""What every `ppad` command checks before it starts: flag values, inputs, outputs.

Outputs follow the rule of `ppad_opt.outputs.check_output` (an existing output needs
`--overwrite`, an input is never an output), after the temporaries of killed runs next to the
output are cleaned (`atomic.clean_stale_siblings`). Inputs that must be files are named by
their flag when they are missing or folders. `int_at_least` is an argparse type, so a bad
number is a usage error naming its flag (`argument --seed: expected an integer >= 0`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Literal

from ppad_opt.atomic import clean_stale_siblings
from ppad_opt.outputs import check_output

__all__ = [
    "OVERWRITE_HELP",
    "error_message",
    "input_file",
    "int_at_least",
    "naming_plans",
    "output",
    "refine_csv",
]

PathArg = str | os.PathLike[str] | None

OVERWRITE_HELP = "replace an existing output (never one of the inputs)"


def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse `type` accepting integers >= `low` (argparse names the flag on error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer >= {low}, got {text!r}"
            ) from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    return parse


def output(
    path: str | os.PathLike[str],
    overwrite: bool,
    *,
    inputs: Mapping[str, PathArg] | None = None,
    kind: Literal["file", "dir"] = "file",
    flag: str = "--out",
) -> Path:
    """`path` if the command may write it (`check_output`), else OutputError naming `flag`."""
    clean_stale_siblings(path)
    return check_output(path, overwrite=overwrite, inputs=inputs, kind=kind, flag=flag)


def input_file(path: str | os.PathLike[str], flag: str, what: str) -> Path:
    """`path` as a Path if it is an existing file; FileNotFoundError / IsADirectoryError naming
    `flag` and `what` it should be (e.g. "a plans file (JSON Lines)") otherwise."""
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"{flag} {p} is a folder; expected {what}")
    if not p.is_file():
        raise FileNotFoundError(f"{flag} {p} does not exist; expected {what}")
    return p


def refine_csv(plans: Path) -> Path:
    """The per-sample refine report that `ppad refine` / `ppad plan --refine` write next to
    a plans file (and `ppad eval` reads): `<plans>.refine.csv`."""
    return plans.with_suffix(".refine.csv")


@contextlib.contextmanager
def naming_plans(path: Path, flag: str = "--plans") -> Iterator[None]:
    """Re-raise a PlansError from the block with `flag path` in front, so a command given
    several plans files says which one is bad."""
    from ppad_opt.plans.format import PlansError

    try:
        yield
    except PlansError as exc:
        text = str(exc)
        if not text.startswith(str(path)):
            text = f"{flag} {path}: {text}"
        raise PlansError(text, exc.problems) from exc


def error_message(exc: BaseException) -> str:
    """One line for an error: OSErrors from the system as `path: reason`, others as is."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc)
