"""Small C text renderers of the generator: literals, banners, struct fields, the parameter checks."""

from __future__ import annotations

import math

import numpy as np

from codegen.layout import Field
from design import tunable


def c_double(v: float) -> str:
    """Shortest round-trip literal, which C parses to the same double.

    Parameters
    ----------
    v : float
        The value (any unit; the literal carries none).

    Returns
    -------
    str
        ``repr(float(v))``, e.g. "0.001" or "1e-06".

    Raises
    ------
    ValueError
        If v is NaN or +/-Inf (no C literal).
    """
    s = repr(float(v))
    if not all(c in "0123456789.e+-" for c in s):
        raise ValueError(f"constant {v!r}: not a finite double, cannot be baked into C")
    return s


def banner(comment_open: str, comment_line: str, comment_close: str, lines: list[str]) -> str:
    """A comment block of ``lines`` for the top of a generated file.

    Parameters
    ----------
    comment_open : str
        The block's first line, e.g. ``"/*"``.
    comment_line : str
        The prefix of each text line, e.g. ``" * "`` (trailing blanks are stripped).
    comment_close : str
        The block's last line, e.g. ``" */"``; ``""`` for none.
    lines : list of str
        The text lines.

    Returns
    -------
    str
        The block, newline-terminated.
    """
    body = [comment_open, *(f"{comment_line}{ln}".rstrip() for ln in lines)]
    body += [comment_close] if comment_close else []
    return "\n".join(body) + "\n"


def c_field(fl: Field, real: str, width: int = 26) -> str:
    """One struct member declaration with its unit and meaning as a comment.

    Parameters
    ----------
    fl : Field
        The field: name, size, unit, meaning.
    real : str
        The C real type name, e.g. "pt3sm_real".
    width : int, optional
        Column the comment starts at (characters after the 4-blank indent).

    Returns
    -------
    str
        E.g. ``"    pt3sm_real p_N;  /* Pa */"`` (no newline).
    """
    decl = f"{real} {fl.name}" + (f"[{fl.size}]" if fl.size > 1 else "") + ";"
    note = f"{fl.unit}: {fl.doc}" if fl.doc else fl.unit
    return f"    {decl:<{width}} /* {note} */"


def c_literal(v: float) -> str:
    """:func:`c_double` of a finite ``v``, '' for an infinite bound.

    Parameters
    ----------
    v : float
        A range bound (any unit).

    Returns
    -------
    str
        The literal, or '' if v is not finite.
    """
    return c_double(v) if math.isfinite(v) else ""


def zero_sum(values: list[str]) -> str:
    """A C expression that is 0 when every value is finite and NaN when one is NaN or +/-Inf.

    Each value times 0.0 is +/-0 for a finite value and NaN otherwise (IEEE 754: Inf * 0 is NaN), and
    NaN survives any sum. The sum is a balanced tree: the compiler may not reassociate floating-point
    additions, so the tree keeps the dependency chain at log2(n) adds, without a branch per value.

    Parameters
    ----------
    values : list of str
        C expressions of the reals to check, e.g. ``["xr[0]", "out->u"]``.

    Returns
    -------
    str
        The expression, parenthesised.
    """
    if not values:
        raise ValueError("values: nothing to check")
    terms = [f"({v} * 0.0)" for v in values]
    while len(terms) > 1:
        terms = [f"({terms[i]} + {terms[i + 1]})" if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def x_offsets(fields_: tuple[Field, ...]) -> list[tuple[Field, int]]:
    """Each state field with its offset in the kernels' real state vector (``STATE_NAMES`` order).

    Parameters
    ----------
    fields_ : tuple of Field
        ``Layout.x``.

    Returns
    -------
    list of (Field, int)
        In the kernels' order.
    """
    out, off = [], 0
    for fl in fields_:
        out.append((fl, off))
        off += fl.size
    return out


def x_copy(fields_: tuple[Field, ...], P: str, to_reals: bool) -> str:
    """C statements between the state struct ``x`` and the kernels' real vector ``xr``.

    Parameters
    ----------
    fields_ : tuple of Field
        ``Layout.x``; an ``integer`` field is a ``uint32_t`` in the struct.
    P : str
        The C prefix, e.g. "pt3sm".
    to_reals : bool
        True: ``xr[...] = x->...`` (integers widened, exact); False: ``x->... = xr[...]`` (integers cast
        back: the caller has checked they are whole numbers in range, :func:`whole_checks`).

    Returns
    -------
    str
        One statement per field (a loop for arrays).
    """
    lines = []
    for fl, off in x_offsets(fields_):
        if fl.size > 1:
            a, b = f"xr[{off}u + i]", f"x->{fl.name}[i]"
            lines.append(f"    for (i = 0u; i < {fl.size}u; ++i) {{ {a} = {b}; }}" if to_reals
                         else f"    for (i = 0u; i < {fl.size}u; ++i) {{ {b} = {a}; }}")
        elif fl.integer:
            lines.append(f"    xr[{off}] = ({P}_real)x->{fl.name};" if to_reals
                         else f"    x->{fl.name} = (uint32_t)xr[{off}];")
        else:
            lines.append(f"    xr[{off}] = x->{fl.name};" if to_reals else f"    x->{fl.name} = xr[{off}];")
    return "\n".join(lines)


def whole_checks(fields_: tuple[Field, ...], P: str) -> str:
    """C statements that clear ``ok`` unless each integer state entry of ``xr`` is a whole number in uint32_t.

    Parameters
    ----------
    fields_ : tuple of Field
        ``Layout.x``.
    P : str
        The C prefix, e.g. "pt3sm".

    Returns
    -------
    str
        One statement per integer field.
    """
    return "\n".join(f"    ok = ok && {P}_whole(xr[{off}]); /* {fl.name} */"
                      for fl, off in x_offsets(fields_) if fl.integer)


def par_checks(par: tuple[tunable.Tunable, ...], orders: tuple[tunable.Order, ...], P: str) -> str:
    """The C statements of ``P_params_check``: every entry finite and in its range, then the cross-field orders.

    Parameters
    ----------
    par : tuple of Tunable
        The tunable entries (``design.tunable.table``), with their ranges in their units.
    orders : tuple of Order
        ``design.tunable.orders``: the relations between entries (or an entry and a baked constant),
        the same declarations the parameter file's loader checks.
    P : str
        The C prefix, e.g. "pt3sm".

    Returns
    -------
    str
        One statement per entry (a loop for arrays) and per order that clears ``ok`` on a bad value.
    """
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

    def side(x: str | float) -> str:
        return f"par->{x}" if isinstance(x, str) else c_literal(x)

    for o in orders:
        r = o.relation
        lines.append(f"    ok = ok && ({side(o.lo)} {'<' if r.strict else '<='} {side(o.hi)}); "
                     f"/* {r.lo} {'<' if r.strict else '<='} {r.hi}: {r.why} */")
    return "\n".join(lines)


def par_defaults(par: tuple[tunable.Tunable, ...], values: dict[str, np.ndarray]) -> str:
    """The initialiser of ``P_params_default``: one line per entry, in struct order.

    Parameters
    ----------
    par : tuple of Tunable
        The tunable entries (``design.tunable.table``).
    values : dict of str to numpy.ndarray
        Their values (``design.tunable.values``), each in its entry's unit, matrices column-major.

    Returns
    -------
    str
        The initialiser lines, each commented with the entry's name.

    Raises
    ------
    ValueError
        If a value is not finite (from :func:`c_double`).
    """
    lines = []
    for t in par:
        v = values[t.name]
        body = ", ".join(c_double(float(x)) for x in v)
        lines.append(f"    {body}, /* {t.name} */" if t.size == 1 else f"    {{{body}}}, /* {t.name} */")
    return "\n".join(lines)
