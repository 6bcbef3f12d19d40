"""Servodistributor flow: the ISO 6358 bench valve and its polynomial fit.

The bench valve is the simulated truth. The controller's model is the
5th-order polynomial fit of its static characteristic (valve-model.md):

.. math::

    q(p, w) = \\varphi(p) + \\psi(p, \\operatorname{sign} w)\\, w

with :math:`\\psi(p,+) = (q(p, 10) - q(p, 0))/10` and
:math:`\\psi(p,-) = (q(p, 0) - q(p, -10))/10`. Writing the fit into the parameter file and
plotting it are harness's (:mod:`harness.valve_fit`).

References
----------
.. [1] ISO 6358-1:2013, *Pneumatic fluid power -- Determination of flow-rate characteristics of
   components using compressible fluids*, part 1 (sonic conductance C, critical pressure ratio b).
.. [2] ``../shared/spec/valve-model.md``: the bench valve and its 5th-order fit.
"""

from __future__ import annotations

from dataclasses import dataclass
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
    .. [1] ``../shared/spec/valve-model.md``, "ISO 6358 orifices" and "bench valve".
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
    .. [1] ``../shared/spec/valve-model.md``: q(p, w) = phi(p) + psi(p, sign w) w.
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
    # phi and psi(+) cross zero, so a pointwise ratio is meaningless there.
    rms = float(np.sqrt(np.mean(res**2)))
    return Residual(
        max_abs=float(np.max(np.abs(res))),
        rms_abs=rms,
        max_rel=float(np.max(np.abs(res)) / np.max(np.abs(truth))),
        rms_rel=rms / float(np.sqrt(np.mean(truth**2))),
    )


def _positive_interval(c_pos: np.ndarray, c_neg: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """Largest interval around the range's middle where both psi fits are > 0 [bar]."""
    cuts = [lo, hi]
    for c in (c_pos, c_neg):
        for root in np.roots(c[::-1]):
            if abs(root.imag) < 1e-12 and lo < root.real < hi:
                cuts.append(float(root.real))
    cuts = sorted(set(cuts))
    best = (lo, lo)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        mid = np.array([0.5 * (a + b)]) * BAR
        if polyval(c_pos, mid)[0] > 0 and polyval(c_neg, mid)[0] > 0 and b - a > best[1] - best[0]:
            best = (a, b)
    return best


def fit(params: Params) -> FitResult:
    """Least-squares fit of phi, psi(+), psi(-) as degree-5 polynomials in p [bar].

    The fit is over ``[domain.p_min, domain.p_max]`` at ``FIT_POINTS`` evenly
    spaced pressures; deterministic, so the coefficients are reproducible.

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
    .. [1] ``../shared/spec/valve-model.md``: the 5th-order fit of the bench valve's characteristic.
    """
    d = params.domain
    p = np.linspace(d.p_min, d.p_max, FIT_POINTS)
    truth = characteristic(params, p)
    V = np.vander(p / BAR, FIT_ORDER + 1, increasing=True)
    coeffs: dict[str, np.ndarray] = {}
    residuals: dict[str, Residual] = {}
    for name, q in truth.items():
        c, *_ = np.linalg.lstsq(V, q, rcond=None)
        coeffs[name] = c
        residuals[name] = _residual(V @ c - q, q)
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
