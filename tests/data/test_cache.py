"""Cache round trip, refusals (CacheError naming the file) and atomicity."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ppad_opt.data import converter
from ppad_opt.data.cache import MANIFEST, SCHEMA_VERSION, CacheError, open_cache
from ppad_opt.data.converter import convert, convert_scene
from ppad_opt.data.dataroot import open_dataroot
from ppad_opt.data.map_vectors import MapGeometry
from ppad_opt.types import SampleRecord
from tests.data.tiny_dataroot import VERSION


def assert_equal(a: Any, b: Any, where: str = "record") -> None:
    """Field-by-field equality of (nested) dataclasses, arrays with equal dtype and NaNs."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_equal(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, tuple | list):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_equal(x, y, f"{where}[{i}]")
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def fresh_records(root: Path) -> list[list[SampleRecord]]:
    nusc, maps, can = open_dataroot(root, VERSION)
    out = []
    for scene in nusc.scene:
        loc = nusc.get("log", scene["log_token"])["location"]
        out.append(
            convert_scene(
                nusc, scene, MapGeometry.from_map(maps[loc]), can, converter.ConvertConfig()
            )
        )
    return out


def test_round_trip_is_exact(tiny_root: Path, tiny_cache_path: Path) -> None:
    cache = open_cache(tiny_cache_path)
    scenes = fresh_records(tiny_root)
    flat = [r for s in scenes for r in s]
    assert len(cache) == len(flat)
    assert cache.tokens == tuple(r.sample_token for r in flat)
    for i, r in enumerate(flat):
        assert_equal(cache.record(i), r, f"record {i}")
        assert cache.index_of(r.sample_token) == i
    assert cache.scene_index.tolist() == [j for j, s in enumerate(scenes) for _ in s]


def test_manifest_contents(tiny_root: Path, tiny_cache_path: Path) -> None:
    m = json.loads((tiny_cache_path / MANIFEST).read_text())
    assert m["schema_version"] == SCHEMA_VERSION
    assert m["nuscenes_devkit_version"] == "1.2.0"
    assert m["dataroot"] == str(tiny_root.resolve()) and m["version"] == VERSION
    assert m["split"] is None and m["convert_config"]["future_steps"] == 6
    assert set(m["counts"]) == {"samples", "scenes", "agents", "map_vectors"}
    assert m["counts"]["samples"] == 40 and m["counts"]["agents"] > 0
    assert "index.npz" in m["sha256"] and all(len(h) == 64 for h in m["sha256"].values())
    for scene in m["scenes"]:
        assert scene["file"] in m["sha256"]


def test_conversion_is_deterministic(
    tiny_root: Path, tiny_cache_path: Path, tmp_path: Path
) -> None:
    convert(tiny_root, VERSION, tmp_path / "again", progress=False)
    first = json.loads((tiny_cache_path / MANIFEST).read_text())["sha256"]
    assert json.loads((tmp_path / "again" / MANIFEST).read_text())["sha256"] == first


def test_data_files_need_no_pickle(tiny_cache_path: Path) -> None:
    for f in tiny_cache_path.rglob("*.npz"):
        with np.load(f, allow_pickle=False) as npz:
            for key in npz.files:
                assert npz[key].dtype != object, (f, key)


@pytest.fixture
def cache_copy(tiny_cache_path: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(tiny_cache_path, tmp_path / "cache"))


def test_missing_manifest(cache_copy: Path) -> None:
    (cache_copy / MANIFEST).unlink()
    with pytest.raises(CacheError, match=r"no manifest.json in .*re-run `ppad convert`"):
        open_cache(cache_copy)


def test_other_schema_version(cache_copy: Path) -> None:
    m = json.loads((cache_copy / MANIFEST).read_text())
    m["schema_version"] = SCHEMA_VERSION + 1
    (cache_copy / MANIFEST).write_text(json.dumps(m))
    expect = (
        rf"schema version {SCHEMA_VERSION + 1}, .*reads {SCHEMA_VERSION}; re-run `ppad convert`"
    )
    with pytest.raises(CacheError, match=expect):
        open_cache(cache_copy)


def test_checksum_mismatch_names_the_file(cache_copy: Path) -> None:
    victim = sorted((cache_copy / "scenes").iterdir())[1]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(CacheError, match=rf"checksum mismatch for .*{victim.name}"):
        open_cache(cache_copy)
    lazy = open_cache(cache_copy, verify=False)  # caught when the scene is first read
    lazy.record(0)
    with pytest.raises(CacheError, match=rf"checksum mismatch for .*{victim.name}"):
        lazy.record(len(lazy) - 1 - 2 * 10)


def test_missing_data_file_names_the_file(cache_copy: Path) -> None:
    victim = sorted((cache_copy / "scenes").iterdir())[0]
    victim.unlink()
    with pytest.raises(CacheError, match=rf"cache data file .*{victim.name} is missing"):
        open_cache(cache_copy)


def test_not_json_manifest(cache_copy: Path) -> None:
    (cache_copy / MANIFEST).write_text("{")
    with pytest.raises(CacheError, match=r"manifest.json is not valid JSON"):
        open_cache(cache_copy)


def test_crash_leaves_no_cache(
    tiny_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    real = converter.convert_scene

    def crash_on_third(*args: Any, **kwargs: Any) -> list[SampleRecord]:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(converter, "convert_scene", crash_on_third)
    out = tmp_path / "cache"
    with pytest.raises(KeyboardInterrupt):
        convert(tiny_root, VERSION, out, progress=False)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(CacheError, match=r"no manifest.json"):
        open_cache(out)
