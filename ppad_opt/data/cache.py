"""The SampleRecord cache written by `ppad convert`, and its reader.

Layout of a cache directory (built under a temporary name by `atomic_directory`, so an
interrupted conversion leaves no directory that `open_cache` accepts):

    manifest.json          schema version, ppad-opt and nuscenes-devkit versions, dataroot,
                           version, split, ConvertConfig, counts, scenes, sha256 per data file,
                           manifest_sha256: a sha256 per manifest field (`manifest_checksum`)
    index.npz              per sample: sample_token, scene_index, frame_index, timestamp_us,
                           fut_valid, command (for filtering without opening scene files)
    scenes/NNNNN_<scene>.npz   one scene's records as named arrays (`record_arrays`)

Every `.npz` is read with `np.load(allow_pickle=False)`. The manifest is written last. A cache
whose manifest was edited after conversion (other than `dataroot`), or whose counts disagree
with its index and scene list, is refused with the field named.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import io
import json
import zipfile
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import ppad_opt
from ppad_opt.config import ConfigError, from_dict, to_dict
from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.manifest_checksum import MANIFEST_SHA256, changed_fields, field_digests
from ppad_opt.data.record_arrays import SceneArrays, records_to_arrays
from ppad_opt.types import SampleRecord

__all__ = ["MANIFEST", "SCHEMA_VERSION", "Cache", "CacheError", "CacheWriter", "open_cache"]

# Bump whenever the arrays written by `record_arrays` or the manifest change meaning, and say
# what changed in `_SCHEMA_CHANGES` (the refusal of an older cache quotes it).
SCHEMA_VERSION = 2
_SCHEMA_CHANGES = {2: "version 2 adds manifest_sha256, a checksum of the manifest itself"}
MANIFEST = "manifest.json"
INDEX = "index.npz"
SCENES = "scenes"
_RERUN = "re-run `ppad convert`"


class CacheError(ValueError):
    """A cache directory that is missing, incomplete, corrupt or of another schema."""


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A compressed `.npz` (what `np.savez_compressed` writes) with fixed zip timestamps, so
    identical records give identical bytes and checksums; object arrays are refused."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(array), allow_pickle=False)
    return buf.getvalue()


def content_digest(manifest: dict[str, Any]) -> str:
    """16 hex digits of the sha256 over the cache's file checksums (`manifest["sha256"]`): two
    caches with the same digest hold the same samples, whatever their folder or manifest says."""
    table = json.dumps(manifest["sha256"], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(table.encode("utf-8")).hexdigest()[:16]


def devkit_version() -> str:
    """Installed nuscenes-devkit version ('unknown' if its metadata is missing)."""
    try:
        return importlib.metadata.version("nuscenes-devkit")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


class CacheWriter:
    """Fills a (temporary) cache directory scene by scene; `finish` writes index + manifest."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        (self.directory / SCENES).mkdir(parents=True, exist_ok=True)
        self._files: dict[str, str] = {}
        self._scenes: list[dict[str, Any]] = []
        self._index: dict[str, list[Any]] = {
            k: [] for k in ("sample_token", "scene_index", "frame_index", "timestamp_us")
        }
        self._index.update(fut_valid=[], command=[])
        self._agents = 0
        self._map_vectors = 0

    def _write(self, relative: str, data: bytes) -> None:
        path = self.directory / relative
        path.write_bytes(data)
        self._files[relative] = _sha256(data)

    def add_scene(self, records: Sequence[SampleRecord]) -> None:
        """Write one scene's records (in keyframe order) as `scenes/NNNNN_<scene>.npz`."""
        first = records[0]
        j = len(self._scenes)
        relative = f"{SCENES}/{j:05d}_{first.scene_name}.npz"
        self._write(relative, _npz_bytes(records_to_arrays(records)))
        self._scenes.append(
            {
                "name": first.scene_name,
                "token": first.scene_token,
                "location": first.location,
                "file": relative,
                "samples": len(records),
            }
        )
        for r in records:
            self._index["sample_token"].append(r.sample_token)
            self._index["scene_index"].append(j)
            self._index["frame_index"].append(r.frame_index)
            self._index["timestamp_us"].append(r.timestamp_us)
            self._index["fut_valid"].append(r.fut_valid)
            self._index["command"].append(int(r.command))
            self._agents += len(r.agents)
            self._map_vectors += len(r.map_vectors)

    def finish(
        self, dataroot: str | Path, version: str, split: str | None, cfg: ConvertConfig
    ) -> dict[str, Any]:
        """Write `index.npz` and then `manifest.json`; returns the manifest."""
        ix = self._index
        index = {
            "sample_token": np.array(ix["sample_token"], dtype=str).reshape(-1),
            "scene_index": np.array(ix["scene_index"], dtype=np.int64),
            "frame_index": np.array(ix["frame_index"], dtype=np.int64),
            "timestamp_us": np.array(ix["timestamp_us"], dtype=np.int64),
            "fut_valid": np.array(ix["fut_valid"], dtype=bool),
            "command": np.array(ix["command"], dtype=np.int64),
        }
        self._write(INDEX, _npz_bytes(index))
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "ppad_opt_version": ppad_opt.__version__,
            "nuscenes_devkit_version": devkit_version(),
            "dataroot": str(Path(dataroot).resolve()),
            "version": version,
            "split": split,
            "convert_config": to_dict(cfg),
            "counts": {
                "samples": len(ix["sample_token"]),
                "scenes": len(self._scenes),
                "agents": self._agents,
                "map_vectors": self._map_vectors,
            },
            "scenes": self._scenes,
            "sha256": dict(sorted(self._files.items())),
        }
        manifest[MANIFEST_SHA256] = field_digests(manifest)
        text = json.dumps(manifest, indent=1) + "\n"
        (self.directory / MANIFEST).write_text(text, encoding="utf-8")
        return manifest


class Cache:
    """Read access to a cache directory (use `open_cache`).

    `tokens[i]`, `scene_index[i]` (int, into `scenes`) and `frame_index[i]` describe sample i
    without loading it; `record(i)` decodes it (scene files are kept in a small LRU).
    """

    def __init__(self, path: Path, manifest: dict[str, Any], max_open_scenes: int = 8) -> None:
        self.path = path
        self.manifest = manifest
        self.scenes: tuple[dict[str, Any], ...] = tuple(manifest["scenes"])
        index = self._load(INDEX)
        self.tokens: tuple[str, ...] = tuple(index["sample_token"].tolist())
        self.scene_index: np.ndarray = index["scene_index"]
        self.frame_index: np.ndarray = index["frame_index"]
        self.timestamp_us: np.ndarray = index["timestamp_us"]
        self.fut_valid: np.ndarray = index["fut_valid"]
        self.command: np.ndarray = index["command"]
        self._row = {t: i for i, t in enumerate(self.tokens)}
        self._check_counts()
        starts = np.concatenate([[0], np.cumsum([s["samples"] for s in self.scenes])])
        self._scene_start = starts.astype(np.int64)
        self._open: OrderedDict[int, SceneArrays] = OrderedDict()
        self._max_open = max_open_scenes
        try:
            self.convert_config = from_dict(ConvertConfig, manifest["convert_config"], MANIFEST)
        except ConfigError as exc:
            raise CacheError(f"{path / MANIFEST}: bad convert_config ({exc}); {_RERUN}") from exc

    def _check_counts(self) -> None:
        """The manifest's `counts` and `scenes[j].samples` against the samples in the index."""
        n, scenes = len(self.tokens), self.scenes
        problems = []
        if self.manifest["counts"].get("samples") != n:
            problems.append(f"counts.samples is {self.manifest['counts'].get('samples')!r}")
        if self.manifest["counts"].get("scenes") != len(scenes):
            problems.append(f"counts.scenes is {self.manifest['counts'].get('scenes')!r}")
        if n and not 0 <= int(self.scene_index.min()) <= int(self.scene_index.max()) < len(scenes):
            problems.append(f"{INDEX} refers to scenes outside the {len(scenes)} of scenes[]")
        else:
            per_scene = np.bincount(self.scene_index, minlength=len(scenes)).tolist()
            problems += [
                f"scenes[{j}].samples is {s.get('samples')!r} ({INDEX} holds {per_scene[j]})"
                for j, s in enumerate(scenes)
                if s.get("samples") != per_scene[j]
            ]
        if problems:
            raise CacheError(
                f"{self.path / MANIFEST}: {'; '.join(problems)}, but {INDEX} holds {n} samples "
                f"of {len(scenes)} scenes; {_RERUN}"
            )

    def __len__(self) -> int:
        return len(self.tokens)

    def __getstate__(self) -> dict[str, Any]:  # DataLoader workers: do not ship decoded scenes
        state = self.__dict__.copy()
        state["_open"] = OrderedDict()
        return state

    def __contains__(self, sample_token: object) -> bool:
        return sample_token in self._row

    def index_of(self, sample_token: str) -> int:
        """Sample index of a token; KeyError if the cache does not hold it."""
        return self._row[sample_token]

    def _load(self, relative: str) -> dict[str, np.ndarray]:
        path = self.path / relative
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise CacheError(f"cache data file {path} is missing; {_RERUN}") from None
        if _sha256(data) != self.manifest["sha256"].get(relative):
            raise CacheError(f"checksum mismatch for {path}: the cache is corrupt; {_RERUN}")
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                return {k: npz[k] for k in npz.files}
        except (ValueError, OSError) as exc:
            raise CacheError(f"cannot read {path}: {exc}; {_RERUN}") from exc

    def scene(self, j: int) -> SceneArrays:
        """Decoded arrays of scene j (LRU-cached)."""
        if j in self._open:
            self._open.move_to_end(j)
            return self._open[j]
        scene = SceneArrays(self._load(self.scenes[j]["file"]))
        self._open[j] = scene
        if len(self._open) > self._max_open:
            self._open.popitem(last=False)
        return scene

    def record(self, i: int) -> SampleRecord:
        """SampleRecord of sample i (0 <= i < len(self))."""
        if not 0 <= i < len(self):
            raise IndexError(f"sample index {i} out of range for a cache of {len(self)}")
        j = int(self.scene_index[i])
        return self.scene(j).record(i - int(self._scene_start[j]))

    def scene_records(self, j: int) -> list[SampleRecord]:
        """All records of scene j, in keyframe order."""
        scene = self.scene(j)
        return [scene.record(k) for k in range(len(scene))]


def _older(version: object, than: int) -> bool:
    return isinstance(version, int) and not isinstance(version, bool) and version < than


def open_cache(path: str | Path, verify: bool = True) -> Cache:
    """Open a cache directory; raise CacheError naming the file that is missing or wrong.

    Refuses: no manifest, unreadable manifest, another schema version, a manifest edited
    after conversion (any field but `dataroot`), counts that disagree with the index, a
    missing data file and (with ``verify``, checked for every file now; otherwise when a file
    is first read) a sha256 mismatch.
    """
    root = Path(path)
    manifest_path = root / MANIFEST
    if not manifest_path.is_file():
        raise CacheError(
            f"no {MANIFEST} in {root}: not a ppad cache, or an interrupted conversion; {_RERUN}"
        )
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CacheError(f"{manifest_path} is not valid JSON ({exc}); {_RERUN}") from exc
    version = manifest.get("schema_version") if isinstance(manifest, dict) else None
    if version != SCHEMA_VERSION:
        news = "; ".join(_SCHEMA_CHANGES[v] for v in sorted(_SCHEMA_CHANGES) if _older(version, v))
        raise CacheError(
            f"{manifest_path} has cache schema version {version!r}, this ppad-opt reads "
            f"{SCHEMA_VERSION}{f' ({news})' if news else ''}; {_RERUN}"
        )
    for key in ("scenes", "sha256", "convert_config", "counts", MANIFEST_SHA256):
        if key not in manifest:
            raise CacheError(f"{manifest_path} lacks {key!r}; {_RERUN}")
    try:
        changed = changed_fields(manifest)
    except ValueError as exc:
        raise CacheError(f"{manifest_path}: {exc}; {_RERUN}") from exc
    if changed:
        raise CacheError(
            f"{manifest_path} was edited after conversion: {', '.join(changed)} no longer "
            f"match {MANIFEST_SHA256!r}; {_RERUN}"
        )
    for relative, digest in manifest["sha256"].items():
        file = root / relative
        if not file.is_file():
            raise CacheError(f"cache data file {file} is missing; {_RERUN}")
        if verify and _sha256(file.read_bytes()) != digest:
            raise CacheError(f"checksum mismatch for {file}: the cache is corrupt; {_RERUN}")
    return Cache(root, manifest)
