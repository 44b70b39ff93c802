"""The output rule every command follows: an output path that exists is refused unless
`--overwrite` is given, and no command writes over one of its own inputs, even with it.

`check_output` runs before any work starts (nothing is computed only to be refused at the end);
the write itself stays atomic (`ppad_opt.atomic`), so a refused or interrupted run leaves the
existing output as it was.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

__all__ = ["OutputError", "check_output"]


class OutputError(FileExistsError):
    """An output path that may not be written (exists, is an input, or has the wrong kind)."""


def _same(a: Path, b: Path) -> bool:
    """Whether two paths name the same file or folder (links and relative paths resolved)."""
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(
    out: str | os.PathLike[str],
    *,
    overwrite: bool,
    inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
    kind: Literal["file", "dir"] = "file",
    flag: str = "--out",
) -> Path:
    """Return `out` as a Path if the command may write it; raise OutputError naming `flag` if not.

    `inputs` maps each input's flag (`--plans`) to its path; `out` may be none of them, and a
    `kind="dir"` output may not hold one (replacing the folder would delete it), whatever
    `overwrite` says. A `kind="file"` output that is an existing folder (or the reverse) is
    refused too.
    """
    path = Path(out)
    for name, value in (inputs or {}).items():
        if value is None:
            continue
        src = Path(value)
        if _same(path, src) or path.resolve() == src.resolve():
            raise OutputError(f"{flag} {path} is also the input {name}: write to another path")
        if kind == "dir" and src.resolve().is_relative_to(path.resolve()):
            raise OutputError(
                f"{flag} {path} holds the input {name} ({src}): choose another folder"
            )
    if path.is_dir() and kind == "file":
        raise OutputError(f"{flag} {path} is a folder; expected the path of a file to write")
    if path.exists() and not path.is_dir() and kind == "dir":
        raise OutputError(f"{flag} {path} is a file; expected a folder to write")
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise OutputError(f"{flag} {path} already exists: pass --overwrite to replace it")
    return path
