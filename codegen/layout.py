"""The C API's structs as tables of fields, and the kernels split to one argument per field.

:func:`layout` is the one description of ``P_meas``, ``P_ref``, ``P_x``, ``P_params`` and ``P_output``
that the header is rendered from and the ctypes bindings (``codegen.capi``) are built from.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import casadi as ca

from design import control_law, tunable
from design.params import Params

MODE_DOC = (f"{control_law.MODE_PLAN:g} = plan, {control_law.MODE_RECOVERY:g} = recovery law, "
            f"{control_law.MODE_RESTART:g} = recovery after a fallback")


@dataclass(frozen=True)
class Field:
    """One field of a C struct of the API: name, number of entries, unit, meaning, and whether it is an integer.

    An ``integer`` field is a ``uint32_t`` in the struct; the kernels read and write it as a real (exact:
    the values are whole numbers below 2^24), and the wrapper converts at the boundary.
    """

    name: str
    size: int
    unit: str
    doc: str = ""
    integer: bool = False


@dataclass(frozen=True)
class Layout:
    """The structs of one controller's API, in the order the kernels take their arguments."""

    meas: tuple[Field, ...]
    ref: tuple[Field, ...]
    x: tuple[Field, ...]
    par: tuple[Field, ...]
    out: tuple[Field, ...]  # u and the diagnostics; status (uint32_t) follows


def layout(params: Params, kind: str) -> Layout:
    """The API structs of controller ``kind`` for these parameters.

    Parameters
    ----------
    params : Params
        Loaded parameters (the estimator kind decides which tunables exist).
    kind : str
        "proposed" or "ism".

    Returns
    -------
    Layout
        Fields of ``P_meas``, ``P_ref``, ``P_x``, ``P_params`` and ``P_output``.
    """
    cl = control_law
    used = cl.measured_fields(params)
    meas = tuple(Field(n, 1, u if i in used else f"{u}; not read: the {params.estimator.kind} estimator gives it")
                 for i, (n, u) in enumerate(zip(cl.MEAS_NAMES, cl.MEAS_UNITS, strict=True)))
    ref = tuple(Field(n, 1, u) for n, u in zip(cl.REF_NAMES, cl.REF_UNITS, strict=True))
    x: list[Field] = []
    for n, u in zip(cl.STATE_NAMES, cl.STATE_UNITS, strict=True):
        base = re.sub(r"_\d+$", "", n)
        if base != n and x and x[-1].name == base:  # delta_1..3 -> delta[3]
            x[-1] = Field(base, x[-1].size + 1, f"{x[-1].unit}, {u}")
        else:
            x.append(Field(base, 1, u, MODE_DOC if n == "mode" else "", integer=n in cl.STATE_INTEGERS))
    par = tuple(Field(t.name, t.size, t.unit, t.doc) for t in tunable.table(params, kind))
    diag = [(n, u) for n, u in zip(cl.DIAG_NAMES, cl.DIAG_UNITS, strict=True) if n != "status"]
    if cl.DIAG_NAMES[-1] != "status":
        raise ValueError(f"control_law.DIAG_NAMES = {cl.DIAG_NAMES!r}: expected 'status' last")
    out = (Field("u", 1, "V, saturated to [-U_MAX, U_MAX]"), *(Field(n, 1, u) for n, u in diag))
    return Layout(meas=meas, ref=ref, x=tuple(x), par=par, out=out)


def per_field(f: ca.Function, name: str, ins: list[tuple[str, tuple[Field, ...]]],
               outs: list[tuple[str, tuple[Field, ...]]]) -> ca.Function:
    """``f`` with every vector argument split into one argument per struct field.

    The C wrapper then passes a pointer to each field (no packing); the arithmetic is
    the same graph, so the results are those of ``f``.

    Parameters
    ----------
    f : casadi.Function
        The kernel with vector inputs and outputs (e.g. ``Controller.step_p``).
    name : str
        Name of the new Function (its C symbol).
    ins : list of (str, tuple of Field)
        Per input of ``f``, in order: a tag and the struct fields it is split into; the
        arguments are named ``<tag>_<field>``.
    outs : list of (str, tuple of Field)
        The same for the outputs of ``f``.

    Returns
    -------
    casadi.Function
        One argument and one result per field, in the order given.

    Raises
    ------
    RuntimeError
        If an output's size differs from its fields' total.
    """
    syms: list[ca.SX] = []
    names: list[str] = []
    vec: list[ca.SX] = []
    for tag, fields_ in ins:
        parts = [ca.SX.sym(f"{tag}_{fl.name}", fl.size) for fl in fields_]
        syms += parts
        names += [f"{tag}_{fl.name}" for fl in fields_]
        vec.append(ca.vertcat(*parts))
    res: list[ca.SX] = []
    res_names: list[str] = []
    for o, (tag, fields_) in zip(f.call(vec), outs, strict=True):
        off = 0
        for fl in fields_:
            res.append(o[off:off + fl.size])
            res_names.append(f"{tag}_{fl.name}")
            off += fl.size
        if off != o.numel():
            raise RuntimeError(f"{f.name()}: output {tag} has {o.numel()} entries, the struct {off}")
    return ca.Function(name, syms, res, names, res_names)
