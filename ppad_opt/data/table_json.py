"""Reading a nuScenes table file (`<dataroot>/<version>/<table>.json`), errors naming the file.

A table is a JSON list of objects. The devkit's `json.load` reports a truncated or empty file as
a bare `JSONDecodeError` that names no file (issue 13 case 22); here each failure names the
file, and where it applies the line and column: `.../sample.json: empty file`,
`.../sample.json: truncated JSON at line 1 col 40 (...)`, `... is not a JSON list of objects`.

`check_table_file` is the cheap pre-check (size, first and last bytes) that `check_dataroot`
runs on every table; only a file that fails it is parsed there, to say where. `read_table`
parses and checks the whole file; the devkit loads its tables through it (`dataroot.py`).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

__all__ = ["TableError", "check_table_file", "read_table"]

_EDGE_BYTES = 4096
_JSON_WHITESPACE = b" \t\n\r"
_CUT_NUMBER = re.compile(r"[-+.eE0-9]+")  # what is left of a number cut after its first digits
_JSON_TYPES = {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}


class TableError(ValueError):
    """A table file that is empty, not JSON, or not a JSON list of objects (path in message)."""


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, int | float) and not isinstance(value, bool):
        return "a number"
    return _JSON_TYPES.get(type(value), type(value).__name__)


def _ends_the_text(exc: json.JSONDecodeError, rest: str) -> bool:
    """Whether the parse error is the text ending early: at the end, in an open string, or in
    a cut literal or number (`rest`: the text from the error to the end)."""
    if not rest or exc.msg.startswith("Unterminated string"):
        return True
    return any(word.startswith(rest) for word in ("true", "false", "null")) or bool(
        _CUT_NUMBER.fullmatch(rest)
    )


def read_table(path: Path) -> list[dict[str, Any]]:
    """The records of the table file `path`; TableError naming the file and what is wrong."""
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TableError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})") from exc
    if not text.strip(" \t\n\r"):
        raise TableError(f"{path}: empty file")
    try:
        table = json.loads(text)
    except json.JSONDecodeError as exc:
        end = len(text.rstrip(" \t\n\r"))
        if _ends_the_text(exc, text[exc.pos : end]):
            line = text.count("\n", 0, end - 1) + 1
            col = end - 1 - text.rfind("\n", 0, end - 1)
            raise TableError(
                f"{path}: truncated JSON at line {line} col {col}, where the file ends ({exc.msg})"
            ) from exc
        at = f"line {exc.lineno} col {exc.colno}"
        raise TableError(f"{path}: invalid JSON at {at}: {exc.msg}") from exc
    if not isinstance(table, list):
        raise TableError(f"{path}: not a JSON list of objects, but {_json_type(table)}")
    for i, record in enumerate(table):
        if not isinstance(record, dict):
            raise TableError(
                f"{path}: not a JSON list of objects, item {i} is {_json_type(record)}"
            )
    return table


def check_table_file(path: Path) -> None:
    """Cheap check that `path` can be a table: non-empty, starts with `[` and ends with `]`.

    Reads at most the first and last 4 KiB of a good file; a file that fails is parsed by
    `read_table`, whose TableError says where it breaks. Raises FileNotFoundError if absent.
    """
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(_EDGE_BYTES).lstrip(_JSON_WHITESPACE)
        f.seek(max(0, size - _EDGE_BYTES))
        tail = f.read().rstrip(_JSON_WHITESPACE)
    if head[:1] != b"[" or tail[-1:] != b"]":
        read_table(path)  # raises naming the line and column, unless only padding fooled us
