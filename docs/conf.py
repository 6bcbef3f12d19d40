"""Sphinx configuration of the user guide and API reference (``make docs``, into build/docs/).

The pages are Markdown (MyST); the API reference is autodoc of the packages' numpydoc docstrings.
``make docs`` runs ``sphinx-build -W --keep-going``: every warning fails the build.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # design, codegen, harness without an install

project = "pneumatic-3smc"
author = "pneumatic-3smc"
copyright = "pneumatic-3smc"
release = version = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "build", "**/.ipynb_checkpoints", "Thumbs.db", ".DS_Store"]

# MyST: $...$ and $$...$$ math (the specification), heading anchors for [text](page.md#heading) links.
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3

# autodoc + numpydoc: members in source order, no member tables (they would need autosummary pages).
# ignore-module-all: a package documents what it defines, not what its __all__ re-exports from its modules
# (each object is documented once, in the module that defines it).
autodoc_default_options = {"members": True, "member-order": "bysource", "ignore-module-all": True}
autodoc_typehints = "signature"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Primes are derivatives here (sigma'', y_ref'''): keep ASCII quotes as written.
smartquotes = False

html_theme = "alabaster"
html_static_path: list[str] = []
html_title = "pneumatic-3smc: third-order sliding-mode control of an electropneumatic actuator"


# design.params_schema writes each section's Attributes from its field metadata, whose text is also the
# comment of the field in the generated C headers, so it stays plain text: there "|y|" is an absolute
# value, not an RST substitution. Escape such bars before numpydoc reads the docstring.
_ABS_BARS = re.compile(r"(?<![|\w`\\])\|(?=\S)([^|\n]*?\S)\|(?![|\w])")


def _plain_bars(app, what, name, obj, options, lines):
    if name.startswith("design.params_schema."):
        lines[:] = [_ABS_BARS.sub(r"\\|\1\\|", line) for line in lines]


def setup(app):
    app.connect("autodoc-process-docstring", _plain_bars, priority=400)  # before numpydoc (500)
