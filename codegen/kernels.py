"""The kernels: the controller's Functions, one argument per struct field, written to C by codegen.emit.

Each controller gets four kernels in one ``P_kernel.inc``: ``init``, ``verdict``, ``plan`` (the
normal path's step) and ``full`` (every path), all from ``design.control_law``'s Functions with
run-time parameters. The wrapper (codegen/templates/api.c.in) passes a pointer per struct field and
no work area: the kernels keep their intermediates in locals. The C is the project's own MISRA
C:2012 text (codegen.emit); CasADi's CodeGenerator with :data:`CASADI_OPTIONS` writes the same
Functions for the tests' bit-for-bit cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from codegen import emit
from codegen.c_text import x_offsets
from codegen.layout import Field, Layout, per_field
from design.control_law import Controller

# CasADi's CodeGenerator options of the cross-check build: intermediates in locals (no
# avoid_stack), CasADi's helpers with internal linkage (static_aux).
CASADI_OPTIONS: dict[str, Any] = {
    "with_header": False,
    "casadi_real": "double",
    "casadi_int": emit.INT_TYPE,
    "avoid_stack": False,
    "static_aux": True,
}


@dataclass(frozen=True)
class KernelInfo:
    """Size figures of one CasADi Function as generated."""

    name: str
    n_instructions: int
    n_nodes: int
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int


def _info(f: ca.Function) -> KernelInfo:
    return KernelInfo(f.name(), f.n_instructions(), f.n_nodes(), f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w())


def functions(ctrl: Controller, lay: Layout, prefix: str) -> dict[str, ca.Function]:
    """The four kernels as per-field Functions: "init", "verdict", "plan", "full".

    Parameters
    ----------
    ctrl : Controller
        ``design.control_law.build(params, kind)``.
    lay : Layout
        The API's structs (``codegen.layout.layout``): how every vector argument splits.
    prefix : str
        Prefix of the Functions' names (``P_cs``): ``P_cs_init``, ``_verdict``, ``_plan``, ``_full``.

    Returns
    -------
    dict of str to casadi.Function
        In the order the kernel source holds them.
    """
    state_in = [("x", lay.x), ("m", lay.meas), ("r", lay.ref), ("p", lay.par)]
    step_out = [("u", (Field("u", 1, "V"),)), ("xn", lay.x), ("d", (*lay.out[1:], Field("status", 1, "1")))]
    return {
        "init": per_field(ctrl.init_p, f"{prefix}_init", [("t", (Field("t_F", 1, "s"),)), ("m", lay.meas),
                                                          ("r", lay.ref), ("p", lay.par)],
                          [("x", lay.x), ("status", (Field("status", 1, "1"),))]),
        "verdict": per_field(ctrl.verdict_p, f"{prefix}_verdict", state_in, [("normal", (Field("normal", 1, "1"),))]),
        "plan": per_field(ctrl.plan_p, f"{prefix}_plan", state_in, step_out),
        "full": per_field(ctrl.step_p, f"{prefix}_full", state_in, step_out),
    }


def _reads(c: str, fields_: tuple[Field, ...]) -> list[tuple[str, ...]]:
    """Per field of a struct pointer ``c``, the C rvalue of each entry."""
    return [tuple(f"{c}->{fl.name}[{j}]" for j in range(fl.size)) if fl.size > 1 else (f"{c}->{fl.name}",)
            for fl in fields_]


def bindings(lay: Layout, P: str) -> dict[str, emit.Binding]:
    """The kernels' C interfaces: struct pointers of the API (``P.h``) instead of one pointer per field.

    The state's real fields are read from ``x``, its integers from ``xi`` (the wrapper's real copies, in
    field order); the new state is written to ``xn`` (``P_NX`` reals, ``STATE_NAMES`` order), u and the
    diagnostics to ``out``, the status sum to ``status``.

    Parameters
    ----------
    lay : Layout
        The API's structs.
    P : str
        The C prefix of the API's types, e.g. "pt3sm".

    Returns
    -------
    dict of str to codegen.emit.Binding
        "init", "verdict", "plan", "full".
    """
    R = f"{P}_real"
    ints = [fl for fl in lay.x if fl.integer]
    x_in = [(f"xi[{ints.index(fl)}]",) if fl.integer else _reads("x", (fl,))[0] for fl in lay.x]
    common = [*x_in, *_reads("m", lay.meas), *_reads("r", lay.ref), *_reads("p", lay.par)]
    xn = [tuple(f"xn[{off + j}]" for j in range(fl.size)) for fl, off in x_offsets(lay.x)]
    out = [("out->u",), *xn, *((f"out->{fl.name}",) for fl in lay.out[1:]), ("*status",)]
    state_in = (f"const {P}_x *x, const {R} *xi, const {P}_meas *m, const {P}_ref *r, const {P}_params *p",
                ("x", "xi", "m", "r", "p"))
    step = emit.Binding(f"{state_in[0]}, {P}_output *out, {R} *xn, {R} *status",
                        (*state_in[1], "out", "xn", "status"), tuple(common), tuple(out))
    return {
        "init": emit.Binding(f"{R} t_F, const {P}_meas *m, const {P}_ref *r, const {P}_params *p, {R} *xn, "
                             f"{R} *status", ("t_F", "m", "r", "p", "xn", "status"),
                             (("t_F",), *common[len(lay.x):]), (*xn, ("*status",))),
        "verdict": emit.Binding(f"{state_in[0]}, {R} *normal", (*state_in[1], "normal"), tuple(common),
                                (("*normal",),)),
        "plan": step,
        "full": step,
    }


def generate(ctrl: Controller, lay: Layout, prefix: str, real: str, api: str) -> tuple[str, dict[str, KernelInfo]]:
    """The kernel source of one controller and each kernel's figures.

    Parameters
    ----------
    ctrl : Controller
        ``design.control_law.build(params, kind)``.
    lay : Layout
        The API's structs (``codegen.layout.layout``).
    prefix : str
        C prefix of the kernels' symbols (``P_cs``): ``P_cs_init``, ``_verdict``, ``_plan``, ``_full``.
    real : str
        The real type: "double" or "float".
    api : str
        The C prefix of the API's types (``P``): the kernels take ``P_x``, ``P_meas``, ... (:func:`bindings`).

    Returns
    -------
    tuple of str and dict of str to KernelInfo
        The source (codegen.emit.kernel_source), and "init", "verdict", "plan", "full" -> figures.
    """
    fns = functions(ctrl, lay, prefix)
    return emit.kernel_source(fns, prefix, real, bindings(lay, api)), {n: _info(f) for n, f in fns.items()}
