"""The CasADi side of the generator: the controller's Functions, one argument per struct field, to C.

Each controller gets four kernels in one ``P_kernel.inc``: ``init``, ``verdict``, ``plan`` (the
normal path's step) and ``full`` (every path), all from ``design.control_law``'s Functions with
run-time parameters. The wrapper (codegen/templates/api.c.in) passes a pointer per struct field and
no work area: the kernels keep their intermediates in locals, which this module checks.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import casadi as ca

from codegen.layout import Field, Layout, per_field
from design.control_law import Controller

# CasADi options. The kernels' intermediates are locals (no avoid_stack): the compiler keeps
# them in registers, and no work area persists in P_state; static_aux: CasADi's helpers
# (casadi_fmin, ...) get internal linkage.
CASADI_OPTIONS: dict[str, Any] = {
    "with_header": False,  # the kernel is private to the wrapper; P.h is the header
    "casadi_real": "double",
    "casadi_int": "long long int",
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


def _kernel_work(code: str, name: str) -> tuple[int, int, int, int]:
    """The (sz_arg, sz_res, sz_iw, sz_w) the generated code itself reports."""
    m = re.search(
        rf"int {name}_work\(.*?\*sz_arg = (\d+);.*?\*sz_res = (\d+);.*?\*sz_iw = (\d+);.*?\*sz_w = (\d+);",
        code, flags=re.S)
    if m is None:
        raise RuntimeError(f"{name}_work: not found in the CasADi output; has the CasADi version changed?")
    a, r, iw, w = (int(g) for g in m.groups())
    return a, r, iw, w


def generate(ctrl: Controller, lay: Layout, file_name: str, prefix: str,
             real: str) -> tuple[str, dict[str, KernelInfo]]:
    """The kernel source of one controller and each kernel's figures.

    Parameters
    ----------
    ctrl : Controller
        ``design.control_law.build(params, kind)``.
    lay : Layout
        The API's structs (``codegen.layout.layout``): how every vector argument splits.
    file_name : str
        Name CasADi writes into the source (``P_kernel.inc``).
    prefix : str
        C prefix of the kernels' symbols (``P_cs``): ``P_cs_init``, ``_verdict``, ``_plan``, ``_full``.
    real : str
        ``casadi_real``: "double" or "float".

    Returns
    -------
    tuple of str and dict of str to KernelInfo
        The source, and "init", "verdict", "plan", "full" -> figures.

    Raises
    ------
    RuntimeError
        The generated code asks for a work area (the wrapper passes none).
    """
    state_in = [("x", lay.x), ("m", lay.meas), ("r", lay.ref), ("p", lay.par)]
    step_out = [("u", (Field("u", 1, "V"),)), ("xn", lay.x), ("d", (*lay.out[1:], Field("status", 1, "1")))]
    fns = {
        "init": per_field(ctrl.init_p, f"{prefix}_init", [("t", (Field("t_F", 1, "s"),)), ("m", lay.meas),
                                                          ("r", lay.ref), ("p", lay.par)],
                          [("x", lay.x), ("status", (Field("status", 1, "1"),))]),
        "verdict": per_field(ctrl.verdict_p, f"{prefix}_verdict", state_in, [("normal", (Field("normal", 1, "1"),))]),
        "plan": per_field(ctrl.plan_p, f"{prefix}_plan", state_in, step_out),
        "full": per_field(ctrl.step_p, f"{prefix}_full", state_in, step_out),
    }
    gen = ca.CodeGenerator(file_name, {**CASADI_OPTIONS, "casadi_real": real, "prefix": f"{prefix}_"})
    for f in fns.values():
        gen.add(f)
    kernel = gen.dump()
    infos = {n: _info(f) for n, f in fns.items()}
    for info in infos.values():
        a, r, iw, w = _kernel_work(kernel, info.name)
        if a > info.sz_arg or r > info.sz_res or iw or w:
            raise RuntimeError(f"{info.name}: generated code needs work (arg {a}, res {r}, iw {iw}, w {w}); "
                               "the wrapper passes none")
    return kernel, infos
