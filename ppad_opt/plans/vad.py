"""VAD's planning output read as `ForeignPlan`s (`ppad plans import --format vad`).

Matched against hustvl/VAD; the code involved was last changed in commit 0a20dc7 (2023-08-01)
and is the same at 1688c4b. `tools/test.py CONFIG CKPT --eval bbox` (or `--format-only`) calls
`VADCustomNuScenesDataset.format_results`. That writes `<jsonfile_prefix>/pts_bbox/results_nusc.pkl`
(`.json` when a config sets `use_pkl_result=False`; every shipped config sets True) with
mmcv's pickle (protocol 2). The file is a dict with `meta`, `results` (detections),
`map_results` and

    plan_results: {sample_token: [ego_fut_preds, ego_fut_cmd]}

ego_fut_preds: (3, 6, 2) float tensor, one plan per command in VAD's order (Right, Left,
Straight, the order of `Command`). Each step is the offset [m] from the waypoint before it
(the first from the ego), so the positions are the cumulative sum over steps, as VAD's
`simple_test_pts` computes them. ego_fut_cmd: (1, 1, 1, 3), the one-hot GT command the test
used; its plan becomes `ego_plan`, all three become `ego_plans_per_command`.

Frame: VAD's converter writes `gt_ego_fut_trajs` as the LiDAR_TOP origins of the future
keyframes in the current keyframe's LiDAR_TOP frame (x right, y forward). That is the plans'
planning frame, so nothing is converted.

`tools/test.py --out X.pkl` saves the per-sample list in dataset order without sample tokens,
and with mmdet3d box objects in it. This reader refuses it and says what to give instead.

A pickle can run code, so this reader unpickles with an allow-list: builtin containers,
numpy arrays and scalars, and torch tensors. A tensor's storage goes through
`torch.load(weights_only=True)` and comes back as a numpy array. Any other global is refused
by name before anything runs. The same layout as JSON (`.json`: nested lists for the
tensors) is read too.
"""

from __future__ import annotations

import codecs
import io
import json
import pickle
from collections import OrderedDict
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ppad_opt.plans.format import PlanFlags, PlansError, Problem
from ppad_opt.plans.importer import ForeignPlan
from ppad_opt.plans.parts import array_value
from ppad_opt.types import Command

__all__ = ["VAD_FLAGS", "read_vad_plans"]

# VAD's configs feed the CAN bus into the BEV queries (`use_can_bus=True`), not into the
# planner (`ego_lcf_feat_idx=None`), and test with the GT command (`ego_fut_cmd`).
VAD_FLAGS = PlanFlags(ego_status_in_bev=True, ego_status_in_planner=False, command_source="gt")
_PICKLES = (".pkl", ".pickle")
_LAYOUT = "a dict with 'plan_results': {sample_token: [ego_fut_preds, ego_fut_cmd]}"


class _RefusedGlobal(pickle.UnpicklingError):
    """A pickle asked for a global outside the allow-list."""


def _latin1(text: str, encoding: str = "latin1") -> bytes:
    """`_codecs.encode` as protocol 2 uses it for bytes (latin-1 only)."""
    if encoding not in ("latin1", "latin-1"):
        raise _RefusedGlobal(f"_codecs.encode with encoding {encoding!r}")
    return codecs.encode(text, "latin1")


def _storage_from_bytes(data: bytes) -> Any:
    """`torch.storage._load_from_bytes`, through torch's own restricted unpickler."""
    import torch

    if not isinstance(data, bytes):
        raise _RefusedGlobal(f"torch.storage._load_from_bytes of {type(data).__name__}")
    return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)


def _tensor_as_array(storage: Any, offset: Any, size: Any, stride: Any, *_: Any) -> np.ndarray:
    """`torch._utils._rebuild_tensor_v2` (a CPU tensor), returned as a numpy array."""
    import torch

    ok = isinstance(storage, torch.TypedStorage | torch.UntypedStorage) and isinstance(offset, int)
    if not ok or not all(isinstance(v, int) for v in (*size, *stride)):
        raise _RefusedGlobal("torch._utils._rebuild_tensor_v2 with unexpected arguments")
    tensor = torch._utils._rebuild_tensor_v2(
        storage, offset, tuple(size), tuple(stride), False, OrderedDict()
    )
    return tensor.numpy().copy()


@cache
def _allowed() -> dict[tuple[str, str], Any]:
    """(module, name) -> the object a pickle of VAD's results may name."""
    array = np.zeros(1)
    reconstruct, frombuffer = array.__reduce__()[0], array.__reduce_ex__(5)[0]
    scalar = np.float32(0).__reduce__()[0]
    out: dict[tuple[str, str], Any] = {
        ("collections", "OrderedDict"): OrderedDict,
        ("_codecs", "encode"): _latin1,
        ("numpy", "dtype"): np.dtype,
        ("numpy", "ndarray"): np.ndarray,
        ("torch._utils", "_rebuild_tensor_v2"): _tensor_as_array,
        ("torch.storage", "_load_from_bytes"): _storage_from_bytes,
    }
    for builtins in ("builtins", "__builtin__"):  # protocol 2 writes Python 2 names
        out[(builtins, "set")] = set
        out[(builtins, "frozenset")] = frozenset
        out[(builtins, "bytes")] = bytes  # b"" under protocol 2
    for core in ("numpy.core", "numpy._core"):  # numpy 1 / numpy 2 module names
        out[(f"{core}.multiarray", "_reconstruct")] = reconstruct
        out[(f"{core}.multiarray", "scalar")] = scalar
        out[(f"{core}.numeric", "_frombuffer")] = frombuffer
    return out


class _AllowListUnpickler(pickle.Unpickler):
    """Resolves only the globals of `_allowed`; anything else raises `_RefusedGlobal`."""

    def find_class(self, module: str, name: str) -> Any:
        found = _allowed().get((module, name))
        if found is None:
            raise _RefusedGlobal(f"global '{module}.{name}' is not allowed")
        return found


def _load(path: Path) -> Any:
    """The object in a VAD results file: allow-list unpickling for .pkl/.pickle, JSON for
    .json; PlansError naming the file otherwise."""
    suffix = path.suffix.lower()
    if suffix == ".json":
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PlansError(f"{path}: not valid JSON ({exc})") from exc
    if suffix not in _PICKLES:
        raise PlansError(
            f"{path}: expected VAD's results_nusc.pkl (or .pickle, or the same layout as .json), "
            f"got a {suffix or 'suffix-less'} file"
        )
    try:
        return _AllowListUnpickler(io.BytesIO(path.read_bytes())).load()
    except _RefusedGlobal as exc:
        raise PlansError(
            f"{path}: refused to unpickle: {exc} (this reader loads builtin containers, numpy "
            f"arrays and torch tensors only; mmdet3d objects mean tools/test.py --out output: "
            f"give format_results' pts_bbox/results_nusc.pkl)"
        ) from None
    except Exception as exc:  # a corrupt pickle fails in many ways; name the file
        raise PlansError(f"{path}: not a readable pickle ({exc!r})") from exc


def _one_hot(value: Any, where: str, token: str) -> Command:
    """The command of a one-hot ego_fut_cmd of 3 values (any leading singleton axes)."""
    arr = array_value(value)
    flat = None if arr.dtype == object else arr.reshape(-1)
    if flat is not None and flat.shape == (3,) and set(flat.tolist()) <= {0.0, 1.0}:
        if flat.sum() == 1:
            return Command(int(np.argmax(flat)))
    if flat is None:
        got = repr(value)[:60]
    else:
        got = f"{flat.tolist()}" if flat.size == 3 else f"shape {arr.shape}"
    reason = f"expected a one-hot of 3 values (Right, Left, Straight), got {got}"
    raise PlansError(
        f"{where}: sample {token!r}, field 'ego_fut_cmd': {reason}",
        [Problem(token, "ego_fut_cmd", reason, "command")],
    )


def _plan(token: Any, entry: Any, source: str) -> ForeignPlan:
    """One `plan_results` entry as a ForeignPlan (positions = cumsum of the offsets)."""
    if not isinstance(token, str):
        raise PlansError(f"{source}: plan_results key {token!r} is not a sample token string")
    where = f"{source}: plan_results[{token!r}]"
    if not isinstance(entry, list | tuple) or len(entry) != 2:
        reason = f"expected [ego_fut_preds, ego_fut_cmd], got {type(entry).__name__}"
        raise PlansError(
            f"{where}: sample {token!r}: {reason}",
            [Problem(token, "plan_results", reason, "shape")],
        )
    offsets = array_value(entry[0])
    if offsets.dtype == object or offsets.ndim != 3 or offsets.shape[::2] != (len(Command), 2):
        got = "not a numeric array" if offsets.dtype == object else f"shape {offsets.shape}"
        reason = f"expected (3 commands, T steps, 2) offsets [m], got {got}"
        raise PlansError(
            f"{where}: sample {token!r}, field 'ego_fut_preds': {reason}",
            [Problem(token, "ego_fut_preds", reason, "shape")],
        )
    command = _one_hot(entry[1], where, token)
    positions = np.cumsum(offsets, axis=1)
    return ForeignPlan(token, where, positions[int(command)], command, positions)


def read_vad_plans(path: str | Path) -> list[ForeignPlan]:
    """The plans of VAD's `results_nusc.pkl` / `.json` (module docstring): per sample, the plan
    for the file's command as `ego_plan` and all three as `ego_plans_per_command`, absolute
    (T, 2) [m] in the planning frame. PlansError naming the file, entry, sample and field."""
    source = Path(path)
    data = _load(source)
    if isinstance(data, list):
        raise PlansError(
            f"{source}: a list of {len(data)} results, as tools/test.py --out saves them: they "
            f"carry no sample tokens; give the pts_bbox/results_nusc.pkl that format_results "
            f"writes ({_LAYOUT})"
        )
    if not isinstance(data, dict) or "plan_results" not in data:
        got = sorted(map(str, data))[:8] if isinstance(data, dict) else type(data).__name__
        raise PlansError(f"{source}: expected {_LAYOUT}, got {got}")
    results = data["plan_results"]
    if not isinstance(results, dict) or not results:
        raise PlansError(f"{source}: 'plan_results' is empty or not a dict ({_LAYOUT})")
    return [_plan(token, entry, str(source)) for token, entry in results.items()]
