"""The sha256 stored beside every checkpoint, so that a corrupted file is named, never used.

`step_XXXXXXXX.pt` has a sibling `step_XXXXXXXX.pt.sha256` in `sha256sum` format
(`<64 hex digits>  step_XXXXXXXX.pt`, so `sha256sum -c` checks it too). A flipped byte in the
tensor data still unpickles (into wrong or NaN weights); only the checksum catches it. The
sidecar is written atomically right after the checkpoint and checked against the file on disk
before anything relies on the checkpoint (`latest`, pruning, resume, planning, export).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from ppad_opt.atomic import atomic_write_text

__all__ = [
    "SUFFIX",
    "checksum_path",
    "checksum_problem",
    "file_sha256",
    "recorded_sha256",
    "write_checksum",
]

SUFFIX = ".sha256"


def checksum_path(file: Path) -> Path:
    """The sidecar of `file`: the same name with `.sha256` appended."""
    return file.with_name(file.name + SUFFIX)


def file_sha256(file: Path) -> str:
    """The 64 hex digits of the sha256 of `file` (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(file, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_checksum(file: Path, data: bytes) -> str:
    """Write the sidecar of `file`, whose content is `data`; returns the hex digest."""
    digest = hashlib.sha256(data).hexdigest()
    atomic_write_text(checksum_path(file), f"{digest}  {file.name}\n")
    return digest


def recorded_sha256(file: Path) -> str | None:
    """The digest the sidecar of `file` records; None without a sidecar, ValueError if it is
    not one line `<64 hex digits>  <name>`."""
    side = checksum_path(file)
    if not side.is_file():
        return None
    text = side.read_text(encoding="utf-8", errors="replace").strip()
    digest = text.split(maxsplit=1)[0].lower() if text else ""
    if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
        raise ValueError(f"{side} holds no sha256 (expected '<64 hex digits>  {file.name}')")
    return digest


def checksum_problem(file: Path) -> str | None:
    """Why `file` fails its checksum (mismatch, or an unreadable sidecar), or None when it
    matches. A file without a sidecar gives None too: see `recorded_sha256`."""
    try:
        expected = recorded_sha256(file)
    except ValueError as exc:
        return str(exc)
    if expected is None:
        return None
    actual = file_sha256(file)
    if actual != expected:
        return (
            f"its sha256 {actual[:16]}... differs from {expected[:16]}... recorded in "
            f"{checksum_path(file).name}: the file is corrupted"
        )
    return None
