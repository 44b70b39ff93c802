"""`ppad convert` is deterministic: the same dataroot gives a byte-identical cache (issue 13 #7).

The 1-ulp yaw differences came from `np.arctan2` choosing its SIMD or its libm loop from where
malloc put the output (`ppad_opt/data/stable_atan2.py`), i.e. from the heap's history, which a
new process with another PYTHONHASHSEED changes. Hence three kinds of test: every cached yaw
is libm's atan2 (the same bits on any CPU), the same call under many heap layouts in this
process, and conversions in fresh processes.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data import agents as ag
from ppad_opt.data.cache import MANIFEST, open_cache
from ppad_opt.data.ego import can_bus_vector, lidar_poses_2d
from ppad_opt.geometry import quaternion_to_matrix, rigid_transform, yaw_to_quaternion
from ppad_opt.plans.format import dataset_fingerprint
from ppad_opt.world.presets import TINY

REPO = Path(__file__).resolve().parents[2]


def _annotations(n: int, rng: np.random.Generator) -> ag.SceneAnnotations:
    """n boxes of one keyframe with random headings (only the fields `agent_boxes` reads)."""
    quats = rng.normal(size=(n, 4))
    return ag.SceneAnnotations(
        token=tuple(f"ann{i}" for i in range(n)),
        instance_token=tuple(f"inst{i}" for i in range(n)),
        category=("vehicle.car",) * n,
        attribute=("",) * n,
        keyframe=np.zeros(n, dtype=np.int64),
        center=rng.normal(scale=20.0, size=(n, 3)),
        heading=np.asarray(quaternion_to_matrix(quats))[:, :, 0],
        size_wlh=np.ones((n, 3)),
        velocity=rng.normal(size=(n, 3)),
        label=np.zeros(n, dtype=np.int64),
        num_lidar_pts=np.ones(n, dtype=np.int64),
        visibility=np.ones(n, dtype=np.int64),
        next_row=np.full(n, -1, dtype=np.int64),
        rows_of_keyframe=(np.arange(n),),
    )


def _frame(rng: np.random.Generator) -> np.ndarray:
    """A (4, 4) lidar_from_global with a random yaw, slight roll/pitch and translation."""
    q = yaw_to_quaternion(np.asarray(rng.uniform(-np.pi, np.pi))) + np.array([0, 0.01, -0.02, 0])
    return np.asarray(rigid_transform(q, rng.normal(scale=100.0, size=3)))


def test_agent_yaws_do_not_depend_on_the_heap_layout() -> None:
    """The same call, 1000 times between allocations of random sizes, gives the same bits."""
    rng = np.random.default_rng(0)
    anns, frame = _annotations(217, rng), _frame(rng)
    rows = anns.rows_of_keyframe[0]
    first = ag.agent_boxes(anns, rows, frame).yaw_rad
    kept = []  # live arrays of random sizes move where the next outputs are allocated
    differing = 0
    for _ in range(1000):
        kept.append(np.empty(int(rng.integers(1, 800))))
        differing += int(not np.array_equal(ag.agent_boxes(anns, rows, frame).yaw_rad, first))
    assert differing == 0, f"{differing} of 1000 identical calls gave other bits"


def _libm_yaw(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.array([math.atan2(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)])


def _agent_yaws(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """agent_boxes yaw vs libm atan2 of each box's length axis rotated into the frame (the
    rotation in Python floats, one operation at a time, in the converter's order)."""
    anns, frame = _annotations(100, rng), _frame(rng)
    R = frame[:3, :3].tolist()
    heading = np.array([[(h[0] * r[0] + h[1] * r[1]) + h[2] * r[2] for r in R]
                        for h in anns.heading.tolist()])  # fmt: skip
    got = ag.agent_boxes(anns, anns.rows_of_keyframe[0], frame).yaw_rad
    return got, _libm_yaw(heading[:, 1], heading[:, 0])


def _pose_yaws(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """lidar_poses_2d yaw vs libm atan2 of the relative poses' x axes (30 frames of 3 poses)."""
    got, expect = [], []
    for _ in range(30):
        frame = _frame(rng)
        global_from_lidar = np.stack([np.linalg.inv(_frame(rng)) for _ in range(3)])
        T = frame @ global_from_lidar
        got.append(lidar_poses_2d(frame, global_from_lidar)[:, 2])
        expect.append(_libm_yaw(T[:, 1, 0], T[:, 0, 0]))
    return np.concatenate(got), np.concatenate(expect)


def _can_bus_yaws(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """can_bus[16] vs libm atan2 of nuScenes `quaternion_yaw`, in [0, 2 pi)."""
    got, expect = [], []
    for w, x, y, z in rng.normal(size=(100, 4)).tolist():
        got.append(can_bus_vector([0.0, 0.0, 0.0], [w, x, y, z], None, None)[16])
        deg = math.degrees(math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z))
        expect.append(math.radians(deg + 360.0 if deg < 0 else deg))
    return np.array(got), np.array(expect)


@pytest.mark.parametrize(
    "pair", [_agent_yaws, _pose_yaws, _can_bus_yaws], ids=["agents", "poses", "can_bus"]
)
def test_cached_yaws_are_libm_atan2(
    pair: Callable[[np.random.Generator], tuple[np.ndarray, np.ndarray]],
) -> None:
    """Every yaw the converter writes is libm's atan2: the same bits on every CPU, in every run
    (numpy's AVX512 arctan2 differs from it by 1 ulp on about a third of these inputs)."""
    got, expect = pair(np.random.default_rng(1))
    assert got.shape == expect.shape
    differing = int((got != expect).sum())
    assert differing == 0, f"{differing} of {got.size} yaws differ from libm atan2"


def _file_digests(cache: Path) -> dict[str, str]:
    return {
        str(p.relative_to(cache)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(cache.rglob("*"))
        if p.is_file()
    }


# (PYTHONHASHSEED, BLAS/OpenMP threads): on the code before the fix each of these wrote a
# cache of its own.
RUNS = (("0", None), ("1", "1"), ("2", "2"), ("3", None))


def test_convert_in_fresh_processes_is_byte_identical(tiny_world: Path, tmp_path: Path) -> None:
    digests, fingerprints = [], []
    for i, (hash_seed, threads) in enumerate(RUNS):
        out = tmp_path / f"cache{i}"
        env = {**os.environ, "PYTHONHASHSEED": hash_seed, "PYTHONPATH": str(REPO)}
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.pop(name, None)
            if threads is not None:
                env[name] = threads
        cmd = [sys.executable, "-m", "ppad_opt.cli", "convert", "--dataroot", str(tiny_world),
               "--version", TINY.version, "--out", str(out)]  # fmt: skip
        proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        digests.append(_file_digests(out))
        fingerprints.append(dataset_fingerprint(open_cache(out).manifest))
    assert MANIFEST in digests[0] and len(digests[0]) >= 4  # manifest, index, >= 2 scenes
    for i, (files, fingerprint) in enumerate(zip(digests, fingerprints, strict=True)):
        changed = sorted(
            k for k in files.keys() | digests[0].keys() if files.get(k) != digests[0].get(k)
        )
        assert not changed, f"run {i} {RUNS[i]} wrote other bytes than run 0 in {changed}"
        assert fingerprint == fingerprints[0]
