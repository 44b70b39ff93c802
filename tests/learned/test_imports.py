"""`learned` never imports `refine` (ARCHITECTURE.md), checked by source scan and at runtime."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.import_scan import module_imports

LEARNED = Path(__file__).resolve().parents[2] / "learned"
ALLOWED_PPAD = (
    "ppad_opt.types",
    "ppad_opt.geometry",
    "ppad_opt.config",
    "ppad_opt.data",
    "ppad_opt.atomic",
    "ppad_opt.outputs",
    "ppad_opt.stage_marker",
)


def test_no_learned_module_imports_refine_or_other_ppad_packages():
    files = sorted(LEARNED.rglob("*.py"))
    assert len(files) > 5
    for path in files:
        for name in module_imports(path):
            assert name.split(".")[0] != "refine", f"{path.name} imports {name}"
            if name.startswith("ppad_opt."):
                assert name.startswith(ALLOWED_PPAD), f"{path.name} imports {name}"


def test_learned_imports_with_refine_blocked():
    modules = [f"learned.{p.stem}" for p in sorted(LEARNED.glob("*.py")) if p.stem != "__init__"]
    code = (
        "import sys; sys.modules['refine'] = None\n"  # any `import refine` now raises
        + "".join(f"import {m}\n" for m in modules)
        + "assert not [k for k, m in sys.modules.items() if m and k.split('.')[0] == 'refine']"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
