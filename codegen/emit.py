"""The project's own C emitter: MISRA C:2012 kernels written from the SX algorithm of CasADi Functions.

:func:`kernel_source` walks each Function's algorithm with CasADi's instruction API
(``n_instructions``, ``instruction_id``, ``instruction_input``, ``instruction_output``,
``instruction_constant``) and writes one C function per kernel, one statement per instruction, in
the algorithm's order and with the C operation CasADi's CodeGenerator writes for it. The results
are then those of CasADi's generated C to the last bit (a NaN's sign and payload aside, which the
compiler picks for either), with the same floating-point operations; what changes is the C
around them:

- a comparison or logic result is a ``bool`` (essentially Boolean, MISRA 10.3), and a real read as
  a truth value is tested with ``!= 0.0`` (14.4), which is C's own test of a real, NaN included.
  Where it is read as a real (a select's condition, a status sum, the verdict output) it is also
  stored as ``b ? 1.0 : 0.0``: the 0 or 1 CasADi's int-to-real conversion gives;
- pointers are tested against ``NULL`` (11.9), every ``if`` has braces (15.6), one ``return`` at
  the end (15.5), one declaration per local, each initialised where it is declared (12.3, 9.1);
- the unused parameters of CasADi's evaluation signature are cast to void (2.7);
- no metadata queries (``_work``, ``_name_in``, ``_sparsity_*``, ...): the wrapper calls the four
  kernels only.

The C operations, op by op, are those of CasADi's generated text: ``casadi_fabs`` calls ``fabs``;
``casadi_fmin`` and ``casadi_fmax`` call ``fmin`` and ``fmax``, here written inline with the same result
(a NaN operand ignored, equal operands giving the second, as glibc's x86-64 ``minsd``/``maxsd``);
``casadi_sq(x)`` is ``x*x``; ``(2.*x)`` is twice; ``casadi_sign`` is ``x<0 ? -1 : x>0 ? 1 : x``;
``floor`` and ``sqrt`` are libm's; the float build's are the ``f`` twins, as codegen.single rewrites
CasADi's.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca

REALS = ("double", "float")
INT_TYPE = "long long int"  # casadi_int, as codegen.kernels.CASADI_OPTIONS has it
EXPORT = "CASADI_SYMBOL_EXPORT"  # the wrapper defines it as `static inline` before the include
# Float limits, as codegen.single's literal rewrite has them (not imported: single imports generate).
FLT_MAX = 3.4028234663852886e38
FLT_MIN = 1.1754943508222875e-38
FLT_MAX_LITERAL = "3.40282347e+38f"
_COMMENT_WIDTH = 110


@dataclass(frozen=True)
class _Real:
    """How one real type is spelled: literal suffix and libm name suffix."""

    name: str
    suffix: str

    def lit(self, text: str) -> str:
        return text + self.suffix

    def fn(self, name: str) -> str:
        return name + self.suffix  # C99 <math.h>: fabs / fabsf, ...


@dataclass(frozen=True)
class Binding:
    """A kernel's C interface in place of CasADi's ``arg``/``res`` arrays: its parameters and, per input and
    output of the Function and per nonzero, the C expression read or assigned.

    Reading a struct field directly saves the wrapper a pointer per field and the kernel a NULL test and
    an indirection per read.
    """

    params: str  # the C parameter list, e.g. "const pt3sm_x *x, pt3sm_real *xn"
    names: tuple[str, ...]  # its parameters' names: those the algorithm never reads are cast to void
    inputs: tuple[tuple[str, ...], ...]  # input i, nonzero j -> an rvalue ("x->delta[1]")
    outputs: tuple[tuple[str, ...], ...]  # output i, nonzero j -> an lvalue ("xn[1]")


# Op -> (operand roles, result, C expression). A role "r" reads the operand as a real (a<i>), "t" as a
# truth value: a bool b<i> when a comparison or logic op made it, else (a<i> != 0.0), which is C's own
# test of a real (CasADi's !x, x&&y, c?x:0), NaN included; "s", a select's condition, as "t" or as
# (a<i> != 0.0) of the bool's real copy (SELECTS_ON_REAL_UP_TO). The result "a" is a real, "b" a bool.
# {0}, {1}: the operands; {z}, {o}, {t}: 0, 1, 2 in the real type; {fabs} ...: libm in the real type.
_OPS: dict[int, tuple[tuple[str, ...], str, str]] = {
    ca.OP_ADD: (("r", "r"), "a", "{0} + {1}"),
    ca.OP_SUB: (("r", "r"), "a", "{0} - {1}"),
    ca.OP_MUL: (("r", "r"), "a", "{0} * {1}"),
    ca.OP_DIV: (("r", "r"), "a", "{0} / {1}"),
    ca.OP_NEG: (("r",), "a", "-{0}"),
    ca.OP_TWICE: (("r",), "a", "{t} * {0}"),  # CasADi: (2.*x)
    ca.OP_SQ: (("r",), "a", "{0} * {0}"),  # CasADi: casadi_sq(x) { return x*x; }
    ca.OP_FABS: (("r",), "a", "{fabs}({0})"),  # CasADi: casadi_fabs -> fabs
    ca.OP_SQRT: (("r",), "a", "{sqrt}({0})"),
    ca.OP_FLOOR: (("r",), "a", "{floor}({0})"),
    # CasADi: casadi_fmin -> fmin. Written inline with glibc's x86-64 result (C99 7.12.12: a NaN operand is
    # ignored; minsd/maxsd: the second operand when equal, so fmin(-0, +0) = +0): a libm call spills every
    # live register, 13 times in a normal-path step.
    ca.OP_FMIN: (("r", "r"), "a", "(isnan({1}) != 0) ? {0} : (({0} < {1}) ? {0} : {1})"),
    ca.OP_FMAX: (("r", "r"), "a", "(isnan({1}) != 0) ? {0} : (({0} > {1}) ? {0} : {1})"),
    # CasADi: casadi_sign(x) { return x<0 ? -1 : x>0 ? 1 : x; } (keeps 0, -0 and NaN)
    ca.OP_SIGN: (("r",), "a", "({0} < {z}) ? -{o} : (({0} > {z}) ? {o} : {0})"),
    # CasADi: (c?x:0); its condition has the role "s": see SELECTS_ON_REAL_UP_TO.
    ca.OP_IF_ELSE_ZERO: (("s", "r"), "a", "{0} ? {1} : {z}"),
    ca.OP_LT: (("r", "r"), "b", "({0} < {1})"),
    ca.OP_LE: (("r", "r"), "b", "({0} <= {1})"),
    ca.OP_NOT: (("t",), "b", "(!{0})"),
    ca.OP_AND: (("t", "t"), "b", "({0} && {1})"),
    ca.OP_OR: (("t", "t"), "b", "({0} || {1})"),
}
# Where a select reads its condition as a real 0/1, (a<i> != 0.0) ? x : 0.0, as CasADi's does: gcc makes
# it branch-free (cmpneqsd, andpd) for the price of the 0/1; on the bool it branches. Branch-free pays in
# a kernel with few selects, whose conditions change from sample to sample (the normal path's step);
# with many (init, the full step: the guard and mode cascade, the same on most samples) the predicted
# branches are faster. Measured in the wrapper's step, gcc and clang (harness.bench_kernels).
SELECTS_ON_REAL_UP_TO = 0.05  # selects per instruction
_MATH = ("fabs", "sqrt", "floor")
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def supported_ops() -> frozenset[int]:
    """The CasADi op codes :func:`kernel_source` writes (besides OP_CONST, OP_INPUT and OP_OUTPUT).

    Returns
    -------
    frozenset of int
        ``casadi.OP_*`` values.
    """
    return frozenset(_OPS)


def op_name(op: int) -> str:
    """The ``casadi.OP_*`` name of an op code.

    Parameters
    ----------
    op : int
        An op code (``Function.instruction_id``).

    Returns
    -------
    str
        E.g. ``"OP_FMIN"``; ``"op <n>"`` when CasADi has no such name.
    """
    return _OP_NAMES.get(op, f"op {op}")


def literal(v: float, real: str = "double") -> str:
    """A real literal with CasADi's text for ``v``, so the compiler gives the same bits.

    CasADi prints an integer value as ``<int>.`` and any other as ``%.16e`` (17 significant digits:
    round trip in double). A float build reads the same decimal text with an ``f`` suffix, which
    rounds it once, to float, as CasADi's float code (codegen.single) does; a value beyond FLT_MAX
    becomes FLT_MAX there, as in codegen.single.

    Parameters
    ----------
    v : float
        The constant.
    real : str
        "double" or "float".

    Returns
    -------
    str
        E.g. ``2.0``, ``-100909.0``, ``5.0000000000000000e-01``; ``f``-suffixed for float.
        ``-0.0`` is written ``0.0``, as CasADi writes it.

    Raises
    ------
    ValueError
        For NaN or Inf (CasADi's ``casadi_nan``/``casadi_inf`` helpers are not supported), or in
        float for a nonzero value below the smallest normal float.
    """
    if real not in REALS:
        raise ValueError(f"real = {real!r}: allowed values are {list(REALS)}")
    if not math.isfinite(v):
        raise ValueError(f"constant {v!r}: NaN and Inf constants are not supported")
    sfx = "f" if real == "float" else ""
    if real == "float":
        if v != 0.0 and abs(v) < FLT_MIN:
            raise ValueError(f"constant {v!r}: below the smallest normal float, would lose precision")
        if abs(v) > FLT_MAX:
            # why: only the guard's "is finite" bound is beyond float; |x| <= FLT_MAX is the same test
            return FLT_MAX_LITERAL if v > 0 else "-" + FLT_MAX_LITERAL
    # CasADi: casadi_int v_int = (casadi_int)v; if ((double)v_int == v) print v_int "." (x86: a
    # value outside the 64-bit range converts to INT64_MIN, which equals only -2^63)
    if -(2.0**63) <= v < 2.0**63 and v == float(int(v)):
        return f"{int(v)}.0{sfx}"
    return f"{v:.16e}{sfx}"


def _wrap_comment(head: str, items: list[str], indent: str = " * ") -> list[str]:
    lines, cur = [], head
    for it in items:
        if len(cur) + len(it) + 2 > _COMMENT_WIDTH:
            lines.append(cur.rstrip())
            cur = indent
        cur += it + ", "
    lines.append(cur.rstrip(", ").rstrip())
    return lines


def _signature(symbol: str) -> str:
    return (f"{EXPORT} int {symbol}(const casadi_real** arg, casadi_real** res, casadi_int* iw, "
            "casadi_real* w, int mem)")


def _reads_real(role: str, maker: int | None, select_on_real: bool) -> bool:
    """Whether an operand of ``role`` whose value the op ``maker`` made (None: not a bool op) is read as a real."""
    return role == "r" or (role == "s" and (maker is None or select_on_real))


def _real_uses(f: ca.Function, select_on_real: bool) -> set[int]:
    """The instructions with a bool result that is also read as a real (arithmetic, an output, a select)."""
    made_by: dict[int, int] = {}  # slot -> the bool instruction that wrote it last
    out: set[int] = set()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == ca.OP_OUTPUT:
            reads = [(f.instruction_input(k)[0], "r")]
        elif op in _OPS:
            reads = list(zip(f.instruction_input(k), _OPS[op][0], strict=False))
        else:
            reads = []
        out.update(made_by[s] for s, role in reads
                   if s in made_by and _reads_real(role, f.instruction_id(made_by[s]), select_on_real))
        if op != ca.OP_OUTPUT:
            (o,) = f.instruction_output(k)
            made_by.pop(o, None)
            if op in _OPS and _OPS[op][1] == "b":
                made_by[o] = k
    return out


def function_source(f: ca.Function, symbol: str, real: str = "double", binding: Binding | None = None) -> str:
    """The C definition of one kernel: ``f``'s algorithm as the body of ``symbol``.

    Parameters
    ----------
    f : casadi.Function
        An SX Function (``f.is_a("SXFunction")``) without free variables.
    symbol : str
        The C name, e.g. ``pt3sm_cs_plan``.
    real : str
        "double" or "float": the literals' suffix and the libm names (``fabs`` or ``fabsf``).
    binding : Binding, optional
        The kernel's own C interface. Default: CasADi's evaluation signature.

    Returns
    -------
    str
        ``CASADI_SYMBOL_EXPORT int symbol(const casadi_real** arg, casadi_real** res, casadi_int* iw,
        casadi_real* w, int mem) { ... }``, returning 0, with a comment naming its arguments; with a
        ``binding``, ``CASADI_SYMBOL_EXPORT void symbol(<binding.params>) { ... }``.

    Raises
    ------
    ValueError
        If ``f`` is not an SX Function, or for an op other than OP_CONST, OP_INPUT, OP_OUTPUT and
        :func:`supported_ops` (the message names the op and the instruction).
    """
    if real not in REALS:
        raise ValueError(f"real = {real!r}: allowed values are {list(REALS)}")
    if not f.is_a("SXFunction"):
        raise ValueError(f"{f.name()}: not an SX Function ({f.class_name()}); only SX algorithms are emitted")
    if binding is not None and ([len(v) for v in binding.inputs] != [f.nnz_in(i) for i in range(f.n_in())]
                                or [len(v) for v in binding.outputs] != [f.nnz_out(i) for i in range(f.n_out())]):
        raise ValueError(f"{f.name()}: the binding's inputs/outputs do not match the Function's nonzeros")
    r = _Real(real, "f" if real == "float" else "")
    names = {"z": r.lit("0.0"), "o": r.lit("1.0"), "t": r.lit("2.0"), **{m: r.fn(m) for m in _MATH}}
    ins = [("" if binding else f"arg[{i}] ") + f.name_in(i) + (f"[{f.nnz_in(i)}]" if f.nnz_in(i) != 1 else "")
           for i in range(f.n_in())]
    outs = [("" if binding else f"res[{i}] ") + f.name_out(i) + (f"[{f.nnz_out(i)}]" if f.nnz_out(i) != 1 else "")
            for i in range(f.n_out())]
    n = f.n_instructions()
    counts = Counter(f.instruction_id(k) for k in range(n))
    select_on_real = counts[ca.OP_IF_ELSE_ZERO] <= SELECTS_ON_REAL_UP_TO * n
    real_uses = _real_uses(f, select_on_real)
    head = [f"/* {symbol}: the SX algorithm of CasADi Function {f.name()!r}, {n} instructions",
            f" * ({counts[ca.OP_INPUT]} reads, {counts[ca.OP_OUTPUT]} writes); its {f.sz_w()} work slots are the "
            "locals a<i> (real) and b<i> (bool, a",
            f" * comparison or logic result; {len(real_uses)} of them also as a real, 0 or 1)."]
    head += _wrap_comment(" * In:  ", ins) + _wrap_comment(" * Out: ", outs)
    head.append(" */")
    body = (["    (void)iw; /* CasADi's evaluation signature: an SX kernel uses no work area and no memory */",
             "    (void)w;", "    (void)mem;"] if binding is None else [])
    declared: set[str] = set()
    maker: dict[int, int | None] = {}  # slot -> the bool op that made its current value (None: a real)

    def store(var: str, expr: str) -> str:
        # why declare at the first write: every local is initialised where it appears, no dead store
        if var in declared:
            return f"    {var} = {expr};"
        declared.add(var)
        return f"    {'bool' if var[0] == 'b' else 'casadi_real'} {var} = {expr};"

    def operand(slot: int, role: str) -> str:
        if role == "r":
            return f"a{slot}"  # a bool's real copy exists: _real_uses
        if maker[slot] is not None and not _reads_real(role, maker[slot], select_on_real):
            return f"b{slot}"
        return f"(a{slot} != {names['z']})"

    for k in range(n):
        op = f.instruction_id(k)
        if op == ca.OP_CONST:
            (o,) = f.instruction_output(k)
            body.append(store(f"a{o}", literal(f.instruction_constant(k), real)))
        elif op == ca.OP_INPUT:
            (o,) = f.instruction_output(k)
            i, j = f.instruction_input(k)
            body.append(store(f"a{o}", f"(arg[{i}] != NULL) ? arg[{i}][{j}] : {names['z']}" if binding is None
                              else binding.inputs[i][j]))
        elif op == ca.OP_OUTPUT:
            (s,) = f.instruction_input(k)
            i, j = f.instruction_output(k)
            body += ([f"    if (res[{i}] != NULL) {{", f"        res[{i}][{j}] = a{s};", "    }"] if binding is None
                     else [f"    {binding.outputs[i][j]} = a{s};"])
            continue
        elif op in _OPS:
            roles, result, text = _OPS[op]
            deps = f.instruction_input(k)
            (o,) = f.instruction_output(k)
            expr = text.format(*(operand(d, r_) for d, r_ in zip(deps, roles, strict=False)), **names)
            body.append(store(f"{result}{o}", expr))
            if k in real_uses:  # CasADi stores every comparison as a real: the same 0 or 1, where it is read so
                body.append(store(f"a{o}", f"b{o} ? {names['o']} : {names['z']}"))
        else:
            raise ValueError(f"{f.name()}: instruction {k}: {op_name(op)} ({op}) is not supported by "
                             f"codegen.emit (supported: {sorted(op_name(o) for o in _OPS)})")
        maker[o] = op if op in _OPS and _OPS[op][1] == "b" else None
    if binding is not None:
        used = {m for line in body for m in re.findall(r"[A-Za-z_]\w*", line)}
        unused = [f"    (void){n}; /* not read by this kernel */" for n in binding.names if n not in used]
        return "\n".join([*head, f"{EXPORT} void {symbol}({binding.params})", "{", *unused, *body, "}", ""])
    return "\n".join([*head, _signature(symbol), "{", *body, "    return 0;", "}", ""])


def kernel_source(fns: Mapping[str, ca.Function], prefix: str, real: str = "double",
                  bindings: Mapping[str, Binding] | None = None) -> str:
    """The C source of a controller's kernels: one MISRA C:2012 function per SX Function.

    The drop-in replacement of CasADi's CodeGenerator output in ``P_kernel.inc``
    (codegen.kernels.generate): the same entry points with the same signature, so the wrapper
    (codegen/templates/api.c.in) calls them unchanged, and the same results to the last bit.

    Parameters
    ----------
    fns : mapping of str to casadi.Function
        Kernel name -> SX Function, e.g. ``{"init": ..., "verdict": ..., "plan": ..., "full": ...}``
        as codegen.kernels.generate builds them with codegen.layout.per_field. Emitted in this order.
    prefix : str
        C prefix of the entry points: kernel ``name`` becomes ``<prefix>_<name>`` (``P_cs`` gives
        ``P_cs_init``, ...). The Functions' own names appear in the comments only.
    real : str, optional
        ``casadi_real``: "double" (default) or "float". The float text is final (``f`` literals,
        ``fabsf``, ...): codegen.single.to_float_source leaves it unchanged.
    bindings : mapping of str to Binding, optional
        Per kernel name, its own C interface (:class:`Binding`); default: CasADi's signature for all.

    Returns
    -------
    str
        C text, not a translation unit of its own: it includes ``<math.h>``, ``<stdbool.h>`` and
        ``<stddef.h>``, defines ``casadi_real`` (``real``), ``casadi_int`` (``long long int``) and
        ``CASADI_SYMBOL_EXPORT`` (``static``) unless already defined, then per kernel
        ``CASADI_SYMBOL_EXPORT int <prefix>_<name>(const casadi_real** arg, casadi_real** res,
        casadi_int* iw, casadi_real* w, int mem)``. Each reads ``arg[i][j]`` (0 for a NULL
        ``arg[i]``), writes ``res[i][j]`` (skipped for a NULL ``res[i]``), ignores ``iw``, ``w`` and
        ``mem`` (NULL/0 are fine: no work area) and returns 0.

    Raises
    ------
    ValueError
        For an unknown ``real``, an empty ``fns``, a non-SX Function or an unsupported op
        (:func:`function_source`), or a constant that cannot be written (:func:`literal`).
    """
    if real not in REALS:
        raise ValueError(f"real = {real!r}: allowed values are {list(REALS)}")
    if not fns:
        raise ValueError("fns: no kernel to emit")
    lines = [
        f"/* Kernels {', '.join(f'{prefix}_{n}' for n in fns)}: written by codegen/emit.py from the SX",
        " * algorithm of each CasADi Function, one statement per instruction in the algorithm's order, with",
        " * the C operations of CasADi's generated code (the same results to the last bit). */",
        "#include <math.h>",
        "#include <stdbool.h>",
        "#include <stddef.h>",
        "",
        "#ifndef casadi_real",
        f"#define casadi_real {real}",
        "#endif",
        "#ifndef casadi_int",
        f"#define casadi_int {INT_TYPE}",
        "#endif",
        f"#ifndef {EXPORT}",
        f"#define {EXPORT} static",
        "#endif",
        "",
    ]
    parts = [function_source(f, f"{prefix}_{name}", real, None if bindings is None else bindings[name])
             for name, f in fns.items()]
    return "\n".join(lines) + "\n" + "\n".join(parts)
