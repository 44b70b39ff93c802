"""Writes that never leave half-written files or directories behind.

A file is written to a uniquely named temporary sibling (``.{name}.tmp-{pid}-{random}``),
flushed and fsynced, then moved into place with ``os.replace``; readers see either the old or
the new content, never a mix. A directory is assembled in ``.{name}.partial-{pid}-{random}``
and renamed into place when the ``with`` block ends without an exception. Temporary siblings are
removed on any exception (including KeyboardInterrupt). Parent directories are created.

A process killed outright (SIGKILL, power loss) cannot clean up, so every write first removes
the temporaries (``.partial-`` / ``.tmp-`` / ``.old-``) of the same name whose process is gone
(`clean_stale_siblings`); a live process's temporaries are never touched.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import secrets
import shutil
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "atomic_directory",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "clean_stale_siblings",
    "csv_text",
]

_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?P<kind>partial|tmp|old)-(?P<pid>\d+)-[0-9a-f]{8}")


def _sibling(path: Path, kind: str) -> Path:
    return path.with_name(f".{path.name}.{kind}-{os.getpid()}-{secrets.token_hex(4)}")


def _process_alive(pid: int) -> bool:
    """Whether `pid` is a running process of this machine (True when that cannot be told)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: it exists, under another user
        return True
    return True


def _remove(path: Path) -> None:
    """Delete a file, link or directory tree (trees best effort: they are leftovers)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def clean_stale_siblings(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries that dead processes left next to ``path``; returns them.

    A ``.{name}.partial-`` folder or ``.{name}.tmp-`` file is an unfinished write: deleted. A
    ``.{name}.old-`` folder is the previous output moved aside for a swap; when ``path`` itself
    is missing (killed between the two renames) the newest one is renamed back to ``path``, so
    nothing already written is lost, else deleted. Temporaries of live processes stay.
    """
    final = Path(path)
    stale: dict[str, list[Path]] = {"partial": [], "tmp": [], "old": []}
    try:
        with os.scandir(final.parent) as it:
            entries = list(it)
    except OSError:  # no parent folder yet: nothing to clean
        return []
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if match and match["name"] == final.name and not _process_alive(int(match["pid"])):
            stale[match["kind"]].append(Path(entry.path))
    olds = sorted(stale["old"], key=lambda p: p.lstat().st_mtime)
    if olds and not (final.exists() or final.is_symlink()):
        os.rename(olds.pop(), final)
    removed = [*stale["partial"], *stale["tmp"], *olds]
    for p in removed:
        _remove(p)
    return removed


def _fsync_directory(directory: Path) -> None:
    """Persist a rename in ``directory`` (best effort: not every platform can open a dir)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Atomically replace (or create) the file ``path`` with ``data``; returns the path."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_siblings(final)
    tmp = _sibling(final, "tmp")
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(final.parent)
    return final


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Atomically replace (or create) the file ``path`` with ``text``; returns the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = None) -> Path:
    """Atomically write ``obj`` as JSON plus a trailing newline; returns the path.

    The object is serialised before anything touches the disk, so an unserialisable object
    raises TypeError and leaves ``path`` as it was.
    """
    return atomic_write_text(path, json.dumps(obj, indent=indent) + "\n")


@contextlib.contextmanager
def atomic_directory(final: str | os.PathLike[str], overwrite: bool = False) -> Iterator[Path]:
    """Build a directory under a temporary name and move it to ``final`` on success.

    Yields a fresh, empty sibling directory ``.{name}.partial-{pid}-{random}`` to fill. On normal
    exit it is renamed to ``final``. If ``final`` already exists, FileExistsError is raised
    (checked on entry, so no work is wasted, and again on exit) unless ``overwrite`` is set, in
    which case the old ``final`` is moved aside, the new directory renamed in, and the old one
    deleted. On an exception the temporary directory is deleted and ``final`` is untouched.
    Temporaries of dead processes next to ``final`` are cleaned first (`clean_stale_siblings`).
    """
    target = Path(final)
    clean_stale_siblings(target)
    if not overwrite and (target.exists() or target.is_symlink()):
        raise FileExistsError(f"{target} already exists (pass overwrite=True to replace it)")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _sibling(target, "partial")
    try:
        tmp.mkdir()
        yield tmp
        if target.exists() or target.is_symlink():
            if not overwrite:
                raise FileExistsError(
                    f"{target} already exists (pass overwrite=True to replace it)"
                )
            old = _sibling(target, "old")
            os.rename(target, old)
            try:
                os.rename(tmp, target)
            except BaseException:
                os.rename(old, target)
                raise
            _remove(old)
        else:
            os.rename(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_directory(target.parent)


def csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """The CSV text of dict rows (columns: the first row's keys, "\n" line ends), "" when
    there are none: what every CSV output of the project writes (`atomic_write_text`)."""
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buf.getvalue()
