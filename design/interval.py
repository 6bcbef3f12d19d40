"""Outward-rounded interval arithmetic and the natural interval extension of an SX Function.

An interval is a pair (lower, upper) of arrays, one entry per box, in the unit of the quantity it
bounds; :func:`interval_eval` runs the CasADi algorithm of a Function instruction by instruction on
such pairs, so its result bounds the function over every box [1]_. The interval forms and the branch and
bound built on it are in :mod:`design.enclosure`; the relative-degree certificate that uses both in
:mod:`design.certificate`.

Why the interval bounds are rigorous
------------------------------------
The enclosures hold for the real-valued function that the SX graph denotes
(exact arithmetic on its double constants), not merely for its floating-point
evaluation:

* IEEE-754 ``+``, ``-``, ``*`` and ``/`` are correctly rounded [2]_: the computed
  value is the double nearest the exact one, so the exact value lies between
  the computed value's two neighbouring doubles. One :func:`numpy.nextafter`
  step outward (down for a lower end, up for an upper end) therefore bounds
  the exact value. It is applied after every operation that can round: in
  :func:`interval_eval` add, sub, mul, div, inv, twice and sq; in the
  mean-value form ``x - c``, each product and each partial sum. Rounding to
  nearest is monotone, so taking the min/max over endpoint candidates commutes
  with it. Negation and copies are exact and not widened; inputs and graph
  constants are doubles, hence exact. An overflow to ``inf`` is still a valid
  outer end; 0 * inf (an exact 0 times an unbounded factor) is 0; any other
  NaN (inf / inf) becomes the unbounded interval.
* A divisor interval that holds 0 makes the quotient unbounded and marks
  everything computed from it as possibly undefined; such an output is
  (-inf, inf). A finite enclosure therefore also certifies that no denominator
  vanishes on the box, so f is smooth there.

References
----------
.. [1] R. E. Moore, R. B. Kearfott and M. J. Cloud, *Introduction to Interval Analysis*,
   SIAM, 2009 (interval arithmetic, natural interval extension, outward rounding).
.. [2] IEEE Std 754-2019, *IEEE Standard for Floating-Point Arithmetic* (correct rounding of
   ``+``, ``-``, ``*``, ``/``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

Interval = tuple[np.ndarray, np.ndarray]


def round_down(x: np.ndarray) -> np.ndarray:
    """Lower end of a correctly rounded result: one ulp toward -inf (NaN: unbounded).

    Parameters
    ----------
    x : numpy.ndarray
        Computed (rounded-to-nearest) values, any unit.

    Returns
    -------
    numpy.ndarray
        The next double below each value, same unit: at most the exact result; -inf for NaN.
    """
    with np.errstate(over="ignore"):
        return np.where(np.isnan(x), -np.inf, np.nextafter(x, -np.inf))


def round_up(x: np.ndarray) -> np.ndarray:
    """Upper end of a correctly rounded result: one ulp toward +inf (NaN: unbounded).

    Parameters
    ----------
    x : numpy.ndarray of float
        Computed (rounded-to-nearest) values, any unit; the exact result lies within one ulp.

    Returns
    -------
    numpy.ndarray of float
        The next double above each value, same unit: at least the exact result; +inf for NaN.

    See Also
    --------
    round_down : the lower end.
    """
    with np.errstate(over="ignore"):
        return np.where(np.isnan(x), np.inf, np.nextafter(x, np.inf))


def interval_mul(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray) -> Interval:
    """Outward-rounded interval product.

    Parameters
    ----------
    a_lo, a_hi : numpy.ndarray
        First factor's ends, one entry per box, unit [a].
    b_lo, b_hi : numpy.ndarray
        Second factor's ends, unit [b].

    Returns
    -------
    lower, upper : numpy.ndarray
        Enclosure of :math:`\\{a b\\}` over the boxes, unit [a][b].

    References
    ----------
    .. [1] R. E. Moore, R. B. Kearfott and M. J. Cloud, *Introduction to Interval Analysis*, SIAM, 2009.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        cands = np.stack([a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi])
    # NaN only from 0 * inf: an endpoint exactly 0 times an unbounded factor contributes exactly 0.
    cands = np.where(np.isnan(cands), 0.0, cands)
    return round_down(cands.min(axis=0)), round_up(cands.max(axis=0))


def interval_div(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray) -> Interval:
    """Outward-rounded interval quotient; unbounded when the divisor interval contains 0.

    Parameters
    ----------
    a_lo, a_hi : numpy.ndarray
        Dividend's ends, one entry per box, unit [a].
    b_lo, b_hi : numpy.ndarray
        Divisor's ends, unit [b].

    Returns
    -------
    lower, upper : numpy.ndarray
        Enclosure of :math:`\\{a / b\\}`, unit [a]/[b]; (-inf, inf) where [b_lo, b_hi] holds 0.

    References
    ----------
    .. [1] R. E. Moore, R. B. Kearfott and M. J. Cloud, *Introduction to Interval Analysis*, SIAM, 2009.
    """
    excludes0 = (b_lo > 0) | (b_hi < 0)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        cands = np.stack([a_lo / b_lo, a_lo / b_hi, a_hi / b_lo, a_hi / b_hi])
    # On a divisor interval without 0, a / b is monotone in each argument: the extremes are at endpoints.
    # NaN (inf / inf) leaves the quotient unbounded, as does a divisor interval holding 0.
    bad = ~excludes0 | np.isnan(cands).any(axis=0)
    cands = np.where(bad, 0.0, cands)  # placeholder for the unbounded boxes, replaced below
    r_lo, r_hi = round_down(cands.min(axis=0)), round_up(cands.max(axis=0))
    return np.where(bad, -np.inf, r_lo), np.where(bad, np.inf, r_hi)


def interval_eval(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray]) -> list[Interval]:
    """Natural interval extension of an SX Function over boxes (vectorised over boxes).

    Every operation that rounds is rounded outward by one ulp (see the module
    docstring), so the result encloses the exact real value of the graph.

    Parameters
    ----------
    f : casadi.Function
        SX Function; its inputs are flattened in order (nonzeros).
    lo, hi : list of numpy.ndarray
        ``lo[i]``, ``hi[i]``: arrays (one entry per box) of the i-th scalar input's bounds, in that
        input's unit (Phi of the actuator: p_N, p_P in Pa, v in m/s, y in m).

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        For each nonzero of the first output, (lower, upper) with lower <= f <= upper on every box,
        in the output's unit (Phi: (m/s^3)/V).

    Raises
    ------
    ValueError
        If f is not an SX Function or uses an op other than + - * / inv sq twice neg, constants and copies.

    References
    ----------
    .. [1] R. E. Moore, R. B. Kearfott and M. J. Cloud, *Introduction to Interval Analysis*, SIAM, 2009
       (natural interval extension).
    """
    if not f.is_a("SXFunction"):
        raise ValueError(f"interval_eval: {f.name()} must be an SX Function")
    offsets = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
    n = len(lo[0])
    reg_lo: dict[int, np.ndarray] = {}
    reg_hi: dict[int, np.ndarray] = {}
    # Per register and box: a divisor interval on the way held 0, so the value may be undefined (a pole).
    # Such an output is reported as (-inf, inf), so a finite enclosure also certifies that f is defined
    # and smooth on the box, which the mean-value form and the monotonicity test rely on.
    reg_pole: dict[int, np.ndarray] = {}
    no_pole = np.zeros(n, dtype=bool)
    out: dict[int, Interval] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        o = f.instruction_output(k)
        i = f.instruction_input(k)
        if op == ca.OP_CONST:
            c = f.instruction_constant(k)  # a double of the graph: exact, no widening
            reg_lo[o[0]], reg_hi[o[0]], reg_pole[o[0]] = np.full(n, c), np.full(n, c), no_pole
            continue
        if op == ca.OP_INPUT:
            j = offsets[i[0]] + i[1]
            reg_lo[o[0]], reg_hi[o[0]] = np.asarray(lo[j], dtype=float), np.asarray(hi[j], dtype=float)
            reg_pole[o[0]] = no_pole
            continue
        if op == ca.OP_OUTPUT:
            if o[0] == 0:
                pole = reg_pole[i[0]]
                out[o[1]] = (np.where(pole, -np.inf, reg_lo[i[0]]), np.where(pole, np.inf, reg_hi[i[0]]))
            continue
        a_lo, a_hi = reg_lo[i[0]], reg_hi[i[0]]
        pole = reg_pole[i[0]]
        if op in (ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV):
            b_lo, b_hi = reg_lo[i[1]], reg_hi[i[1]]
            pole = pole | reg_pole[i[1]]
            if op == ca.OP_ADD:
                with np.errstate(invalid="ignore", over="ignore"):
                    r_lo, r_hi = round_down(a_lo + b_lo), round_up(a_hi + b_hi)
            elif op == ca.OP_SUB:
                with np.errstate(invalid="ignore", over="ignore"):
                    r_lo, r_hi = round_down(a_lo - b_hi), round_up(a_hi - b_lo)
            elif op == ca.OP_MUL:
                r_lo, r_hi = interval_mul(a_lo, a_hi, b_lo, b_hi)
            else:
                r_lo, r_hi = interval_div(a_lo, a_hi, b_lo, b_hi)
                pole = pole | ~((b_lo > 0) | (b_hi < 0))
        elif op == ca.OP_NEG:
            r_lo, r_hi = -a_hi, -a_lo  # exact
        elif op == ca.OP_INV:
            one = np.ones(n)
            r_lo, r_hi = interval_div(one, one, a_lo, a_hi)
            pole = pole | ~((a_lo > 0) | (a_hi < 0))
        elif op == ca.OP_TWICE:
            with np.errstate(over="ignore"):
                r_lo, r_hi = round_down(2.0 * a_lo), round_up(2.0 * a_hi)  # exact unless it overflows
        elif op == ca.OP_SQ:
            with np.errstate(over="ignore", under="ignore"):
                s_lo, s_hi = a_lo * a_lo, a_hi * a_hi
            spans0 = (a_lo <= 0) & (a_hi >= 0)
            # A square is >= 0: clamping the lower end at 0 keeps it valid and undoes the widening below 0.
            r_lo = np.where(spans0, 0.0, np.maximum(round_down(np.minimum(s_lo, s_hi)), 0.0))
            r_hi = round_up(np.maximum(s_lo, s_hi))
        elif op == ca.OP_ASSIGN:
            r_lo, r_hi = a_lo, a_hi
        else:
            raise ValueError(f"interval_eval: CasADi op {op} is not supported")
        reg_lo[o[0]], reg_hi[o[0]], reg_pole[o[0]] = r_lo, r_hi, pole
    zero = np.zeros(n)  # a structural zero of the output is exactly 0
    return [out.get(j, (zero, zero)) for j in range(f.nnz_out(0))]
