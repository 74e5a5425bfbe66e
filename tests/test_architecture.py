"""Guards of the design: no module reaches into another's private names. (The import
layers are import-linter's contracts in pyproject.toml, run by CI as `lint-imports`.)"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "streamrec"


def private_imports() -> list[str]:
    """``file: from MODULE import _name`` for every private name a streamrec module
    imports from another streamrec module."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("streamrec"):
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        where = path.relative_to(PACKAGE.parent)
                        found.append(f"{where}: from {node.module} import {alias.name}")
    return found


def test_no_module_imports_another_modules_private_names() -> None:
    assert private_imports() == []


def test_the_check_sees_a_private_import(tmp_path: Path, monkeypatch) -> None:
    pkg = tmp_path / "streamrec"
    pkg.mkdir()
    (pkg / "a.py").write_text("from streamrec.b import _helper, public\nfrom os import _exit\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    assert private_imports() == ["streamrec/a.py: from streamrec.b import _helper"]
