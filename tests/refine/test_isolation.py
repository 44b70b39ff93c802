"""`refine` never imports torch or `learned` (ARCHITECTURE.md): source scan and runtime check."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.import_scan import module_imports

REFINE = Path(__file__).resolve().parents[2] / "refine"


def _modules() -> list[str]:
    files = sorted(REFINE.rglob("*.py"))
    return [".".join(p.relative_to(REFINE.parent).with_suffix("").parts).removesuffix(".__init__")
            for p in files]  # fmt: skip


def test_no_refine_module_imports_torch_or_learned():
    files = sorted(REFINE.rglob("*.py"))
    assert len(files) > 10
    for path in files:
        for name in module_imports(path):
            assert name.split(".")[0] not in ("torch", "learned"), f"{path.name} imports {name}"


def test_every_refine_module_imports_and_refines_with_torch_blocked():
    code = (
        "import sys, importlib\n"
        "sys.modules['torch'] = None\n"
        f"for name in {_modules()!r}:\n"
        "    importlib.import_module(name)\n"
        "import numpy as np\n"
        "from refine import Refiner, RefineInput\n"
        "plan = np.stack([np.zeros(6), 2.5 * np.arange(1, 7)], axis=1)\n"
        "res = Refiner().refine(RefineInput(plan_xy=plan, ego_velocity_mps=[0.0, 5.0]))\n"
        "assert res.found, res.fallback_reason\n"
        "assert not any(m == 'torch' or m.startswith('torch.') for m in sys.modules"
        " if sys.modules[m] is not None)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
