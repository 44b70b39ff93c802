"""The manifest checks itself (issue 13 case 10): an edited field is refused by name.

The hand-built tiny cache has 4 scenes of 10 keyframes (tests/data/tiny_dataroot.py), so its
counts are known: 40 samples, 4 scenes.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from ppad_opt.data.cache import MANIFEST, SCHEMA_VERSION, CacheError, open_cache

MANIFEST_SHA256 = "manifest_sha256"  # the manifest's field of checksums (README "The cache")
Edit = Callable[[dict[str, Any]], None]


@pytest.fixture
def cache_copy(tiny_cache_path: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(tiny_cache_path, tmp_path / "cache"))


def _edit(cache: Path, edit: Edit, resign: bool = False) -> None:
    """Apply `edit` to the manifest; `resign`: also recompute manifest_sha256 (as a careless
    tool or a converter bug would), so that only the consistency checks can catch it."""
    path = cache / MANIFEST
    manifest = json.loads(path.read_text())
    edit(manifest)
    if resign:
        from ppad_opt.data.manifest_checksum import field_digests

        manifest[MANIFEST_SHA256] = field_digests(manifest)
    path.write_text(json.dumps(manifest, indent=1))


def _set(path: str, value: Any) -> Edit:
    def edit(m: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        for key in parents:
            m = m[key]
        m[last] = value

    return edit


def _delete(path: str) -> Edit:
    def edit(m: dict[str, Any]) -> None:
        parent, last = path.split(".")
        del m[parent][last]

    return edit


def _scene_samples(j: int, value: int) -> Edit:
    def edit(m: dict[str, Any]) -> None:
        m["scenes"][j]["samples"] = value

    return edit


def _file_sha(m: dict[str, Any]) -> None:
    first = sorted(m["sha256"])[0]
    m["sha256"][first] = "0" * 64


EDITS = {
    "counts.samples (changed)": _set("counts.samples", 30),
    "counts.agents (changed)": _set("counts.agents", 1),
    "counts.map_vectors (removed)": _delete("counts.map_vectors"),
    "convert_config.future_steps (changed)": _set("convert_config.future_steps", 5),
    "split (changed)": _set("split", "mini_val"),
    "version (changed)": _set("version", "v1.0-trainval"),
    "scenes (changed)": _scene_samples(1, 9),
    "sha256 (changed)": _file_sha,
    "note (added)": _set("note", "hand edited"),
}


@pytest.mark.parametrize("named", list(EDITS))
def test_an_edited_manifest_field_is_refused_by_name(cache_copy: Path, named: str) -> None:
    _edit(cache_copy, EDITS[named])
    with pytest.raises(CacheError) as info:
        open_cache(cache_copy, verify=False)
    message = str(info.value)
    assert f"{cache_copy / MANIFEST} was edited after conversion: {named} no longer" in message
    assert message.endswith("re-run `ppad convert`")


def test_counts_are_checked_against_the_index_even_when_resigned(cache_copy: Path) -> None:
    _edit(cache_copy, _set("counts.samples", 30), resign=True)
    with pytest.raises(
        CacheError, match=r"manifest.json: counts.samples is 30, but index.npz holds 40 samples"
    ):
        open_cache(cache_copy)


def test_scene_sample_numbers_are_checked_against_the_index(cache_copy: Path) -> None:
    def move_one(m: dict[str, Any]) -> None:  # totals still 40, scenes 0/1 hold 10 each
        m["scenes"][0]["samples"], m["scenes"][1]["samples"] = 11, 9

    _edit(cache_copy, move_one, resign=True)
    with pytest.raises(CacheError) as info:
        open_cache(cache_copy)
    message = str(info.value)
    assert "scenes[0].samples is 11 (index.npz holds 10)" in message
    assert "scenes[1].samples is 9 (index.npz holds 10)" in message
    assert "index.npz holds 40 samples of 4 scenes" in message


def test_counts_scenes_is_checked_against_the_scene_list(cache_copy: Path) -> None:
    _edit(cache_copy, _set("counts.scenes", 5), resign=True)
    with pytest.raises(CacheError, match=r"counts.scenes is 5, but index.npz holds 40 samples"):
        open_cache(cache_copy)


def test_a_manifest_without_its_checksum_is_refused(cache_copy: Path) -> None:
    _edit(cache_copy, lambda m: m.pop(MANIFEST_SHA256))
    with pytest.raises(CacheError, match=rf"manifest.json lacks '{MANIFEST_SHA256}'"):
        open_cache(cache_copy)


def test_a_schema_1_cache_is_refused_saying_what_changed(cache_copy: Path) -> None:
    def as_schema_1(m: dict[str, Any]) -> None:  # what the converter wrote before
        m["schema_version"] = 1
        del m[MANIFEST_SHA256]

    _edit(cache_copy, as_schema_1)
    with pytest.raises(CacheError) as info:
        open_cache(cache_copy)
    assert str(info.value).endswith(
        f"has cache schema version 1, this ppad-opt reads {SCHEMA_VERSION} (version 2 adds "
        "manifest_sha256, a checksum of the manifest itself); re-run `ppad convert`"
    )


def test_the_checksum_covers_content_not_formatting(cache_copy: Path) -> None:
    path = cache_copy / MANIFEST
    manifest = json.loads(path.read_text())
    reordered = dict(reversed(list(manifest.items())))
    path.write_text(json.dumps(reordered, separators=(",", ":")))
    assert len(open_cache(cache_copy)) == 40


def test_a_moved_dataroot_may_be_set_in_the_manifest(cache_copy: Path, tmp_path: Path) -> None:
    moved = tmp_path / "moved_dataroot"
    _edit(cache_copy, _set("dataroot", str(moved)))
    cache = open_cache(cache_copy)
    assert cache.manifest["dataroot"] == str(moved) and len(cache) == 40


def test_the_converter_signs_every_field_but_dataroot(tiny_cache_path: Path) -> None:
    from ppad_opt.data.manifest_checksum import field_digests

    manifest = json.loads((tiny_cache_path / MANIFEST).read_text())
    signed = manifest[MANIFEST_SHA256]
    assert signed == field_digests(manifest)
    assert "dataroot" not in signed and {"counts.samples", "scenes", "sha256"} <= set(signed)
    assert all(len(h) == 64 for h in signed.values())
