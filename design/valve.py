"""Servodistributor flow: the ISO 6358 bench valve and its polynomial fit.

The bench valve [1]_ is the simulated truth. The controller's model is the
5th-order polynomial fit of its static characteristic (valve-model.md [2]_):

.. math::

    q(p, w) = \\varphi(p) + \\psi(p, \\operatorname{sign} w)\\, w

with :math:`\\psi(p,+) = (q(p, 10) - q(p, 0))/10` and
:math:`\\psi(p,-) = (q(p, 0) - q(p, -10))/10`. Writing the fit into the parameter file and
plotting it are harness's (:mod:`harness.valve_fit`).

References
----------
.. [1] ISO 6358-1:2013, *Pneumatic fluid power -- Determination of flow-rate characteristics of
   components using compressible fluids*, part 1 (sonic conductance C, critical pressure ratio b).
.. [2] ``docs/valve-model.md``: the bench valve and its 5th-order fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import casadi as ca
import numpy as np

from design.params import Fit, Params, Residual, Valve

BAR = 1e5  # Pa per bar: the polynomials take the pressure in bar
FIT_ORDER = 5
FIT_POINTS = 601


def orifice(valve: Valve, T: float, p_from: ca.SX, p_to: ca.SX) -> ca.SX:
    """Signed ISO 6358 mass flow per unit conductance from ``p_from`` to ``p_to``.

    The roles of upstream and downstream swap, and the sign flips, for reverse flow.

    Parameters
    ----------
    valve : design.params.Valve
        Critical pressure ratio ``b`` [1], reference density ``rho0`` [kg/m^3] at ``T0`` [K].
    T : float
        Gas temperature [K].
    p_from, p_to : casadi.SX
        Pressures on either side of the orifice [Pa].

    Returns
    -------
    casadi.SX
        Flow per unit sonic conductance [kg/(s m^3/(s Pa))] = [kg/m^3 Pa], positive from ``p_from`` to
        ``p_to``: multiply by a conductance [m^3/(s Pa)] to get kg/s.

    References
    ----------
    .. [1] ISO 6358-1:2013, eq. for subsonic and choked flow through a component of sonic conductance C.
    """
    hi = ca.fmax(p_from, p_to)
    lo = ca.fmin(p_from, p_to)
    x = lo / ca.fmax(hi, 1.0)  # hi >= 1 Pa avoids 0/0 at vacuum
    sub = ca.sqrt(ca.fmax(0.0, 1.0 - ((x - valve.b) / (1.0 - valve.b)) ** 2))
    g = ca.if_else(x <= valve.b, 1.0, sub)
    return ca.sign(p_from - p_to) * valve.rho0 * np.sqrt(valve.T0 / T) * hi * g


def bench_flow(valve: Valve, T: float, u_max: float, p: ca.SX, w: ca.SX) -> ca.SX:
    """Chamber inflow of the bench valve (the simulated truth).

    Parameters
    ----------
    valve : design.params.Valve
        Supply and exhaust pressures ``p_s``, ``p_a`` [Pa], conductances ``C_max`` and ``C_leak``
        [m^3/(s Pa)], ISO 6358 constants.
    T : float
        Gas temperature [K].
    u_max : float
        Saturation of the spool voltage [V].
    p : casadi.SX
        Chamber pressure [Pa].
    w : casadi.SX
        Valve voltage [V]; clipped to [-u_max, u_max].

    Returns
    -------
    casadi.SX
        Mass flow into the chamber [kg/s]: leakage both ways plus the opening towards supply
        (w > 0) or exhaust (w < 0).

    References
    ----------
    .. [1] ``docs/valve-model.md``, "ISO 6358 orifices" and "bench valve".
    """
    w = ca.fmin(ca.fmax(w, -u_max), u_max)  # the spool saturates mechanically
    q_in = orifice(valve, T, valve.p_s, p)
    q_out = orifice(valve, T, p, valve.p_a)
    opening = ca.fabs(w) / u_max * valve.C_max
    return valve.C_leak * (q_in - q_out) + opening * ca.if_else(w > 0, q_in, -q_out)


@lru_cache(maxsize=8)
def _bench_function(valve: Valve, T: float, u_max: float) -> ca.Function:
    p, w = ca.SX.sym("p"), ca.SX.sym("w")
    return ca.Function("bench_flow", [p, w], [bench_flow(valve, T, u_max, p, w)])


def bench_flow_numeric(params: Params, p: np.ndarray, w: np.ndarray | float) -> np.ndarray:
    """Vectorised :func:`bench_flow` for numbers.

    Parameters
    ----------
    params : design.params.Params
        The parameter set (valve, plant temperature T [K], domain u_max [V]).
    p : numpy.ndarray
        Chamber pressures [Pa].
    w : numpy.ndarray or float
        Valve voltages [V], broadcast to ``p``'s shape.

    Returns
    -------
    numpy.ndarray
        Chamber inflow [kg/s], flat, one per pressure.
    """
    p = np.atleast_1d(np.asarray(p, dtype=float))
    w = np.broadcast_to(np.asarray(w, dtype=float), p.shape)
    f = _bench_function(params.valve, params.plant.T, params.domain.u_max)
    out = f.map(p.size)(p.reshape(1, -1), w.reshape(1, -1))
    return np.asarray(out).ravel()


def characteristic(params: Params, p: np.ndarray) -> dict[str, np.ndarray]:
    """Static characteristic of the bench valve, the data the polynomials are fitted to.

    Parameters
    ----------
    params : design.params.Params
        The parameter set.
    p : numpy.ndarray
        Chamber pressures [Pa].

    Returns
    -------
    dict of str to numpy.ndarray
        ``phi`` = q(p, 0) [kg/s]; ``psi_pos`` = (q(p, u_max) - q(p, 0)) / u_max and ``psi_neg`` =
        (q(p, 0) - q(p, -u_max)) / u_max [kg/(s V)].

    References
    ----------
    .. [1] ``docs/valve-model.md``: q(p, w) = phi(p) + psi(p, sign w) w.
    """
    um = params.domain.u_max
    q0 = bench_flow_numeric(params, p, 0.0)
    qp = bench_flow_numeric(params, p, um)
    qn = bench_flow_numeric(params, p, -um)
    return {"phi": q0, "psi_pos": (qp - q0) / um, "psi_neg": (q0 - qn) / um}


def polyval(coeffs: tuple[float, ...] | np.ndarray, p_pa: ca.SX | np.ndarray) -> ca.SX | np.ndarray:
    """Evaluate an ascending polynomial in bar at a pressure in Pa (Horner form).

    Parameters
    ----------
    coeffs : tuple of float or numpy.ndarray
        Ascending coefficients; the argument is the pressure in bar.
    p_pa : casadi.SX or numpy.ndarray
        Pressure [Pa].

    Returns
    -------
    casadi.SX or numpy.ndarray
        The polynomial's value, in the unit of the coefficients (kg/s for phi, kg/(s V) for psi).
    """
    x = p_pa / BAR
    acc = coeffs[-1]
    for c in coeffs[-2::-1]:
        acc = acc * x + c
    return acc


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit`: the polynomials and the data they came from."""

    fit: Fit
    p: np.ndarray
    truth: dict[str, np.ndarray]


def _residual(res: np.ndarray, truth: np.ndarray) -> Residual:
    # Relative figures are normalised by the characteristic's own scale:
    # phi and psi(+) cross zero, so a pointwise ratio is meaningless there. fsum: exactly rounded sums, the
    # same on every machine.
    rms = math.sqrt(math.fsum(float(r) ** 2 for r in res) / res.size)
    scale = math.sqrt(math.fsum(float(q) ** 2 for q in truth) / truth.size)
    return Residual(
        max_abs=float(np.max(np.abs(res))),
        rms_abs=rms,
        max_rel=float(np.max(np.abs(res)) / np.max(np.abs(truth))),
        rms_rel=rms / scale,
    )


def _exact_lstsq(x: np.ndarray, q: np.ndarray, order: int) -> np.ndarray:
    """Least-squares polynomial coefficients (ascending) solved in exact rational arithmetic.

    The normal equations of the float data are formed and solved without rounding, and the exact
    minimiser is rounded once to double: the coefficients do not depend on the machine's BLAS or LAPACK,
    whose blocking and SIMD paths change the last digits (and so the bytes of generated/).
    """
    xs = [Fraction(float(v)) for v in x]
    qs = [Fraction(float(v)) for v in q]
    n = order + 1
    powers = [[Fraction(1)] * len(xs)]
    for _ in range(2 * order):
        powers.append([a * b for a, b in zip(powers[-1], xs, strict=True)])
    moments = [sum(col, Fraction(0)) for col in powers]
    A = [[moments[i + j] for j in range(n)] + [sum((a * b for a, b in zip(powers[i], qs, strict=True)), Fraction(0))]
         for i in range(n)]
    for k in range(n):  # Gauss-Jordan; the Gram matrix is positive definite, so no pivot is zero
        piv = A[k][k]
        A[k] = [v / piv for v in A[k]]
        for i in range(n):
            if i != k and A[i][k]:
                f = A[i][k]
                A[i] = [a - f * b for a, b in zip(A[i], A[k], strict=True)]
    return np.array([float(A[i][n]) for i in range(n)])


def _positive_interval(c_pos: np.ndarray, c_neg: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """Largest interval around the range's middle where both psi fits are > 0 [bar].

    Roots are located by sign changes on a grid and bisection in plain double arithmetic (no eigenvalue
    solver), then rounded inward to 1e-6 bar, so the interval is the same on every machine.
    """
    grid = [lo + (hi - lo) * i / 6000 for i in range(6001)]
    cuts = [lo, hi]
    for c in (c_pos, c_neg):
        def val(x: float, c: np.ndarray = c) -> float:
            return float(polyval(tuple(float(v) for v in c), x * BAR))

        for a, b in zip(grid[:-1], grid[1:], strict=True):
            fa, fb = val(a), val(b)
            if fa == 0.0 and lo < a < hi:
                cuts.append(a)
            elif fa * fb < 0.0:
                for _ in range(60):
                    m = 0.5 * (a + b)
                    if val(m) * fa > 0.0:
                        a, fa = m, val(m)
                    else:
                        b = m
                cuts.append(0.5 * (a + b))
    cuts = sorted(set(cuts))
    best = (lo, lo)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        mid = np.array([0.5 * (a + b)]) * BAR
        if polyval(c_pos, mid)[0] > 0 and polyval(c_neg, mid)[0] > 0 and b - a > best[1] - best[0]:
            best = (a, b)
    a, b = best
    return (a if a == lo else math.ceil(a * 1e6) / 1e6), (b if b == hi else math.floor(b * 1e6) / 1e6)


def fit(params: Params) -> FitResult:
    """Least-squares fit of phi, psi(+), psi(-) as degree-5 polynomials in p [bar].

    The fit is over ``[domain.p_min, domain.p_max]`` at ``FIT_POINTS`` evenly spaced pressures. The
    least-squares problem is solved exactly in rational arithmetic and rounded once, so the coefficients
    are the same on every machine (a LAPACK solve changes their last digits with the CPU).

    Parameters
    ----------
    params : design.params.Params
        The parameter set (bench valve and pressure domain [Pa]; its own ``fit`` is not used).

    Returns
    -------
    FitResult
        The polynomials (ascending, argument in bar; phi in kg/s, psi in kg/(s V)) with their
        residuals and the interval [bar] where both psi fits are positive, plus the pressures [Pa]
        and the characteristic they were fitted to.

    References
    ----------
    .. [1] ``docs/valve-model.md``: the 5th-order fit of the bench valve's characteristic.
    """
    d = params.domain
    p = np.linspace(d.p_min, d.p_max, FIT_POINTS)
    truth = characteristic(params, p)
    coeffs: dict[str, np.ndarray] = {}
    residuals: dict[str, Residual] = {}
    for name, q in truth.items():
        c = _exact_lstsq(p / BAR, q, FIT_ORDER)
        coeffs[name] = c
        residuals[name] = _residual(polyval(c, p) - q, q)  # Horner, elementwise: no BLAS
    interval = _positive_interval(coeffs["psi_pos"], coeffs["psi_neg"], d.p_min / BAR, d.p_max / BAR)
    result = Fit(
        phi=tuple(float(x) for x in coeffs["phi"]),
        psi_pos=tuple(float(x) for x in coeffs["psi_pos"]),
        psi_neg=tuple(float(x) for x in coeffs["psi_neg"]),
        residual_phi=residuals["phi"],
        residual_psi_pos=residuals["psi_pos"],
        residual_psi_neg=residuals["psi_neg"],
        psi_positive_bar=interval,
    )
    return FitResult(fit=result, p=p, truth=truth)
