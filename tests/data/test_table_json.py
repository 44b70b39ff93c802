"""`table_json`: a table file's error names the file and, for bad JSON, the line and column."""

from __future__ import annotations

from pathlib import Path

import pytest

from ppad_opt.data.table_json import TableError, check_table_file, read_table

GOOD = '[{"token": "a", "size": [1.5, 2]}, {"token": "b", "ok": true}]'


# (text, error, whether the cheap check already sees it: only if the text does not both start
# with `[` and end with `]`; the others are found when the devkit loads the table).
BAD_TABLES = [
    ("", "empty file", True),
    (" \n\t\n", "empty file", True),
    ('[{"token": "a"', "truncated JSON at line 1 col 14, where the file ends", True),
    ('[{"token": "a', "truncated JSON at line 1 col 13, where the file ends", True),
    ('[{"ok": tr', "truncated JSON at line 1 col 10, where the file ends", True),
    ('[{"x": -1.', "truncated JSON at line 1 col 10, where the file ends", True),
    ('[\n {"token": "a"},\n', "truncated JSON at line 2 col 16, where the file ends", True),
    ('{"token": "a"}', "not a JSON list of objects, but an object", True),
    ('[{"token": "a"},]', "invalid JSON at line 1 col 17: Expecting value", False),
    ('[{"token": x}]', "invalid JSON at line 1 col 12: Expecting value", False),
    ('[{"token": "a"}] []', "invalid JSON at line 1 col 18: Extra data", False),
    ('[{"token": "a"}, null]', "not a JSON list of objects, item 1 is null", False),
    ('[{"token": "a"}, "b"]', "not a JSON list of objects, item 1 is a string", False),
]


@pytest.mark.parametrize(("text", "error", "cheap"), BAD_TABLES)
def test_bad_table_is_named_with_what_is_wrong(
    tmp_path: Path, text: str, error: str, cheap: bool
) -> None:
    path = tmp_path / "sample.json"
    path.write_text(text)
    with pytest.raises(TableError, match=rf"^{path}: {error}"):
        read_table(path)
    if cheap:
        with pytest.raises(TableError, match=rf"^{path}: {error}"):
            check_table_file(path)
    else:
        check_table_file(path)


def test_good_tables_pass_both_checks(tmp_path: Path) -> None:
    path = tmp_path / "t.json"
    for text in (GOOD, "[]", " " * 5000 + GOOD + "\n" * 5000):  # padding beyond 4 KiB edges
        path.write_text(text)
        check_table_file(path)
        assert [r["token"] for r in read_table(path)] == ([] if text == "[]" else ["a", "b"])


def test_check_table_file_reads_only_the_edges(tmp_path: Path) -> None:
    """A file whose first and last bytes look like a list passes the cheap check; the full
    parse (`read_table`, at load) finds the break in the middle."""
    path = tmp_path / "t.json"
    path.write_text('[{"token": "a", "size": [1, 2]')
    check_table_file(path)
    with pytest.raises(TableError, match=r"truncated JSON at line 1 col 30"):
        read_table(path)
