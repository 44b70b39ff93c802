"""`module_imports`: the absolute imports of a Python source file, for the package-isolation
tests (`learned` never imports `refine`; `refine` never imports torch or `learned`)."""

from __future__ import annotations

import ast
from pathlib import Path


def module_imports(path: Path) -> list[str]:
    """Module names of every `import x` and `from x import y` (level 0) in `path`."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names
