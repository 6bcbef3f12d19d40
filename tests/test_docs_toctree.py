"""Every page of docs/ is reachable from the start page's toctrees (``make docs`` builds them; CI runs it).

A page outside every toctree is built but found by no reader, and Sphinx's warning about it only shows in
``make docs``; this check reads the toctree blocks of the Markdown (MyST) and reStructuredText sources
directly, without Sphinx.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MD_TOCTREE = re.compile(r"^```\{toctree\}\n(.*?)^```", re.M | re.S)
RST_TOCTREE = re.compile(r"^\.\. toctree::\n((?:[ \t]+.*\n|\n)*)", re.M)


def toctree_entries(path: Path, root: Path = DOCS) -> list[str]:
    """The documents the toctrees of ``path`` list, as paths relative to ``root`` without suffix."""
    text = path.read_text()
    blocks = MD_TOCTREE.findall(text) if path.suffix == ".md" else RST_TOCTREE.findall(text)
    out = []
    for block in blocks:
        for line in block.splitlines():
            entry = line.strip()
            if entry and not entry.startswith(":"):
                out.append((path.parent / entry).relative_to(root).as_posix())
    return out


def test_every_page_is_in_a_toctree() -> None:
    pages = {p.relative_to(DOCS).with_suffix("").as_posix(): p
             for p in [*DOCS.rglob("*.md"), *DOCS.rglob("*.rst")]}
    seen, todo = {"index"}, ["index"]
    while todo:
        for entry in toctree_entries(pages[todo.pop()]):
            assert entry in pages, f"a toctree lists {entry}, which is not a page of docs/"
            if entry not in seen:
                seen.add(entry)
                todo.append(entry)
    unreachable = sorted(set(pages) - seen)
    assert not unreachable, f"docs/ pages in no toctree reachable from docs/index.md: {unreachable}"


def test_the_check_reads_both_syntaxes(tmp_path: Path) -> None:
    assert toctree_entries(DOCS / "api.md") == ["api/design", "api/codegen", "api/harness"]
    (tmp_path / "sub").mkdir()
    rst = tmp_path / "sub" / "page.rst"
    rst.write_text("Title\n=====\n\n.. toctree::\n   :maxdepth: 1\n\n   one\n   two\n\nText.\n")
    assert toctree_entries(rst, tmp_path) == ["sub/one", "sub/two"]
