"""Lie derivatives, relative degree and normal form of control-affine SISO systems.

For :math:`\\dot x = f(x) + g(x) u + d(x) w`, :math:`y = h(x)`:

.. math::

    L_f h = \\frac{\\partial h}{\\partial x} f, \\qquad
    L_f^k h = L_f (L_f^{k-1} h), \\qquad
    r = \\min\\{k : L_g L_f^{k-1} h \\not\\equiv 0\\}

and :math:`y^{(r)} = \\Psi(x) + \\Lambda(x, w, \\dot w, \\dots) + \\Phi(x) u` with
:math:`\\Phi = L_g L_f^{r-1} h`, :math:`\\Psi = L_f^r h`. The disturbance
terms come from extending the state with the exogenous chain
:math:`w_0 = w, \\dot w_i = w_{i+1}` and differentiating along the extended drift.

Which part of :math:`y^{(r)}` counts as :math:`\\Psi` and which as :math:`\\Lambda` is a design
choice: :func:`normal_form` uses the model of every state derivative (:math:`\\Psi = L_f^r h`),
:func:`normal_form_with_signals` uses an available (measured or estimated) signal for the derivative
of chosen state components in the last differentiation, which moves the part of the disturbance
that signal already contains out of :math:`\\Lambda`.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction

import casadi as ca


def lie(expr: ca.SX, field: ca.SX, x: ca.SX) -> ca.SX:
    """Lie derivative :math:`L_{field}\\, expr = (\\partial expr/\\partial x)\\, field`."""
    return ca.mtimes(ca.jacobian(expr, x), field)


def lie_k(expr: ca.SX, field: ca.SX, x: ca.SX, k: int) -> ca.SX:
    """k-fold Lie derivative :math:`L_{field}^k expr` (k >= 0)."""
    if k < 0:
        raise ValueError(f"k = {k}: allowed range is k >= 0")
    for _ in range(k):
        expr = lie(expr, field, x)
    return expr


def _op_names() -> dict[int, str]:
    """CasADi op codes to readable names ('sqrt', 'if_else_zero', ...) for error messages."""
    return {getattr(ca, n): n[3:].lower() for n in dir(ca) if n.startswith("OP_") and isinstance(getattr(ca, n), int)}


MAX_EXPONENT = 1024  # |n| allowed in pow/constpow: exact powers beyond this grow too large to evaluate
MAX_REDRAWS = 32  # consecutive division-by-zero draws before the expression is declared undefined


@dataclass(frozen=True)
class ZeroTest:
    """Outcome of :func:`zero_test`.

    Attributes
    ----------
    zero : True when the expression is reported identically zero.
    method : ``"symbolic"`` (``ca.simplify`` folded it to the constant 0: certain) or
        ``"exact"`` (exact rational evaluation at random points).
    points : number of random points evaluated exactly (0 for ``"symbolic"``).
    p_false_zero : upper bound on the probability that ``zero`` is True although the
        expression is not identically zero; 0.0 whenever the answer is certain (every
        ``zero=False``, and ``"symbolic"``).
    degree : bound on the total degree of the numerator polynomial, maximum over the
        entries (0 for ``"symbolic"``).
    sample_bits : log2 of the size of the integer set each coordinate is drawn from.
    redraws : points discarded because an exact division hit zero.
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
    drawn uniformly from :math:`S^n` with probability at most p/|S|. Redrawing on a
    division by zero conditions on an event of probability at least
    1 - D/|S|, D the summed numerator degrees of all divisors, so per point the
    bound is p/(|S| - D) and over k independent points
    :math:`(p/(|S| - D))^k`. |S| is :math:`2^{bits}` times the smallest power of
    two >= max(1, p + D), so the per-point bound stays below about
    :math:`2^{1-bits}` whatever the degree.

    The probability is over the draw of the points: the fixed ``seed`` makes the
    answer reproducible, and the bound holds for any expression chosen without
    reference to the seed.

    Parameters
    ----------
    expr : scalar or matrix expression; a matrix is zero iff every entry is.
    x : symbols the expression is a function of (must be purely symbolic). Free
        symbols of ``expr`` not in ``x`` (e.g. a sign parameter) are drawn at
        random too: "identically zero" means zero for every value of every symbol.
        Default: the free symbols of ``expr`` (``ca.symvar``).
    points : number k of independent random points (>= 1).
    seed : seed of the point generator (deterministic).
    bits : at least :math:`2^{bits}` integers per coordinate.

    Returns
    -------
    ZeroTest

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
    """
    return zero_test(expr, x).zero


@dataclass(frozen=True)
class NormalForm:
    """Output derivatives up to the relative degree and the normal-form terms.

    Attributes
    ----------
    r : relative degree
    lf : ``lf[k]`` = :math:`L_f^k h`, k = 0..r
    lglf : ``lglf[k]`` = :math:`L_g L_f^k h`, k = 0..r-1
    Phi : :math:`L_g L_f^{r-1} h`
    Psi : :math:`L_f^r h` (:func:`normal_form`); with signals (:func:`normal_form_with_signals`)
        the w-free part of :math:`y^{(r)}`, in x and ``signals``
    Lambda : disturbance part of :math:`y^{(r)}`, in ``w`` (w and its derivatives)
    w : exogenous symbols ``[w, w', ..., w^{(r-1)}]``
    signals : symbols of the available signals, shape (len(available), 1); empty (0 x 1) when the
        model of every state derivative is used
    available : ``available[j]`` = index i of the state component whose derivative
        :math:`\\dot x_i` the signal ``signals[j]`` stands for (ascending); ``()`` for the model
    """

    r: int
    lf: tuple[ca.SX, ...]
    lglf: tuple[ca.SX, ...]
    Phi: ca.SX
    Psi: ca.SX
    Lambda: ca.SX
    w: ca.SX
    signals: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    available: tuple[int, ...] = ()


def relative_degree(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, max_order: int | None = None) -> int:
    """Generic relative degree: the first k with :math:`L_g L_f^{k-1} h \\not\\equiv 0`.

    Each :math:`L_g L_f^{k} h` goes through :func:`zero_test`, which never reports
    a true zero as nonzero, so r is never underestimated; overestimation needs a
    false "zero", of probability at most ``p_false_zero`` per test.

    Raises
    ------
    ValueError
        If :math:`L_g L_f^{k} h \\equiv 0` for every k < max_order (default n):
        the output is not influenced by the input; or from :func:`zero_test`, if a
        Lie derivative that ``ca.simplify`` does not fold is not rational.
    """
    n = x.numel()
    max_order = n if max_order is None else max_order
    lfh = h
    for k in range(max_order):
        if not is_identically_zero(lie(lfh, g, x), x):
            return k + 1
        lfh = lie(lfh, f, x)
    raise ValueError(f"relative degree: L_g L_f^k h is identically zero for all k < {max_order}; u does not reach y")


def relative_degree_at(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, x0: list[float], tol: float = 0.0) -> int | None:
    """Relative degree at the point ``x0``, or None where it is not well defined.

    It is defined at x0 when :math:`L_g L_f^{k} h \\equiv 0` near x0 for k < r-1
    and :math:`L_g L_f^{r-1} h(x0) \\ne 0`. The identically-zero part is decided
    by :func:`relative_degree` (hence :func:`zero_test`).
    """
    r = relative_degree(f, g, h, x)
    val = float(ca.Function("lglf", [x], [lie(lie_k(h, f, x, r - 1), g, x)])(x0))
    return r if abs(val) > tol else None


def _extended(f: ca.SX, g: ca.SX, d: ca.SX, x: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Extended state :math:`[x; w]`, drift :math:`[f + d w_0; w_1; ...; w_{r-1}; 0]` and input field.

    The chain :math:`\\dot w_i = w_{i+1}` ends with :math:`\\dot w_{r-1} := 0`, never reached
    because at most r derivatives are taken.
    """
    xe = ca.vertcat(x, w)
    fe = ca.vertcat(f + d * w[0], w[1:], 0) if w.numel() > 1 else ca.vertcat(f + d * w[0], 0)
    ge = ca.vertcat(g, ca.SX.zeros(w.numel()))
    return xe, fe, ge


def normal_form(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, d: ca.SX | None = None) -> NormalForm:
    """Relative degree and :math:`\\Phi, \\Psi, \\Lambda` of :math:`y^{(r)}`.

    The disturbance direction ``d`` (optional) carries an exogenous signal w;
    Lambda is expressed in the symbols ``w[i]`` = :math:`w^{(i)}`.
    """
    r = relative_degree(f, g, h, x)
    lf = tuple(lie_k(h, f, x, k) for k in range(r + 1))
    lglf = tuple(lie(lf[k], g, x) for k in range(r))
    w = ca.SX.sym("w", max(r, 1))
    if d is None:
        return NormalForm(r=r, lf=lf, lglf=lglf, Phi=lglf[r - 1], Psi=lf[r], Lambda=ca.SX(0), w=w)
    xe, fe, ge = _extended(f, g, d, x, w)
    ye = h
    for k in range(r):
        if k < r - 1 and not is_identically_zero(lie(ye, ge, xe), xe):
            raise ValueError(f"normal form: u appears in y^({k + 1}) once w acts; relative degree differs from {r}")
        ye = lie(ye, fe, xe)
    # Lambda is what w adds; subtracting the same graph at w = 0 makes Lambda(w=0) exactly 0.
    Psi = lf[r]
    Lambda = ca.simplify(ye - ca.substitute(ye, w, ca.SX.zeros(w.numel())))
    return NormalForm(r=r, lf=lf, lglf=lglf, Phi=lglf[r - 1], Psi=Psi, Lambda=Lambda, w=w)


def normal_form_with_signals(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, d: ca.SX | None = None,
                             available: Mapping[int, ca.SX] | None = None) -> NormalForm:
    """Normal form in which available signals replace the model of chosen state derivatives.

    The last differentiation of the output is taken along the true motion of the
    extended state :math:`[x; w]`, with the chain :math:`\\dot w_j = w_{j+1}`:

    .. math::

        y^{(r)} = \\frac{d}{dt} L_{f_e}^{r-1} h(x, w)
                = \\sum_i \\frac{\\partial L_{f_e}^{r-1} h}{\\partial x_i} \\dot x_i
                + \\sum_j \\frac{\\partial L_{f_e}^{r-1} h}{\\partial w_j} w_{j+1},
        \\qquad
        \\dot x_i = \\begin{cases} s_i & i \\in \\mathcal A \\\\
                                   f_i + g_i u + d_i w_0 & i \\notin \\mathcal A \\end{cases}

    where :math:`f_e = [f + d w_0; w_1; \\dots]` and :math:`s_i` is the signal (measured or
    estimated) that stands for :math:`\\dot x_i`, i in the set :math:`\\mathcal A` of available
    components. The signal contains whatever drives :math:`\\dot x_i`, the disturbance
    :math:`d_i w_0` included, so that part leaves :math:`\\Lambda`. Splitting
    :math:`y^{(r)} = \\Psi(x, s) + \\Lambda(x, s, w, \\dot w, \\dots) + \\Phi(x) u`:

    .. math::

        \\Phi = L_g L_f^{r-1} h, \\qquad
        \\Psi = L_{f_s} L_f^{r-1} h = y^{(r)}\\big|_{u = 0,\\, w = 0}, \\qquad
        \\Lambda = y^{(r)}\\big|_{u = 0} - \\Psi

    with :math:`f_s` the drift f whose entries :math:`i \\in \\mathcal A` are replaced by
    :math:`s_i`. Only the last derivative uses the signals: :math:`y, \\dots, y^{(r-1)}` and the
    relative degree are those of :func:`normal_form`. For every signal :math:`g_i \\equiv 0` is
    required (checked with :func:`zero_test`): a signal for a derivative that contains u would
    hide the input, and Phi would no longer be the u coefficient. Then Phi is unchanged.
    With ``available`` empty the result is :func:`normal_form`'s (:math:`\\Psi = L_f^r h`).
    A signal for a component that :math:`L_{f_e}^{r-1} h` does not depend on is allowed and
    simply does not appear.

    Parameters
    ----------
    f, g, h, x, d : as for :func:`normal_form` (drift, input field, output, state symbols,
        optional disturbance direction).
    available : ``{i: s_i}``: state index i (0 <= i < n) to a scalar, purely symbolic SX that is
        none of x's symbols; distinct signals for distinct indices. Default: none.

    Returns
    -------
    NormalForm
        ``Psi`` in x and ``signals``, ``Lambda`` in w (and x, signals if the disturbance
        direction depends on them), ``signals`` = the symbols ordered by ascending index,
        ``available`` = those indices.

    Raises
    ------
    ValueError
        For an index out of range, a signal that is not one fresh scalar symbol, a signal used
        for two indices, or a component with :math:`g_i \\not\\equiv 0`; and as
        :func:`normal_form` does (relative degree).

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1
       (normal form, :math:`y^{(r)} = L_f^r h + L_g L_f^{r-1} h\\, u`).
    """
    base = normal_form(f, g, h, x, d)
    avail = dict(available or {})
    if not avail:
        return base
    n = x.numel()
    for i in avail:
        if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n:
            raise ValueError(f"available[{i!r}]: not a state index; allowed are the integers 0..{n - 1}")
    seen: dict[str, int] = {}
    for i in sorted(avail):
        s = ca.SX(avail[i])
        if s.numel() != 1 or not s.is_symbolic():
            raise ValueError(f"available[{i}]: the signal must be one scalar symbol (ca.SX.sym); got {s}")
        if ca.depends_on(s, x) or ca.depends_on(s, base.w):
            raise ValueError(f"available[{i}]: the signal {s} is a state or disturbance symbol; use a fresh symbol")
        if s.name() in seen:
            raise ValueError(f"available[{i}]: the signal {s} is already used for available[{seen[s.name()]}]")
        seen[s.name()] = i
        gi = zero_test(g[i], x)
        if not gi.zero:
            raise ValueError(f"available[{i}]: g[{i}] is not identically zero, so the signal for dx_{i}/dt would "
                             "contain u and hide the input; allowed are components with g_i = 0")
    idx = tuple(sorted(avail))
    sig = ca.vertcat(*(ca.SX(avail[i]) for i in idx))
    r, w = base.r, base.w
    # Drift with the available derivatives replaced by their signals.
    fs = ca.vertcat(*(ca.SX(avail[i]) if i in avail else f[i] for i in range(n)))
    Psi = lie(base.lf[r - 1], fs, x)
    if d is None:
        return NormalForm(r=r, lf=base.lf, lglf=base.lglf, Phi=base.Phi, Psi=Psi, Lambda=ca.SX(0), w=w,
                          signals=sig, available=idx)
    # The same along the extended drift: a signal replaces f_i + d_i w0 (it contains the disturbance).
    xe, fe, _ = _extended(f, g, d, x, w)
    fes = ca.vertcat(*(ca.SX(avail[i]) if i in avail else fe[i] for i in range(n)), fe[n:])
    yr = lie(lie_k(h, fe, xe, r - 1), fes, xe)
    Lambda = ca.simplify(yr - ca.substitute(yr, w, ca.SX.zeros(w.numel())))
    return NormalForm(r=r, lf=base.lf, lglf=base.lglf, Phi=base.Phi, Psi=Psi, Lambda=Lambda, w=w, signals=sig,
                      available=idx)
