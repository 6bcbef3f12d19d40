"""Exact-rational zero test: is a CasADi SX expression identically zero as a rational function?

The relative degree (:mod:`design.lie_derivative`) and the normal form (:mod:`design.normal_form`)
rest on deciding :math:`L_g L_f^k h \\equiv 0`. Floating-point evaluation cannot decide that
(a tiny value may be rounding, or a true nonzero); :func:`zero_test` folds the expression with
``ca.simplify`` and otherwise runs its SX algorithm in exact rational arithmetic at random integer
points, so "not zero" is always a proof and "zero" is wrong with a stated probability
(Schwartz-Zippel; the references are listed at :func:`zero_test`). The answers are dimensionless:
only the zero set of the expression matters, not its unit.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca


def _op_names() -> dict[int, str]:
    """CasADi op codes to readable names ('sqrt', 'if_else_zero', ...) for error messages."""
    return {getattr(ca, n): n[3:].lower() for n in dir(ca) if n.startswith("OP_") and isinstance(getattr(ca, n), int)}


MAX_EXPONENT = 1024  # |n| allowed in pow/constpow: exact powers beyond this grow too large to evaluate
MAX_REDRAWS = 32  # consecutive division-by-zero draws before the expression is declared undefined


@dataclass(frozen=True)
class ZeroTest:
    """Outcome of :func:`zero_test`.

    All attributes are dimensionless.

    Attributes
    ----------
    zero : bool
        True when the expression is reported identically zero.
    method : str
        ``"symbolic"`` (``ca.simplify`` folded it to the constant 0: certain) or
        ``"exact"`` (exact rational evaluation at random points).
    points : int
        Number of random points evaluated exactly (0 for ``"symbolic"``).
    p_false_zero : float
        Upper bound on the probability that ``zero`` is True although the
        expression is not identically zero; 0.0 whenever the answer is certain (every
        ``zero=False``, and ``"symbolic"``).
    degree : int
        Bound on the total degree of the numerator polynomial, maximum over the
        entries (0 for ``"symbolic"``).
    sample_bits : int
        log2 of the size of the integer set each coordinate is drawn from.
    redraws : int
        Points discarded because an exact division hit zero.
    """

    zero: bool
    method: str
    points: int
    p_false_zero: float
    degree: int
    sample_bits: int
    redraws: int


def zero_test(expr: ca.SX | ca.DM | float, x: ca.SX | None = None, *, points: int = 8, seed: int = 0,
              bits: int = 32) -> ZeroTest:
    """Decide whether ``expr`` is identically zero as a rational function; never misses a true zero.

    Two steps:

    1. ``ca.simplify``; if the result is the constant 0 (or has no structural
       nonzeros) the expression is zero, with certainty.
    2. Otherwise the CasADi SX algorithm of ``expr`` is run instruction by
       instruction in exact rational arithmetic (``fractions.Fraction``; every
       double constant is taken as the exact rational it stores) at ``points``
       independent random integer points. A point where some division hits an
       exact zero is discarded and redrawn.

    Exact evaluation is what makes the answers one-sided. If ``expr`` is
    identically zero, every successful exact evaluation gives exactly 0, so the
    test never reports "not zero" for a true zero. A nonzero exact value at any
    point *proves* that ``expr`` is not identically zero (``zero=False`` is always
    certain). The only possible error is reporting zero for a nonzero expression,
    with probability at most ``p_false_zero``:

    Each entry is a rational function P/Q. Degrees are bounded by counting
    through the algorithm, numerator and denominator separately:
    ``deg(a b) = (p_a + p_b, q_a + q_b)``, ``deg(a / b) = (p_a + q_b, q_a + p_b)``,
    ``deg(a +- b) = (max(p_a + q_b, p_b + q_a), q_a + q_b)``, ``deg(a^n) = n deg a``
    (numerator and denominator swapped for n < 0).
    By Schwartz-Zippel, a nonzero polynomial of total degree p vanishes at a point
    drawn uniformly from :math:`S^n` with probability at most :math:`p/|S|`. Redrawing on a
    division by zero conditions on an event of probability at least
    :math:`1 - D/|S|`, D the summed numerator degrees of all divisors, so per point the
    bound is :math:`p/(|S| - D)` and over k independent points
    :math:`(p/(|S| - D))^k`. :math:`|S|` is :math:`2^{bits}` times the smallest power of
    two >= max(1, p + D), so the per-point bound stays below about
    :math:`2^{1-bits}` whatever the degree.

    The probability is over the draw of the points: the fixed ``seed`` makes the
    answer reproducible, and the bound holds for any expression chosen without
    reference to the seed.

    Parameters
    ----------
    expr : casadi.SX, casadi.DM or float
        Scalar or matrix expression, in any unit (only whether it vanishes matters); a matrix
        is zero iff every entry is.
    x : casadi.SX, optional
        Symbols the expression is a function of (must be purely symbolic), in any unit. Free
        symbols of ``expr`` not in ``x`` (e.g. a sign parameter) are drawn at
        random too: "identically zero" means zero for every value of every symbol.
        Default: the free symbols of ``expr`` (``ca.symvar``).
    points : int
        Number k of independent random points (>= 1), dimensionless.
    seed : int
        Seed of the point generator (deterministic).
    bits : int
        At least :math:`2^{bits}` integers per coordinate (bits, dimensionless).

    Returns
    -------
    ZeroTest
        The answer with its method, the points used and the bound ``p_false_zero`` (dimensionless).

    Raises
    ------
    ValueError
        If step 1 does not fold ``expr`` and its algorithm uses an op outside
        const, input, output, add, sub, mul, div, neg, inv, sq, twice, assign and
        pow/constpow with a constant integer exponent of magnitude <= MAX_EXPONENT
        (sqrt, sin, fabs, if_else, comparisons, ...: the result would not be a
        rational function, and floats would lose the one-sided guarantee); if a
        constant is inf or nan; or if MAX_REDRAWS consecutive points divide by
        zero (the expression divides by an identically zero denominator; wrong
        only with probability :math:`(D/|S|)^{MAX\\_REDRAWS}`).

    References
    ----------
    .. [1] J. T. Schwartz, "Fast probabilistic algorithms for verification of
       polynomial identities", J. ACM 27(4):701-717, 1980.
    .. [2] R. Zippel, "Probabilistic algorithms for sparse polynomials", Proc.
       EUROSAM '79, LNCS 72, pp. 216-226, Springer, 1979.
    """
    if points < 1:
        raise ValueError(f"points = {points}: allowed range is points >= 1")
    if bits < 1:
        raise ValueError(f"bits = {bits}: allowed range is bits >= 1")
    e = ca.SX(expr)
    s = ca.simplify(e)
    if s.nnz() == 0 or s.is_zero():
        return ZeroTest(zero=True, method="symbolic", points=0, p_false_zero=0.0, degree=0, sample_bits=0,
                        redraws=0)
    if x is None:
        syms = ca.symvar(e)
    else:
        x = ca.SX(x)
        if not x.is_valid_input():
            raise ValueError("zero_test: x must be purely symbolic")
        syms = ca.symvar(ca.veccat(x, ca.vec(e)))
    # The unsimplified expression: the exact step must not rely on simplify beyond "folded to 0".
    fn = ca.Function("zero_test", [ca.vertcat(*syms)], [e])
    prog = _Program(fn)
    # Enlarge S with the degree so that p/(|S| - D) stays ~2^-bits (Python ints: any size).
    scale = 1 << (max(1, prog.degree + prog.div_degree) - 1).bit_length()
    size = (1 << bits) * scale
    half = size // 2
    rng = random.Random(seed)
    n_in = len(syms)
    redraws = 0
    for k in range(points):
        for _ in range(MAX_REDRAWS):
            pt = [Fraction(rng.randrange(-half, size - half)) for _ in range(n_in)]
            vals = prog.run(pt)
            if vals is not None:
                break
            redraws += 1
        else:
            raise ValueError(f"zero_test: division by zero at {MAX_REDRAWS} consecutive random points; "
                             "the expression divides by an identically zero denominator")
        if any(v != 0 for v in vals):
            # An exact nonzero value: a proof, not an estimate.
            return ZeroTest(zero=False, method="exact", points=k + 1, p_false_zero=0.0, degree=prog.degree,
                            sample_bits=size.bit_length() - 1, redraws=redraws)
    # Worst entry bounds the matrix: a nonzero matrix has a nonzero entry, which must vanish at all k points.
    per_point = Fraction(prog.degree, size - prog.div_degree)
    return ZeroTest(zero=True, method="exact", points=points, p_false_zero=float(min(Fraction(1), per_point) ** points),
                    degree=prog.degree, sample_bits=size.bit_length() - 1, redraws=redraws)


class _Program:
    """An SX Function's algorithm, checked for rational ops, with its degree bounds.

    ``degree`` bounds the numerator degree of every output nonzero; ``div_degree``
    is D, the summed numerator degrees of all divisors (the draws a division by
    zero can reject).
    """

    def __init__(self, fn: ca.Function) -> None:
        names = _op_names()
        # (op, inputs, outputs, constant value, integer exponent): all an exact run needs.
        self.instr: list[tuple[int, list[int], list[int], Fraction, int]] = []
        deg: dict[int, tuple[int, int]] = {}  # register -> (numerator, denominator) degree bounds
        const: dict[int, Fraction | None] = {}  # register -> its value when it depends on no input
        out_deg: list[int] = []
        div_degree = 0
        for k in range(fn.n_instructions()):
            op, i, o = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
            value, n = Fraction(0), 0
            if op == ca.OP_CONST:
                c = fn.instruction_constant(k)
                if not math.isfinite(c):
                    raise ValueError(f"zero_test: constant {c} is not a rational number")
                value = Fraction(c)  # exact: every double is a dyadic rational
                deg[o[0]], const[o[0]] = (0, 0), value
            elif op == ca.OP_INPUT:
                deg[o[0]], const[o[0]] = (1, 0), None
            elif op == ca.OP_OUTPUT:
                out_deg.append(deg[i[0]][0])
            elif op in (ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV):
                (pa, qa), (pb, qb) = deg[i[0]], deg[i[1]]
                if op == ca.OP_MUL:
                    deg[o[0]] = (pa + pb, qa + qb)
                elif op == ca.OP_DIV:
                    deg[o[0]] = (pa + qb, qa + pb)
                    div_degree += pb
                else:
                    deg[o[0]] = (max(pa + qb, pb + qa), qa + qb)
                const[o[0]] = None
            elif op in (ca.OP_NEG, ca.OP_TWICE, ca.OP_ASSIGN):
                deg[o[0]], const[o[0]] = deg[i[0]], None
            elif op == ca.OP_SQ:
                pa, qa = deg[i[0]]
                deg[o[0]], const[o[0]] = (2 * pa, 2 * qa), None
            elif op == ca.OP_INV:
                pa, qa = deg[i[0]]
                deg[o[0]], const[o[0]] = (qa, pa), None
                div_degree += pa
            elif op in (ca.OP_POW, ca.OP_CONSTPOW):
                # Only a literal integer exponent keeps the result a rational function of bounded degree.
                e = const.get(i[1])
                if e is None or e.denominator != 1 or abs(e) > MAX_EXPONENT:
                    got = "a non-constant exponent" if e is None else f"exponent {float(e)!r}"
                    raise ValueError(f"zero_test: CasADi op {names.get(op, op)} needs a constant integer exponent "
                                     f"of magnitude <= {MAX_EXPONENT}; got {got}")
                n = int(e)
                pa, qa = deg[i[0]]
                deg[o[0]] = (n * pa, n * qa) if n >= 0 else (-n * qa, -n * pa)
                if n < 0:
                    div_degree += pa
                const[o[0]] = None
            else:
                raise ValueError(f"zero_test: CasADi op {names.get(op, op)} is not supported "
                                 "(only rational ops can be evaluated exactly)")
            self.instr.append((op, i, o, value, n))
        self.degree = max(out_deg, default=0)
        self.div_degree = div_degree

    def run(self, pt: list[Fraction]) -> list[Fraction] | None:
        """Exact output nonzeros at ``pt``, or None when a division by zero occurs."""
        reg: dict[int, Fraction] = {}
        out: list[Fraction] = []
        try:
            for op, i, o, value, n in self.instr:
                if op == ca.OP_CONST:
                    reg[o[0]] = value
                elif op == ca.OP_INPUT:
                    reg[o[0]] = pt[i[1]]
                elif op == ca.OP_OUTPUT:
                    out.append(reg[i[0]])
                elif op == ca.OP_ADD:
                    reg[o[0]] = reg[i[0]] + reg[i[1]]
                elif op == ca.OP_SUB:
                    reg[o[0]] = reg[i[0]] - reg[i[1]]
                elif op == ca.OP_MUL:
                    reg[o[0]] = reg[i[0]] * reg[i[1]]
                elif op == ca.OP_DIV:
                    reg[o[0]] = reg[i[0]] / reg[i[1]]
                elif op == ca.OP_NEG:
                    reg[o[0]] = -reg[i[0]]
                elif op == ca.OP_INV:
                    reg[o[0]] = 1 / reg[i[0]]
                elif op == ca.OP_SQ:
                    reg[o[0]] = reg[i[0]] * reg[i[0]]
                elif op == ca.OP_TWICE:
                    reg[o[0]] = 2 * reg[i[0]]
                elif op == ca.OP_ASSIGN:
                    reg[o[0]] = reg[i[0]]
                else:  # pow / constpow: exponent checked to be an integer when the program was built
                    reg[o[0]] = reg[i[0]] ** n
        except ZeroDivisionError:
            return None
        return out


def is_identically_zero(expr: ca.SX | ca.DM | float, x: ca.SX | None = None) -> bool:
    """True when ``expr`` is zero as a rational function, not merely at sample points.

    Thin wrapper of :func:`zero_test` (see there for the guarantee): False is
    always certain; True is certain when ``ca.simplify`` folds ``expr`` to 0 and
    otherwise wrong with probability at most ``zero_test(expr, x).p_false_zero``.

    Parameters
    ----------
    expr : casadi.SX, casadi.DM or float
        Expression in any unit (e.g. :math:`L_g L_f h` of the actuator, in (m/s^2)/V).
    x : casadi.SX, optional
        Its symbols, purely symbolic (actuator: [p_N, p_P, v, y] in Pa, Pa, m/s, m); default
        the free symbols of ``expr``.

    Returns
    -------
    bool
        ``zero_test(expr, x).zero`` (dimensionless).

    References
    ----------
    .. [1] J. T. Schwartz, J. ACM 27(4):701-717, 1980; R. Zippel, LNCS 72, 1979 (see :func:`zero_test`).
    """
    return zero_test(expr, x).zero
