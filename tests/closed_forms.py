"""Closed forms of the spec, the independent reference shared by the tests.

Source: ``docs/specification.md``, section 3, eq. (3)::

    Phi    = S k r T / M * ( psi(p_P, sign u) / V_P + psi(p_N, -sign u) / V_N )
    Psi    = S k r T / M * ( phi(p_P) / V_P - phi(p_N) / V_N )
             - k S^2 v / M * ( p_P / V_P + p_N / V_N )
             - b_v / M^2 * ( S (p_P - p_N) - b_v v )
             - y_ref'''
    Lambda = b_v F_ext / M^2 - F_ext' / M

with V_P = V0 + S y and V_N = V0 - S y (spec section 2, eq. (1)). psi(p, +) is the supply-port fit
(``fit.psi_pos``), psi(p, -) the exhaust-port fit (``fit.psi_neg``); all fits are ascending
polynomials in the pressure in bar (design/actuator.toml ``[fit]``).

Written from the spec only, independently of ``design/``: numpy, and the plant constants and fitted
coefficients read from :class:`design.params.Params` (no ``design.derived``, no ``design.valve``).
The state is ordered as in the spec, x = [p_N, p_P, v, y].

The reference of the interval enclosures sits here too (tests/test_interval.py, test_enclosure.py,
test_certificate.py): :func:`exact_eval` runs a CasADi SX graph's own instruction list in
:class:`fractions.Fraction` arithmetic on its double constants and inputs, without any rounding.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
from numpy.polynomial import polynomial as npoly

from design.params import Params

BAR = 1e5  # Pa per bar: the fits' argument is the pressure in bar (design/actuator.toml [fit])


def fit_poly(coeffs: tuple[float, ...] | np.ndarray, p_pa: np.ndarray | float) -> np.ndarray:
    """Evaluate an ascending polynomial fit at a pressure given in Pa.

    Parameters
    ----------
    coeffs : sequence of float
        Ascending coefficients, argument in bar (design/actuator.toml ``[fit]``).
    p_pa : array_like
        Pressure [Pa].

    Returns
    -------
    numpy.ndarray
        The polynomial at ``p_pa / 1e5``.
    """
    return npoly.polyval(np.asarray(p_pa, dtype=float) / BAR, np.asarray(coeffs, dtype=float))


def _volumes(p: Params, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chamber volumes V_P = V0 + S y, V_N = V0 - S y (spec section 2, eq. (1))."""
    pl = p.plant
    return pl.V0 + pl.S * y, pl.V0 - pl.S * y


def closed_form_phi(p: Params, X: np.ndarray, su: float) -> np.ndarray:
    """Phi of spec section 3, eq. (3), on a batch of states.

    Phi = S k r T / M (psi(p_P, sign u) / V_P + psi(p_N, -sign u) / V_N)
    (docs/specification.md, section 3).

    Parameters
    ----------
    p : Params
        Plant constants (``p.plant``) and flow fits (``p.fit``).
    X : numpy.ndarray
        States, shape (4, n) (or (4,)): rows p_N [Pa], p_P [Pa], v [m/s], y [m].
    su : float
        sign u; ``su > 0`` selects psi_pos for the P chamber and psi_neg for the N chamber,
        otherwise the reverse.

    Returns
    -------
    numpy.ndarray
        Phi, shape (n,) (or scalar array).
    """
    pl, fit = p.plant, p.fit
    p_N, p_P, y = X[0], X[1], X[3]
    V_P, V_N = _volumes(p, y)
    psi_P = fit_poly(fit.psi_pos if su > 0 else fit.psi_neg, p_P)
    psi_N = fit_poly(fit.psi_neg if su > 0 else fit.psi_pos, p_N)
    return pl.S * pl.k * pl.r * pl.T / pl.M * (psi_P / V_P + psi_N / V_N)


def closed_form_psi_terms(p: Params, X: np.ndarray) -> list[np.ndarray]:
    """The three state terms of Psi, spec section 3, eq. (3), without -y_ref'''.

    Parameters
    ----------
    p : Params
        Plant constants and flow fits.
    X : numpy.ndarray
        States, shape (4, n) (or (4,)): rows p_N, p_P, v, y.

    Returns
    -------
    list of numpy.ndarray
        [S k r T / M (phi(p_P)/V_P - phi(p_N)/V_N),
        -k S^2 v / M (p_P/V_P + p_N/V_N),
        -b_v / M^2 (S (p_P - p_N) - b_v v)]
        (docs/specification.md, section 3).
    """
    pl, fit = p.plant, p.fit
    p_N, p_P, v, y = X[0], X[1], X[2], X[3]
    V_P, V_N = _volumes(p, y)
    return [
        pl.S * pl.k * pl.r * pl.T / pl.M * (fit_poly(fit.phi, p_P) / V_P - fit_poly(fit.phi, p_N) / V_N),
        -pl.k * pl.S**2 * v / pl.M * (p_P / V_P + p_N / V_N),
        -pl.b_v / pl.M**2 * (pl.S * (p_P - p_N) - pl.b_v * v),
    ]


def closed_form_psi(p: Params, X: np.ndarray, dddy_ref: float | np.ndarray = 0.0) -> np.ndarray:
    """Psi of spec section 3, eq. (3): the sum of :func:`closed_form_psi_terms` minus y_ref'''.

    With the default ``dddy_ref = 0`` this is L_f^3 h, the Psi of ``design.derived`` (which leaves
    -y_ref''' to the control law).

    Parameters
    ----------
    p, X : Params, numpy.ndarray
        As for :func:`closed_form_psi_terms`.
    dddy_ref : float or numpy.ndarray, optional
        Third derivative of the reference, y_ref''' [m/s^3].

    Returns
    -------
    numpy.ndarray
        Psi (docs/specification.md, section 3).
    """
    return sum(closed_form_psi_terms(p, X)) - dddy_ref


def closed_form_lambda(p: Params, F: np.ndarray | float, dF: np.ndarray | float) -> np.ndarray:
    """Lambda of spec section 3, eq. (3): Lambda = b_v F_ext / M^2 - F_ext' / M.

    Parameters
    ----------
    p : Params
        Plant constants (``b_v``, ``M``).
    F, dF : array_like
        External force F_ext [N] and its derivative F_ext' [N/s].

    Returns
    -------
    numpy.ndarray
        Lambda [m/s^3] (docs/specification.md, section 3).
    """
    M, b_v = p.plant.M, p.plant.b_v
    return b_v * np.asarray(F, dtype=float) / M**2 - np.asarray(dF, dtype=float) / M


def phi_cf(p: Params, x: np.ndarray, su: float) -> float:
    """Phi of spec section 3, eq. (3), at one state x = [p_N, p_P, v, y] (see :func:`closed_form_phi`)."""
    return float(closed_form_phi(p, np.asarray(x, dtype=float), su))


def psi_cf(p: Params, x: np.ndarray, dddy_ref: float) -> float:
    """Psi of spec section 3, eq. (3), including -y_ref''', at one state (see :func:`closed_form_psi`)."""
    return float(closed_form_psi(p, np.asarray(x, dtype=float), dddy_ref))


# --- the "acceleration" decomposition of y''' ---------------------------------
#
# When a signal a for dv/dt is available, the last derivative uses it instead of the model of dv/dt.
# From eq. (1), y'' = dv/dt = (S (p_P - p_N) - b_v v - F_ext) / M, so
#
#     y''' = (S (p_P' - p_N') - b_v a - F_ext') / M,
#
# and with p_P', p_N' from eq. (1) (spec section 2) the u-free, F_ext-free part is
#
#     Psi_a    = S k r T / M (phi(p_P)/V_P - phi(p_N)/V_N) - k S^2 v / M (p_P/V_P + p_N/V_N) - b_v a / M
#     Lambda_a = -F_ext' / M
#
# (the b_v F_ext / M^2 term of eq. (3) is inside a). With a = (S (p_P - p_N) - b_v v - F_ext) / M,
# Psi_a + Lambda_a is Psi + Lambda of eq. (3).


def closed_form_psi_accel_terms(p: Params, X: np.ndarray, a: np.ndarray | float) -> list[np.ndarray]:
    """The three terms of Psi_a, y''' with the acceleration signal a for dv/dt (see above).

    Parameters
    ----------
    p : Params
        Plant constants and flow fits.
    X : numpy.ndarray
        States, shape (4, n) (or (4,)): rows p_N, p_P, v, y.
    a : array_like
        Acceleration signal [m/s^2], shape (n,) (or scalar).

    Returns
    -------
    list of numpy.ndarray
        [S k r T / M (phi(p_P)/V_P - phi(p_N)/V_N), -k S^2 v / M (p_P/V_P + p_N/V_N), -b_v a / M];
        the first two are those of eq. (3) (docs/specification.md, section 3).
    """
    flow, spring, _ = closed_form_psi_terms(p, X)
    return [flow, spring, -p.plant.b_v / p.plant.M * np.asarray(a, dtype=float)]


def closed_form_psi_accel(p: Params, X: np.ndarray, a: np.ndarray | float) -> np.ndarray:
    """Psi_a(x, a): the sum of :func:`closed_form_psi_accel_terms` (without -y_ref''')."""
    return sum(closed_form_psi_accel_terms(p, X, a))


def closed_form_lambda_accel(p: Params, dF: np.ndarray | float) -> np.ndarray:
    """Lambda_a = -F_ext' / M [m/s^3], with dF = F_ext' [N/s] (see the derivation above)."""
    return -np.asarray(dF, dtype=float) / p.plant.M


def closed_form_accel(p: Params, X: np.ndarray, F: np.ndarray | float) -> np.ndarray:
    """The true acceleration of eq. (1): a = (S (p_P - p_N) - b_v v - F_ext) / M [m/s^2]."""
    pl = p.plant
    return (pl.S * (X[1] - X[0]) - pl.b_v * X[2] - np.asarray(F, dtype=float)) / pl.M


# --- exact rational evaluation of a CasADi graph (the interval enclosures' reference) ---------


def _program(f: ca.Function) -> list[tuple[int, list[int], list[int], float]]:
    """The instruction list of an SX Function: (op, output, input, constant) per instruction."""
    return [(f.instruction_id(k), f.instruction_output(k), f.instruction_input(k),
             f.instruction_constant(k) if f.instruction_id(k) == ca.OP_CONST else 0.0)
            for k in range(f.n_instructions())]


def exact_eval(f: ca.Function, x: np.ndarray, program: list | None = None) -> Fraction | None:
    """Exact rational value of the first output nonzero of an SX Function at the point x.

    Runs the same instruction list as ``certificate.interval_eval``, but in Fraction arithmetic on the
    graph's double constants and the double inputs: no rounding at all. None where a divisor is 0.
    """
    offsets = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
    r: dict[int, Fraction] = {}
    for op, o, i, const in _program(f) if program is None else program:
        if op == ca.OP_CONST:
            r[o[0]] = Fraction(const)
        elif op == ca.OP_INPUT:
            r[o[0]] = Fraction(float(x[offsets[i[0]] + i[1]]))
        elif op == ca.OP_OUTPUT:
            if o[0] == 0 and o[1] == 0:
                return r[i[0]]
        elif op in (ca.OP_DIV, ca.OP_INV):
            num, den = (r[i[0]], r[i[1]]) if op == ca.OP_DIV else (Fraction(1), r[i[0]])
            if den == 0:
                return None
            r[o[0]] = num / den
        elif op == ca.OP_ADD:
            r[o[0]] = r[i[0]] + r[i[1]]
        elif op == ca.OP_SUB:
            r[o[0]] = r[i[0]] - r[i[1]]
        elif op == ca.OP_MUL:
            r[o[0]] = r[i[0]] * r[i[1]]
        elif op == ca.OP_NEG:
            r[o[0]] = -r[i[0]]
        elif op == ca.OP_TWICE:
            r[o[0]] = 2 * r[i[0]]
        elif op == ca.OP_SQ:
            r[o[0]] = r[i[0]] * r[i[0]]
        elif op == ca.OP_ASSIGN:
            r[o[0]] = r[i[0]]
        else:
            raise ValueError(f"exact_eval: op {op}")
    return Fraction(0)  # structural zero output


def exact_at(f: ca.Function, pts: np.ndarray) -> list[list[Fraction | None]]:
    """:func:`exact_eval` at pts of shape (dim, boxes, points): one list of values per box."""
    prog = _program(f)
    return [[exact_eval(f, pts[:, b, j], prog) for j in range(pts.shape[2])] for b in range(pts.shape[1])]


def enclosure_misses(vals: list[list[Fraction | None]], b_lo: np.ndarray, b_hi: np.ndarray) -> list[tuple]:
    """(box, point, value, lower, upper) of every exact value outside its box's enclosure [b_lo, b_hi]."""
    misses = []
    for b, row in enumerate(vals):
        # NaN is no enclosure at all; an infinite end bounds nothing on its side.
        if np.isnan(b_lo[b]) or np.isnan(b_hi[b]):
            misses.append((b, -1, None, float(b_lo[b]), float(b_hi[b])))
            continue
        lo_b = Fraction(float(b_lo[b])) if np.isfinite(b_lo[b]) else None
        hi_b = Fraction(float(b_hi[b])) if np.isfinite(b_hi[b]) else None
        for j, v in enumerate(row):
            if v is not None and ((lo_b is not None and v < lo_b) or (hi_b is not None and v > hi_b)):
                misses.append((b, j, float(v), float(b_lo[b]), float(b_hi[b])))
    return misses
