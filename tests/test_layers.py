"""Data flows one way: design < codegen < harness.

design/ may import only design and third-party packages, codegen/ design and codegen, harness/ all
three. Every module is read as an AST, imports inside functions included, and each import of a
higher layer fails naming the module, the line and the imported name. Every module also imports
without error (``__main__`` modules are compiled, not imported: importing one runs its command).
"""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("design", "codegen", "harness")  # low to high
RANK = {name: i for i, name in enumerate(LAYERS)}

# Known violations, each owned by someone fixing it (strict: the mark must go when the import does).
KNOWN: dict[str, str] = {}


def module_name(path: Path) -> str:
    """Dotted module name of a .py file under ROOT (``codegen/misra/__init__.py`` -> ``codegen.misra``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> list[Path]:
    """Every hand-written .py file of the three layers."""
    return sorted(p for layer in LAYERS for p in (ROOT / layer).rglob("*.py") if "__pycache__" not in p.parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute imported module or ``module.name``) of every import in the file, at any depth.

    Relative imports are resolved against the file's package.
    """
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [(node.lineno, f"{mod}.{alias.name}" if mod else alias.name) for alias in node.names]
    return out


def violations(path: Path) -> list[str]:
    """``module:line imports name (layer a > layer b)`` for each import from a higher layer."""
    name = module_name(path)
    own = RANK[name.split(".")[0]]
    bad = []
    for line, imported in imports(path):
        top = imported.split(".")[0]
        if top in RANK and RANK[top] > own:
            bad.append(f"{name}:{line} imports {imported} ({top} is above {LAYERS[own]})")
    return bad


def _params(kind: str) -> list:
    out = []
    for path in modules():
        name = module_name(path)
        marks = [pytest.mark.xfail(strict=True, reason=KNOWN[name])] if kind == "layer" and name in KNOWN else []
        out.append(pytest.param(path, id=name, marks=marks))
    return out


def test_the_walk_sees_every_layer() -> None:
    names = {module_name(p) for p in modules()}
    assert {"design.valve", "codegen.generate", "codegen.misra.parse", "harness.simulate", "harness.campaign.draws"} \
        <= names


@pytest.mark.parametrize("path", _params("layer"))
def test_no_import_from_a_higher_layer(path: Path) -> None:
    bad = violations(path)
    assert not bad, "import from a higher layer:\n" + "\n".join(bad)


def test_violation_is_reported_with_line_and_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The checker itself, on a fake tree: imports inside functions and relative ones are seen."""
    (tmp_path / "design").mkdir()
    (tmp_path / "codegen" / "sub").mkdir(parents=True)
    probe = tmp_path / "design" / "probe.py"
    probe.write_text("import numpy\nfrom design import params\n\n\ndef f():\n    from harness.sil import CController\n"
                     "    import codegen\n")
    rel = tmp_path / "codegen" / "sub" / "mod.py"
    rel.write_text("from . import sibling\nfrom .. import generate\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert violations(probe) == [
        "design.probe:6 imports harness.sil.CController (harness is above design)",
        "design.probe:7 imports codegen (codegen is above design)",
    ]
    assert imports(rel) == [(1, "codegen.sub.sibling"), (2, "codegen.generate")] and violations(rel) == []


@pytest.mark.parametrize("path", _params("import"))
def test_module_imports(path: Path) -> None:
    name = module_name(path)
    if path.name == "__main__.py":
        compile(path.read_text(), str(path), "exec")  # importing would run the command
        for _, imported in imports(path):
            importlib.import_module(imported.rpartition(".")[0] or imported)
        return
    importlib.import_module(name)
