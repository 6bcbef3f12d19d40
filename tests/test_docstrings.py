"""numpydoc on every public function and class of design/ and codegen/.

A public function with parameters needs a ``Parameters`` section, one that returns a value a
``Returns`` (or ``Yields``) section; properties and private names are exempt. Units live in
those sections (the house style); this test checks that the sections exist, a reviewer their text.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted(p for layer in ("design", "codegen") for p in (ROOT / layer).rglob("*.py"))


def _returns_value(f: ast.FunctionDef) -> bool:
    return f.returns is not None and not (isinstance(f.returns, ast.Constant) and f.returns.value is None)


def missing_sections(path: Path) -> list[str]:
    """``name: what is missing`` for every public definition of the module at ``path``."""
    out = []
    for node in ast.parse(path.read_text()).body:
        if not isinstance(node, ast.FunctionDef | ast.ClassDef) or node.name.startswith("_"):
            continue
        members = [n for n in node.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")] \
            if isinstance(node, ast.ClassDef) else []
        for n in [node, *members]:
            doc = ast.get_docstring(n) or ""
            if not doc:
                out.append(f"{n.name}: no docstring")
                continue
            if not isinstance(n, ast.FunctionDef) or any(isinstance(d, ast.Name) and d.id == "property"
                                                         for d in n.decorator_list):
                continue
            args = [a.arg for a in n.args.args + n.args.kwonlyargs if a.arg not in ("self", "cls")]
            if args and "Parameters" not in doc:
                out.append(f"{n.name}: no Parameters section")
            if _returns_value(n) and "Returns" not in doc and "Yields" not in doc:
                out.append(f"{n.name}: no Returns section")
    return out


@pytest.mark.parametrize("path", FILES, ids=[p.relative_to(ROOT).as_posix() for p in FILES])
def test_public_functions_have_numpydoc_sections(path: Path) -> None:
    missing = missing_sections(path)
    assert not missing, f"{path.relative_to(ROOT)}:\n" + "\n".join(missing)


def test_the_check_finds_a_missing_section(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text('def f(x: float) -> float:\n    """Twice x."""\n    return 2 * x\n\n\n'
                     'def _g(x: float) -> float:\n    return x\n')
    assert missing_sections(probe) == ["f: no Parameters section", "f: no Returns section"]
