"""Symbolic model of the electropneumatic actuator, paper eq. (1).

State :math:`x = [p_N, p_P, v, y]` (the paper's order), input u [V],
disturbance :math:`F_{ext}` [N]:

.. math::

    \\dot x = f(x) + g(x, \\operatorname{sign} u)\\, u + d(x) F_{ext}, \\qquad h(x) = y
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from design.params import Params, fit_of
from design.valve import bench_flow, polyval

STATE_NAMES = ("p_N", "p_P", "v", "y")
STATE_UNITS = ("Pa", "Pa", "m/s", "m")
FADE = 0.01  # 1: matched truth plant, fraction of p_s - p_a over which a port's flow fades to 0 at its end


@dataclass(frozen=True)
class ControlAffine:
    """A control-affine SISO system with a disturbance direction.

    ``g`` may depend on the symbol ``su`` (sign of u, +1 or -1): the valve's
    flow gain differs between filling and exhausting.

    Attributes
    ----------
    x : casadi.SX
        State symbols [p_N, p_P, v, y], 4 x 1, in Pa, Pa, m/s, m.
    su : casadi.SX
        Symbol of sign u, +1 or -1 (dimensionless).
    f : casadi.SX
        Drift, 4 x 1, in Pa/s, Pa/s, m/s^2, m/s.
    g : casadi.SX
        Input field, 4 x 1, in Pa/(s V), Pa/(s V), (m/s^2)/V, m/(s V).
    d : casadi.SX
        Disturbance direction of F_ext, 4 x 1, in Pa/(s N), Pa/(s N), (m/s^2)/N, m/(s N).
    h : casadi.SX
        Output y, in m.

    References
    ----------
    .. [1] docs/specification.md, section 2, eq. (1) (control-affine form).
    """

    x: ca.SX
    su: ca.SX
    f: ca.SX
    g: ca.SX
    d: ca.SX
    h: ca.SX


def psi_of_sign(params: Params, p: ca.SX, s: ca.SX) -> ca.SX:
    """psi(p, s) for s in {+1, -1}: the polynomial of the port that ``s`` opens.

    Parameters
    ----------
    params : Params
        Parameters with the ``[fit]`` polynomials (ascending coefficients, argument in bar).
    p : casadi.SX
        Chamber pressure, Pa (converted to bar by :func:`design.valve.polyval`).
    s : casadi.SX
        sign w of the chamber's voltage, +1 or -1 (dimensionless).

    Returns
    -------
    casadi.SX
        Flow gain psi(p, s), kg/(s V).

    References
    ----------
    .. [1] docs/specification.md, section 2 (q(p, w) = phi(p) + psi(p, sign w) w);
       docs/valve-model.md.
    """
    fit = fit_of(params)
    return 0.5 * (1 + s) * polyval(fit.psi_pos, p) + 0.5 * (1 - s) * polyval(fit.psi_neg, p)


def volumes(params: Params, y: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Chamber volumes V_P(y), V_N(y) [m^3].

    Parameters
    ----------
    params : Params
        Plant constants V0 [m^3] and S [m^2].
    y : casadi.SX
        Carriage position, m.

    Returns
    -------
    V_P, V_N : casadi.SX
        :math:`V_0 + S y` and :math:`V_0 - S y`, m^3.

    References
    ----------
    .. [1] docs/specification.md, section 2, eq. (1).
    """
    pl = params.plant
    return pl.V0 + pl.S * y, pl.V0 - pl.S * y


def actuator(params: Params) -> ControlAffine:
    """The actuator of eq. (1) with the fitted flow polynomials, as CasADi SX.

    Parameters
    ----------
    params : Params
        Table I constants (SI) and the ``[fit]`` flow polynomials (kg/s, kg/(s V)).

    Returns
    -------
    ControlAffine
        x = [p_N, p_P, v, y] [Pa, Pa, m/s, m], f [Pa/s, Pa/s, m/s^2, m/s], g per volt,
        d = [0, 0, -1/M, 0] [(m/s^2)/N], h = y [m].

    References
    ----------
    .. [1] docs/specification.md, section 2, eq. (1) and Table I.
    .. [2] The paper, eq. (1) and Table I.
    """
    pl = params.plant
    fit = fit_of(params)
    x = ca.SX.sym("x", 4)
    su = ca.SX.sym("su")
    p_N, p_P, v, y = x[0], x[1], x[2], x[3]
    V_P, V_N = volumes(params, y)
    krT = pl.k * pl.r * pl.T
    f = ca.vertcat(
        krT / V_N * (polyval(fit.phi, p_N) + pl.S / (pl.r * pl.T) * p_N * v),
        krT / V_P * (polyval(fit.phi, p_P) - pl.S / (pl.r * pl.T) * p_P * v),
        (pl.S * (p_P - p_N) - pl.b_v * v) / pl.M,
        v,
    )
    # u_P = u, u_N = -u: chamber N sees the opposite sign.
    g = ca.vertcat(-krT / V_N * psi_of_sign(params, p_N, -su), krT / V_P * psi_of_sign(params, p_P, su), 0, 0)
    d = ca.vertcat(0, 0, -1.0 / pl.M, 0)
    return ControlAffine(x=x, su=su, f=f, g=g, d=d, h=y)


def truth_rhs(params: Params, x: ca.SX, u: ca.SX, F_ext: ca.SX, valve: str,
              spread: dict[str, ca.SX | float] | None = None) -> ca.SX:
    """Right-hand side of the simulated bench, for valve ``"poly"`` or ``"iso"``.

    ``"poly"`` uses the controller's own polynomials (matched plant); ``"iso"``
    the ISO 6358 bench valve (mismatched). In both, no gas leaves a chamber at or
    below the exhaust pressure p_a and none enters at or above the supply p_s, so
    the chamber pressures stay in [p_a, p_s] whatever the input.

    ``spread`` overrides truth parameters for robustness studies (numbers or
    symbols): any of ``M, b_v, V0, S, T`` in Table I units, and the factors
    ``phi_scale``, ``psi_scale`` [1] on the leakage and on the opening flow.

    Parameters
    ----------
    params : Params
        Table I constants, domain (u_max [V], p_min, p_max [Pa]), valve (p_s, p_a [Pa]) and fits.
    x : casadi.SX
        State [p_N, p_P, v, y], in Pa, Pa, m/s, m.
    u : casadi.SX
        Control voltage, V (clipped to +-u_max).
    F_ext : casadi.SX
        External force, N.
    valve : str
        ``"poly"`` or ``"iso"``.
    spread : dict of str to casadi.SX or float, optional
        Truth parameter overrides: M [kg], b_v [N/(m/s)], V0 [m^3], S [m^2], T [K], phi_scale and
        psi_scale [1].

    Returns
    -------
    casadi.SX
        dx/dt, 4 x 1, in Pa/s, Pa/s, m/s^2, m/s (end stops included).

    Raises
    ------
    ValueError
        For an unknown ``spread`` key or ``valve``.

    References
    ----------
    .. [1] docs/specification.md, section 2, eq. (1).
    .. [2] docs/valve-model.md (ISO 6358 bench valve).
    """
    sp = dict(spread or {})
    unknown = sorted(set(sp) - {"M", "b_v", "V0", "S", "T", "phi_scale", "psi_scale"})
    if unknown:
        raise ValueError(f"spread[{unknown[0]!r}]: unknown; allowed are M, b_v, V0, S, T, phi_scale, psi_scale")
    if valve not in ("poly", "iso"):
        raise ValueError(f"valve = {valve!r}: allowed values are ['poly', 'iso']")
    pl, dom, vp = params.plant, params.domain, params.valve
    M, b_v, V0, S, T = (sp.get(k, getattr(pl, k)) for k in ("M", "b_v", "V0", "S", "T"))
    phi_scale, psi_scale = sp.get("phi_scale", 1.0), sp.get("psi_scale", 1.0)
    fit = fit_of(params)
    p_N, p_P, v, y = x[0], x[1], x[2], x[3]
    u = ca.fmin(ca.fmax(u, -dom.u_max), dom.u_max)

    def flow(p: ca.SX, w: ca.SX) -> ca.SX:
        if valve == "iso":
            leak = bench_flow(vp, pl.T, dom.u_max, p, 0 * w)
            return phi_scale * leak + psi_scale * (bench_flow(vp, pl.T, dom.u_max, p, w) - leak)
        # Polynomials are valid on [p_min, p_max] only; hold them outside. Gas flows
        # from high to low pressure, as through the ISO valve's orifices: the open
        # exhaust port lets gas out only above p_a (and in below it), the supply port
        # lets gas in only below p_s (and out above it). The fitted psi does not reach 0
        # at the ends (valve-model.md), so each port's flow changes sign linearly over
        # the last FADE of the pressure span around its own pressure.
        pc = ca.fmin(ca.fmax(p, dom.p_min), dom.p_max)
        band = FADE * (vp.p_s - vp.p_a)
        to_exhaust = ca.fmin(1.0, ca.fmax(-1.0, (p - vp.p_a) / band))
        from_supply = ca.fmin(1.0, ca.fmax(-1.0, (vp.p_s - p) / band))
        port = ca.if_else(w >= 0, polyval(fit.psi_pos, pc) * w * from_supply,
                          polyval(fit.psi_neg, pc) * w * to_exhaust)
        return phi_scale * polyval(fit.phi, pc) + psi_scale * port

    V_P, V_N = V0 + S * y, V0 - S * y
    krT = pl.k * pl.r * T
    # Mechanical end stops (spring-damper, acting only in contact) keep |y| near y_stop.
    over = ca.fmax(0.0, y - pl.y_stop) - ca.fmax(0.0, -y - pl.y_stop)
    F_stop = -pl.k_stop * over - pl.c_stop * v * ca.if_else(over != 0, 1.0, 0.0)
    return ca.vertcat(
        krT / V_N * (flow(p_N, -u) + S / (pl.r * T) * p_N * v),
        krT / V_P * (flow(p_P, u) - S / (pl.r * T) * p_P * v),
        (S * (p_P - p_N) - b_v * v - F_ext + F_stop) / M,
        v,
    )
