"""A tiny document model for the report's summary, written as Markdown and as HTML.

The summary is a list of blocks (`Heading`, `Text`, `Table`, `Pre`, `Image`) rendered twice,
so the two files always say the same thing. Image paths are relative to the report folder.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Block", "Heading", "Image", "Pre", "Table", "Text", "to_html", "to_markdown"]


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Text:
    text: str


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Pre:
    text: str


@dataclass(frozen=True)
class Image:
    path: str
    caption: str


Block = Heading | Text | Table | Pre | Image


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: Sequence[Block]) -> str:
    """GitHub-flavoured Markdown of `blocks`."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"{'#' * b.level} {b.text}")
        elif isinstance(b, Text):
            out.append(b.text)
        elif isinstance(b, Table):
            out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
            out.append("|" + "---|" * len(b.header))
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows]
        elif isinstance(b, Pre):
            out.append(f"```\n{b.text.rstrip()}\n```")
        else:
            out.append(f"![{b.caption}]({b.path})\n\n*{b.caption}*")
        out.append("")
    return "\n".join(out)


_CSS = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
    "text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}"
    "pre{background:#f6f6f6;padding:1em;overflow-x:auto;font-size:12px}"
    "figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}"
)


def to_html(blocks: Sequence[Block], title: str) -> str:
    """A standalone HTML page of `blocks` (no external resources but the images)."""
    out = [
        "<!DOCTYPE html>",
        f'<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>',
        f"<style>{_CSS}</style></head><body>",
    ]
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
        elif isinstance(b, Text):
            out.append(f"<p>{html.escape(b.text)}</p>")
        elif isinstance(b, Table):
            out.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in b.header))
            for row in b.rows:
                out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>")
            out.append("</table>")
        elif isinstance(b, Pre):
            out.append(f"<pre>{html.escape(b.text.rstrip())}</pre>")
        else:
            src, cap = html.escape(b.path, quote=True), html.escape(b.caption)
            out.append(f'<figure><img src="{src}" alt="{cap}"><figcaption>{cap}</figcaption>'
                       "</figure>")  # fmt: skip
    out.append("</body></html>")
    return "\n".join(out) + "\n"
