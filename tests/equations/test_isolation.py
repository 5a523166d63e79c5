"""The reference is independent of the torch backend."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import rlverify


def test_importing_the_reference_does_not_import_torch() -> None:
    """``import rlverify.reference`` (and the registry and strategies) loads no torch module, so the
    reference tier runs without torch and the oracle cannot lean on the code it checks."""
    code = (
        "import sys, rlverify.reference, rlverify.registry, rlverify.testing.strategies; "
        "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_reference_source_never_imports_torch() -> None:
    """No module of rlverify/reference imports torch or rlverify.torch, even lazily inside a
    function, and none imports from rlverify outside the reference."""
    root = Path(rlverify.__file__).parent / "reference"
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            for name in names:
                assert name.split(".")[0] != "torch", (path, name)
                if name.startswith("rlverify"):
                    assert name.startswith("rlverify.reference"), (path, name)
