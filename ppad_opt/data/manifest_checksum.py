"""The cache manifest's checksum of itself: one sha256 per field, so an edit is named.

`manifest.json` describes the cache (counts, scenes, conversion config, the sha256 of every
data file), and plans files quote its counts. Its data files are checksummed; this covers the
manifest too (issue 13 case 10: `counts.samples` edited from 160 to 150 was accepted). The
converter stores `manifest_sha256`: {dotted field path: sha256 of the field's canonical JSON}.
Nested objects are split into their fields (`counts.samples`, `convert_config.future_steps`);
lists and the `sha256` table (itself checksums) count as one field each.

`dataroot` is left out on purpose: it only says where the images live, it is not part of the
converted content (nor of the plans' fingerprint), and editing it is how a cache follows a
moved dataroot.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

__all__ = ["MANIFEST_SHA256", "UNCHECKED_FIELDS", "changed_fields", "field_digests"]

MANIFEST_SHA256 = "manifest_sha256"
UNCHECKED_FIELDS: frozenset[str] = frozenset({"dataroot", MANIFEST_SHA256})
_WHOLE = frozenset({"sha256"})  # dict fields hashed as one value


def _canonical_sha256(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _leaves(value: Any, path: str) -> dict[str, Any]:
    if isinstance(value, dict) and value and path not in _WHOLE:
        out: dict[str, Any] = {}
        for key in sorted(value):
            out.update(_leaves(value[key], f"{path}.{key}"))
        return out
    return {path: value}


def field_digests(manifest: dict[str, Any]) -> dict[str, str]:
    """{dotted field path: sha256 hex} of every checked field of `manifest`."""
    out: dict[str, str] = {}
    for key in sorted(manifest):
        if key not in UNCHECKED_FIELDS:
            for path, value in _leaves(manifest[key], key).items():
                out[path] = _canonical_sha256(value)
    return out


def changed_fields(manifest: dict[str, Any]) -> list[str]:
    """Fields that differ from the stored `manifest_sha256`, each with what happened to it.

    Raises ValueError when `manifest_sha256` is absent or not a table of hex strings.
    """
    stored = manifest.get(MANIFEST_SHA256)
    if not isinstance(stored, dict) or not all(isinstance(v, str) for v in stored.values()):
        raise ValueError(f"{MANIFEST_SHA256!r} is missing or not an object of sha256 strings")
    now = field_digests(manifest)
    out = []
    for path in sorted(stored.keys() | now.keys()):
        if path not in now:
            out.append(f"{path} (removed)")
        elif path not in stored:
            out.append(f"{path} (added)")
        elif stored[path] != now[path]:
            out.append(f"{path} (changed)")
    return out
