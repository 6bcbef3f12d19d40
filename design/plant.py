"""Symbolic model of the electropneumatic actuator, paper eq. (1).

State :math:`x = [p_N, p_P, v, y]` (the paper's order), input u [V],
disturbance :math:`F_{ext}` [N]:

.. math::

    \\dot x = f(x) + g(x, \\operatorname{sign} u)\\, u + d(x) F_{ext}, \\qquad h(x) = y
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca

from design.params import Params, fit_of
from design.valve import bench_flow, polyval

# Friction parameters of [plant], in this order: the step reads them from the run-time parameter struct.
FRICTION_NAMES = ("b_v", "F_c", "F_s", "v_s", "v_w")
STATE_NAMES = ("p_N", "p_P", "v", "y")
# What truth_rhs's spread may override.
SPREAD_KEYS = ("M", "V0", "S", "T", *FRICTION_NAMES, "phi_scale", "psi_scale", "p_s")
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


def supply_flows(params: Params, p: ca.SX, p_s: ca.SX | float | None = None) -> tuple[ca.SX, ca.SX]:
    """Leakage phi(p; p_s) and the supply port's gain psi(p, +; p_s) at a supply p_s other than the fit's.

    The fit was made at ``valve.p_s`` = p_s0. Orifice flow (ISO 6358) is homogeneous of degree 1 in
    the two pressures, so the supply port's gain scales exactly,

    .. math:: \\psi(p, +; p_s) = \\frac{p_s}{p_{s0}}\\, \\psi_{fit}\\Big(p\\, \\frac{p_{s0}}{p_s}, +\\Big),

    and the exhaust port does not see p_s. The leakage is the same orifice pair at the fraction
    :math:`\\kappa = C_{leak} u_{max} / C_{max}` of the opening's conductance, so only its supply part
    changes: :math:`\\varphi(p; p_s) = \\varphi_{fit}(p) + \\kappa\\,(\\psi(p, +; p_s) - \\psi_{fit}(p, +))`.
    For p <= p_s the argument stays in the fit's range [p_min p_s0 / p_s, p_s0].

    Parameters
    ----------
    params : Params
        Parameters with the ``[fit]`` polynomials and ``[valve]`` (p_s0 = p_s, C_leak, C_max).
    p : casadi.SX
        Chamber pressure [Pa].
    p_s : casadi.SX or float, optional
        Supply pressure [Pa]; default the fit's, p_s0 (the polynomials as fitted).

    Returns
    -------
    phi, psi_pos : casadi.SX
        Leakage flow [kg/s] and supply-port gain [kg/(s V)].

    References
    ----------
    .. [1] ISO 6358-1:2013 (flow proportional to the upstream pressure at a given pressure ratio).
    .. [2] docs/valve-model.md (the fitted polynomials).
    """
    fit, vp = fit_of(params), params.valve
    if p_s is None:
        return polyval(fit.phi, p), polyval(fit.psi_pos, p)
    ratio = vp.p_s / p_s  # the fit's supply over this one
    psi_pos = polyval(fit.psi_pos, p * ratio) / ratio
    kappa = vp.C_leak * params.domain.u_max / vp.C_max
    return polyval(fit.phi, p) + kappa * (psi_pos - polyval(fit.psi_pos, p)), psi_pos


def psi_of_sign(params: Params, p: ca.SX, s: ca.SX, p_s: ca.SX | float | None = None) -> ca.SX:
    """psi(p, s) for s in {+1, -1}: the polynomial of the port that ``s`` opens.

    Parameters
    ----------
    params : Params
        Parameters with the ``[fit]`` polynomials (ascending coefficients, argument in bar).
    p : casadi.SX
        Chamber pressure, Pa (converted to bar by :func:`design.valve.polyval`).
    s : casadi.SX
        sign w of the chamber's voltage, +1 or -1 (dimensionless).
    p_s : casadi.SX or float, optional
        Supply pressure [Pa] (:func:`supply_flows`); default the fit's.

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
    return 0.5 * (1 + s) * supply_flows(params, p, p_s)[1] + 0.5 * (1 - s) * polyval(fit.psi_neg, p)


def friction_force(v: ca.SX | float, b_v: ca.SX | float, F_c: ca.SX | float, F_s: ca.SX | float,
                   v_s: ca.SX | float, v_w: ca.SX | float) -> ca.SX | float:
    """Static seal friction of the carriage: viscous, Coulomb and Stribeck, smooth in v.

    .. math::

        F_f(v) = b_v v + \\Big(F_c + \\frac{F_s - F_c}{1 + (v / v_s)^2}\\Big)\\frac{v}{\\sqrt{v^2 + v_w^2}}

    The smooth sign :math:`v / \\sqrt{v^2 + v_w^2}` and the rational Stribeck peak use only
    + - * / and sqrt (correctly rounded in every C library), so the generated step stays bit-identical
    across targets; both are C-infinity, as the relative degree's derivatives need. With
    F_c = F_s = 0 it is the paper's viscous term b_v v.

    Parameters
    ----------
    v : casadi.SX or float
        Carriage velocity [m/s].
    b_v : casadi.SX or float
        Viscous coefficient [N/(m/s)].
    F_c, F_s : casadi.SX or float
        Coulomb and static (breakaway) force [N].
    v_s : casadi.SX or float
        Stribeck velocity [m/s].
    v_w : casadi.SX or float
        Width of the smooth sign [m/s].

    Returns
    -------
    casadi.SX or float
        Friction force [N], opposing the motion (the force balance subtracts it).

    References
    ----------
    .. [1] H. Olsson, K. J. Astrom, C. Canudas de Wit, M. Gafvert, P. Lischinsky, "Friction models and
       friction compensation", European Journal of Control 4(3), 1998 (static friction maps).
    .. [2] docs/specification.md, section 2, eq. (1) (the viscous term b_v v).
    """
    stribeck = F_c + (F_s - F_c) / (1.0 + (v / v_s) * (v / v_s))
    return b_v * v + stribeck * v / ca.sqrt(v * v + v_w * v_w)


def friction_values(params: Params) -> dict[str, float]:
    """The friction parameters of ``[plant]`` by name (:data:`FRICTION_NAMES`).

    Parameters
    ----------
    params : Params
        Loaded parameters.

    Returns
    -------
    dict of str to float
        b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s].
    """
    return {n: float(getattr(params.plant, n)) for n in FRICTION_NAMES}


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


def actuator(params: Params, friction: dict[str, ca.SX] | None = None,
             p_s: ca.SX | float | None = None) -> ControlAffine:
    """The actuator of eq. (1) with the fitted flow polynomials and seal friction, as CasADi SX.

    The force balance is :math:`M \\dot v = S (p_P - p_N) - F_f(v) - F_{ext}` with :func:`friction_force`;
    with F_c = F_s = 0 it is the paper's eq. (1).

    Parameters
    ----------
    params : Params
        Table I constants (SI), the friction parameters of ``[plant]`` and the ``[fit]`` flow polynomials
        (kg/s, kg/(s V)).
    friction : dict of str to casadi.SX, optional
        Symbols (or expressions) for the friction parameters :data:`FRICTION_NAMES`, in their units, in
        place of the file's numbers: the step takes them from its run-time parameters.
    p_s : casadi.SX or float, optional
        Supply pressure [Pa] (a symbol: the step's run-time parameter); default the fit's
        (:func:`supply_flows`).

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
    x = ca.SX.sym("x", 4)
    su = ca.SX.sym("su")
    p_N, p_P, v, y = x[0], x[1], x[2], x[3]
    V_P, V_N = volumes(params, y)
    krT = pl.k * pl.r * pl.T
    f = ca.vertcat(
        krT / V_N * (supply_flows(params, p_N, p_s)[0] + pl.S / (pl.r * pl.T) * p_N * v),
        krT / V_P * (supply_flows(params, p_P, p_s)[0] - pl.S / (pl.r * pl.T) * p_P * v),
        (pl.S * (p_P - p_N) - friction_force(v, **(friction or friction_values(params)))) / pl.M,
        v,
    )
    # u_P = u, u_N = -u: chamber N sees the opposite sign.
    g = ca.vertcat(-krT / V_N * psi_of_sign(params, p_N, -su, p_s), krT / V_P * psi_of_sign(params, p_P, su, p_s),
                   0, 0)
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
    symbols): any of ``M, V0, S, T`` in Table I units, the friction ``b_v, F_c, F_s, v_s, v_w``
    (:func:`friction_force`), the factors ``phi_scale``, ``psi_scale`` [1] on the leakage and
    on the opening flow, and the supply ``p_s`` [Pa] (the matched valve scales its polynomials as
    :func:`supply_flows` does).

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
        Truth parameter overrides: M [kg], V0 [m^3], S [m^2], T [K], b_v [N/(m/s)], F_c, F_s [N],
        v_s, v_w [m/s], phi_scale and psi_scale [1], p_s [Pa].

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
    unknown = sorted(set(sp) - set(SPREAD_KEYS))
    if unknown:
        raise ValueError(f"spread[{unknown[0]!r}]: unknown; allowed are {', '.join(SPREAD_KEYS)}")
    if valve not in ("poly", "iso"):
        raise ValueError(f"valve = {valve!r}: allowed values are ['poly', 'iso']")
    pl, dom, vp = params.plant, params.domain, params.valve
    M, V0, S, T = (sp.get(k, getattr(pl, k)) for k in ("M", "V0", "S", "T"))
    phi_scale, psi_scale = sp.get("phi_scale", 1.0), sp.get("psi_scale", 1.0)
    fr = {n: sp.get(n, getattr(pl, n)) for n in FRICTION_NAMES}
    F_f = friction_force(x[2], **fr)
    fit = fit_of(params)
    p_N, p_P, v, y = x[0], x[1], x[2], x[3]
    u = ca.fmin(ca.fmax(u, -dom.u_max), dom.u_max)
    p_s = sp.get("p_s", vp.p_s)
    vt = replace(vp, p_s=p_s)  # the bench's supply (a shop's varies between about 5 and 7 bar)

    def flow(p: ca.SX, w: ca.SX) -> ca.SX:
        if valve == "iso":
            leak = bench_flow(vt, pl.T, dom.u_max, p, 0 * w)
            return phi_scale * leak + psi_scale * (bench_flow(vt, pl.T, dom.u_max, p, w) - leak)
        # Polynomials are valid on [p_min, p_max] only; hold them outside. Gas flows
        # from high to low pressure, as through the ISO valve's orifices: the open
        # exhaust port lets gas out only above p_a (and in below it), the supply port
        # lets gas in only below p_s (and out above it). The fitted psi does not reach 0
        # at the ends (valve-model.md), so each port's flow changes sign linearly over
        # the last FADE of the pressure span around its own pressure.
        sup = "p_s" in sp
        pc = ca.fmin(ca.fmax(p, dom.p_min), ca.fmin(dom.p_max, p_s) if sup else dom.p_max)
        band = FADE * (p_s - vp.p_a)
        to_exhaust = ca.fmin(1.0, ca.fmax(-1.0, (p - vp.p_a) / band))
        from_supply = ca.fmin(1.0, ca.fmax(-1.0, (p_s - p) / band))
        phi_p, psi_p = supply_flows(params, pc, p_s if sup else None)
        port = ca.if_else(w >= 0, psi_p * w * from_supply, polyval(fit.psi_neg, pc) * w * to_exhaust)
        return phi_scale * phi_p + psi_scale * port

    V_P, V_N = V0 + S * y, V0 - S * y
    krT = pl.k * pl.r * T
    # Mechanical end stops (spring-damper, acting only in contact) keep |y| near y_stop.
    over = ca.fmax(0.0, y - pl.y_stop) - ca.fmax(0.0, -y - pl.y_stop)
    F_stop = -pl.k_stop * over - pl.c_stop * v * ca.if_else(over != 0, 1.0, 0.0)
    return ca.vertcat(
        krT / V_N * (flow(p_N, -u) + S / (pl.r * T) * p_N * v),
        krT / V_P * (flow(p_P, u) - S / (pl.r * T) * p_P * v),
        (S * (p_P - p_N) - F_f - F_ext + F_stop) / M,
        v,
    )


# --- Dynamic (LuGre) seal friction: a harder truth plant, never part of the controller's model --------

def lugre_g(v: ca.SX | float, F_c: ca.SX | float, F_s: ca.SX | float, v_s: ca.SX | float) -> ca.SX | float:
    """The LuGre model's steady-state friction level g(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2) [N].

    Truth side only: exp is fine here (the generated step, which must stay bit-identical across C
    libraries, never sees it).

    Parameters
    ----------
    v : casadi.SX or float
        Carriage velocity [m/s].
    F_c, F_s : casadi.SX or float
        Coulomb and static (breakaway) force [N], both > 0.
    v_s : casadi.SX or float
        Stribeck velocity [m/s].

    Returns
    -------
    casadi.SX or float
        g(v) [N], between F_c and F_s.

    References
    ----------
    .. [1] C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, "A new model for control of systems
       with friction", IEEE Transactions on Automatic Control 40(3), 419-425, 1995, eqs. (2)-(4).
    """
    return F_c + (F_s - F_c) * ca.exp(-(v / v_s) * (v / v_s))


def lugre_friction(v: ca.SX, z: ca.SX, b_v: ca.SX | float, F_c: ca.SX | float, F_s: ca.SX | float,
                   v_s: ca.SX | float, sigma0: ca.SX | float, sigma1: ca.SX | float) -> tuple[ca.SX, ca.SX]:
    """LuGre friction: the force and the bristle state's rate.

    .. math::

        \\dot z = v - \\sigma_0 \\frac{|v|}{g(v)} z, \\qquad F = \\sigma_0 z + \\sigma_1 \\dot z + b_v v

    At constant v, z settles to g(v) sign(v) / sigma0 and F to g(v) sign(v) + b_v v (the static map);
    at rest a force below F_c deflects the bristles by about F / sigma0 (presliding) instead of sliding.

    Parameters
    ----------
    v : casadi.SX
        Carriage velocity [m/s].
    z : casadi.SX
        Mean bristle deflection [m].
    b_v : casadi.SX or float
        Viscous coefficient (the paper's sigma2) [N/(m/s)].
    F_c, F_s : casadi.SX or float
        Coulomb and static force [N], both > 0 (g(v) divides).
    v_s : casadi.SX or float
        Stribeck velocity [m/s].
    sigma0 : casadi.SX or float
        Bristle stiffness [N/m].
    sigma1 : casadi.SX or float
        Bristle damping [N s/m].

    Returns
    -------
    F : casadi.SX
        Friction force [N], opposing the motion (the force balance subtracts it).
    dz : casadi.SX
        dz/dt [m/s].

    References
    ----------
    .. [1] C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, "A new model for control of systems
       with friction", IEEE Transactions on Automatic Control 40(3), 419-425, 1995.
    """
    dz = v - sigma0 * ca.fabs(v) / lugre_g(v, F_c, F_s, v_s) * z
    return sigma0 * z + sigma1 * dz + b_v * v, dz


def lugre_truth_rhs(params: Params, x: ca.SX, u: ca.SX, F_ext: ca.SX, valve: str,
                    spread: dict[str, ca.SX | float] | None = None, *, sigma0: ca.SX | float,
                    sigma1: ca.SX | float) -> ca.SX:
    """:func:`truth_rhs` with LuGre friction (:func:`lugre_friction`) in place of the static map.

    The state gains the bristle deflection z: x = [p_N, p_P, v, y, z]. The pneumatics, the valve and
    the end stops are :func:`truth_rhs`'s (evaluated without its Coulomb and Stribeck terms, so that
    only b_v v of the static map remains, LuGre's viscous term); ``spread``'s b_v, F_c, F_s and v_s
    are LuGre's (v_w, the static map's smoothing width, is not used).

    Parameters
    ----------
    params : Params
        As :func:`truth_rhs`.
    x : casadi.SX
        State [p_N, p_P, v, y, z], in Pa, Pa, m/s, m, m.
    u : casadi.SX
        Control voltage, V.
    F_ext : casadi.SX
        External force, N.
    valve : str
        ``"poly"`` or ``"iso"``.
    spread : dict of str to casadi.SX or float, optional
        As :func:`truth_rhs`; F_c and F_s must be > 0.
    sigma0 : casadi.SX or float
        Bristle stiffness [N/m], > 0.
    sigma1 : casadi.SX or float
        Bristle damping [N s/m], >= 0.

    Returns
    -------
    casadi.SX
        dx/dt, 5 x 1, in Pa/s, Pa/s, m/s^2, m/s, m/s.

    Raises
    ------
    ValueError
        For a numeric F_c or F_s <= 0, sigma0 <= 0 or sigma1 < 0, or as :func:`truth_rhs`.

    References
    ----------
    .. [1] C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, "A new model for control of systems
       with friction", IEEE Transactions on Automatic Control 40(3), 419-425, 1995.
    """
    sp = dict(spread or {})
    pl = params.plant
    fr = {n: sp.get(n, getattr(pl, n)) for n in ("b_v", "F_c", "F_s", "v_s")}
    for name, value, lo_open in (("F_c", fr["F_c"], True), ("F_s", fr["F_s"], True), ("sigma0", sigma0, True),
                                 ("sigma1", sigma1, False)):
        if isinstance(value, int | float) and not (value > 0 if lo_open else value >= 0):
            raise ValueError(f"LuGre {name} = {value!r}: allowed range is {'(0' if lo_open else '[0'}, inf)")
    base = truth_rhs(params, x[0:4], u, F_ext, valve, spread={**sp, "F_c": 0.0, "F_s": 0.0})
    F_l, dz = lugre_friction(x[2], x[4], 0.0, fr["F_c"], fr["F_s"], fr["v_s"], sigma0, sigma1)
    M = sp.get("M", pl.M)
    return ca.vertcat(base[0], base[1], base[2] - F_l / M, base[3], dz)
