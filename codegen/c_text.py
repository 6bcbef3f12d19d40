"""Small C text renderers of the generator: literals, banners, struct fields, the parameter checks."""

from __future__ import annotations

import math

import numpy as np

from codegen.layout import Field
from design import tunable


def c_double(v: float) -> str:
    """Shortest round-trip literal, which C parses to the same double."""
    s = repr(float(v))
    if not all(c in "0123456789.e+-" for c in s):
        raise ValueError(f"constant {v!r}: not a finite double, cannot be baked into C")
    return s


def banner(comment_open: str, comment_line: str, comment_close: str, lines: list[str]) -> str:
    body = [comment_open, *(f"{comment_line}{ln}".rstrip() for ln in lines)]
    body += [comment_close] if comment_close else []
    return "\n".join(body) + "\n"


def c_ptr(expr: str, fl: Field) -> str:
    return expr if fl.size > 1 else f"&{expr}"


def c_field(fl: Field, real: str, width: int = 26) -> str:
    decl = f"{real} {fl.name}" + (f"[{fl.size}]" if fl.size > 1 else "") + ";"
    note = f"{fl.unit}: {fl.doc}" if fl.doc else fl.unit
    return f"    {decl:<{width}} /* {note} */"


def c_literal(v: float) -> str:
    return c_double(v) if math.isfinite(v) else ""


def par_checks(par: tuple[tunable.Tunable, ...], P: str) -> str:
    lines = []
    for t in par:
        conds = [f"{P}_finite(v)"]
        if math.isfinite(t.lo):
            conds.append(f"(v {'>' if t.lo_open else '>='} {c_literal(t.lo)})")
        if math.isfinite(t.hi):
            conds.append(f"(v <= {c_literal(t.hi)})")
        test = " && ".join(conds)
        if t.size == 1:
            lines.append(f"    {{ const {P}_real v = par->{t.name}; ok = ok && {test}; }}")
        else:
            lines.append(f"    for (i = 0; i < {t.size}; ++i) {{ const {P}_real v = par->{t.name}[i]; "
                         f"ok = ok && {test}; }}")
    return "\n".join(lines)


def par_defaults(par: tuple[tunable.Tunable, ...], values: dict[str, np.ndarray]) -> str:
    lines = []
    for t in par:
        v = values[t.name]
        body = ", ".join(c_double(float(x)) for x in v)
        lines.append(f"    {body}, /* {t.name} */" if t.size == 1 else f"    {{{body}}}, /* {t.name} */")
    return "\n".join(lines)
