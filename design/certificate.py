"""Relative-degree certificate of the actuator.

Three facts make the relative degree 3 over the operating domain ([1]_, [2]_, [3]_):

1. :math:`L_g h \\equiv 0` and :math:`L_g L_f h \\equiv 0`, shown symbolically: the
   engine's expressions are the constant zero, for either sign of u.
2. y, y' and y'' do not depend on u once u and F_ext act (the extended
   derivatives are built with u as a symbol and checked with ``depends_on``).
3. :math:`\\Phi = L_g L_f^2 h > 0`, bounded from below twice: by a dense grid
   (a sample), and by interval arithmetic over boxes, which bounds every point
   of each box and so is a proof. Interval evaluation runs the CasADi algorithm
   of Phi instruction by instruction on interval numbers. Two interval results
   are reported: the proof that Phi >= ``[certificate] phi_min`` (branch and
   bound that stops splitting a box once it is proved; ``certified_fraction``,
   ``certified_subdomain``), and a bracket L <= min Phi <= U of the minimum to
   the tolerance ``MIN_TOL`` (:func:`bound_minimum`), per sign of u.

The interval machinery has its own modules: outward-rounded arithmetic and the natural extension
in :mod:`design.interval` (why the bounds are rigorous is explained there), the mean-value form and
the branch and bound in :mod:`design.enclosure`; the report (:class:`Certificate`,
:func:`format_certificate`) in :mod:`design.certificate_report`. Their public names are re-exported
here.

Units: pressures in Pa, v in m/s, y in m, Phi in (m/s^3)/V.

References
----------
.. [1] docs/specification.md, section 3, eqs. (2)-(3): relative degree 3 and Phi; the
   certificate must say over which part of the domain Phi stays above a stated bound.
.. [2] "Practical implementation of a new robust third order sliding mode controller for an
   electropneumatic actuator with predefined convergence time", eqs. (1)-(3) and the operating
   domain of section II.
.. [3] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from design.certificate_report import Certificate, SignBound, format_certificate
from design.derived import ActuatorTerms, actuator_terms
from design.enclosure import (
    MAX_DEPTH,
    MIN_MAX_DEPTH,
    MIN_TOL,
    MinimumBound,
    bound_minimum,
    gradient_function,
    interval_bound,
    mean_value_form,
    prove_lower_bound,
)
from design.interval import Interval, interval_eval
from design.lie import is_identically_zero, lie
from design.params import Params
from design.plant import FRICTION_NAMES
from design.valve import characteristic

# Re-exported: the report dataclasses and the interval machinery lived here before they got their own modules.
__all__ = [
    "MAX_DEPTH",
    "MIN_MAX_DEPTH",
    "MIN_TOL",
    "Certificate",
    "Interval",
    "MinimumBound",
    "SignBound",
    "bound_minimum",
    "certify",
    "format_certificate",
    "gradient_function",
    "interval_bound",
    "interval_eval",
    "mean_value_form",
    "model_band",
]


def _u_free(terms: ActuatorTerms) -> bool:
    """y, y', y'' along f + g u + d F do not depend on u; y''' does."""
    m = terms.model
    u, F = ca.SX.sym("u"), ca.SX.sym("F")
    rhs = m.f + m.g * u + m.d * F
    e = m.h
    free = []
    for _ in range(3):
        free.append(not ca.depends_on(e, u))
        e = lie(e, rhs, m.x)  # F treated as constant: its derivatives cannot carry u
    return all(free) and bool(ca.depends_on(e, u))


@dataclass(frozen=True)
class SupplyProof:
    """Phi >= phi_min over a range of supply pressures (``valve.p_s_min`` < ``valve.p_s``).

    Attributes
    ----------
    p_s_range : (float, float)
        The supply range [Pa].
    proved : bool
        Phi >= phi_min on every chamber pressure in [domain.p_min, p_s] and every p_s of the range, both signs.
    min_lower, min_upper : float
        Bracket of the minimum of the relaxation (:func:`_supply_proof`), a lower bound of Phi over the set,
        [(m/s^3)/V].
    min_point : dict of str to float
        Where ``min_upper`` is taken, in the relaxation's coordinates: {p_N, p_P [Pa] (the supply chamber's
        entry is r = p p_s0 / p_s), y [m], p_s [Pa] (p_s_min)}.
    boxes : int
        Leaf boxes of the proof, both signs.
    """

    p_s_range: tuple[float, float]
    proved: bool
    min_lower: float
    min_upper: float
    min_point: dict[str, float]
    boxes: int


def _supply_proof(params: Params, min_tol: float) -> SupplyProof | None:
    """The proof over the supply range, on a relaxation that is again the fixed-supply box problem.

    Phi is eq. (3)'s :math:`\\frac{S k r T}{M}\\big(\\psi(p_P, s)/V_P + \\psi(p_N, -s)/V_N\\big)`, positive volumes
    (the loader checks V0 > S y_max). At a supply p_s the supply port's gain is
    :math:`\\lambda\\, \\psi_{fit}(r, +)` with :math:`\\lambda = p_s / p_{s0}` and :math:`r = p / \\lambda`
    (:func:`design.plant.supply_flows`); the step clamps p to [p_min, p_s], so r lies in
    [p_min / lambda, p_s0], inside the fit's domain [p_min, p_max], where psi_fit(+) > 0 (the loader checks
    fit.psi_positive_bar). So Phi >= the fixed-supply Phi with psi_fit(+) scaled by lambda_min = p_s_min / p_s0,
    at the point (r, p of the other chamber, y) of the domain: proving Phi_lambda_min >= phi_min on the
    domain proves Phi >= phi_min for every supply of the range.
    """
    vp, cert = params.valve, params.certificate
    if vp.p_s_min >= vp.p_s:
        return None
    fit = params.fit
    assert fit is not None
    lam = vp.p_s_min / vp.p_s
    relaxed = replace(params, fit=replace(fit, psi_pos=tuple(lam * c for c in fit.psi_pos)))
    terms = actuator_terms(relaxed, params.controller.decomposition)
    dom = params.domain
    boxes = _initial_boxes(dom.p_min, dom.p_max, dom.v_max, dom.y_max, cert.boxes)
    proved, leaves, best = True, 0, None
    for sgn in (1, -1):
        f = ca.Function("Phi_supply", [terms.model.x],
                        [ca.simplify(ca.substitute(terms.nf.Phi, terms.model.su, ca.SX(sgn)))])
        _, _, b_lo, ok = prove_lower_bound(f, *boxes, cert.phi_min)
        proved, leaves = proved and bool(np.all(ok)), leaves + len(b_lo)
        mb = bound_minimum(f, *boxes, tol=min_tol)
        if best is None or mb.upper < best.upper:
            best = mb
    assert best is not None
    return SupplyProof(p_s_range=(vp.p_s_min, vp.p_s), proved=proved, min_lower=best.lower, min_upper=best.upper,
                       min_point={**_state(best.upper_point), "p_s": vp.p_s_min}, boxes=leaves)


def _phi_friction_free(params: Params) -> bool:
    """Phi, built with symbols for the friction parameters, does not depend on them: the friction acts
    through f only (g[2] = 0), so one proof holds for every friction the step may be retuned to."""
    th = ca.SX.sym("friction", len(FRICTION_NAMES))
    t = actuator_terms(params, params.controller.decomposition,
                       friction={n: th[i] for i, n in enumerate(FRICTION_NAMES)})
    return not ca.depends_on(t.nf.Phi, th)


def _initial_boxes(p_lo: float, p_hi: float, v_max: float, y_max: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n x n x n boxes over (p_N, p_P, y) in [p_lo, p_hi]^2 x [-y_max, y_max], the whole v range in each
    (Phi has no v)."""
    pe = np.linspace(p_lo, p_hi, n + 1)
    ye = np.linspace(-y_max, y_max, n + 1)
    idx = np.array(list(itertools.product(range(n), range(n), range(n)))).T
    lo = np.vstack([pe[idx[0]], pe[idx[1]], np.full(idx.shape[1], -v_max), ye[idx[2]]])
    hi = np.vstack([pe[idx[0] + 1], pe[idx[1] + 1], np.full(idx.shape[1], v_max), ye[idx[2] + 1]])
    return lo, hi


BAND_STEP = 100.0  # Pa: a certified band is rounded inward to this (1 mbar), so the header's numbers read cleanly


def _model_band(params: Params, phi_fns: list[ca.Function], box: dict[str, list[float]],
                sub: dict[str, list[float]], domain_proved: bool) -> tuple[dict[str, list[float]], bool]:
    """The band the step clamps its model to, and whether Phi >= phi_min is proved on all of it.

    ``model_band = "domain"``: the domain, proved when every leaf of the domain's proof is. ``"certified"``:
    the certified sub-box rounded inward to :data:`BAND_STEP`, proved again on its own boxes, so the claim
    rests on a proof of that band and not on the trim's reasoning.
    """
    cert = params.certificate
    if cert.model_band == "domain":
        return box, domain_proved
    if not sub:
        return {}, False
    lo = math.ceil(sub["p_N"][0] / BAND_STEP) * BAND_STEP
    hi = math.floor(sub["p_N"][1] / BAND_STEP) * BAND_STEP
    if lo >= hi:
        return {}, False
    band = {"p_N": [lo, hi], "p_P": [lo, hi], "v": box["v"], "y": box["y"]}
    boxes = _initial_boxes(lo, hi, box["v"][1], box["y"][1], cert.boxes)
    return band, all(bool(np.all(prove_lower_bound(f, *boxes, cert.phi_min)[3])) for f in phi_fns)


def _state(x: np.ndarray) -> dict[str, float]:
    return {"p_N": float(x[0]), "p_P": float(x[1]), "y": float(x[3])}


def certify(params: Params, min_tol: float = MIN_TOL) -> Certificate:
    """Build the relative-degree certificate over the parameter file's domain.

    Parameters
    ----------
    params : Params
        Parameter file (domain in Pa, m/s, m; ``[certificate]`` settings, phi_min in (m/s^3)/V; fits).
    min_tol : float
        Target width U - L of the bracket of min Phi, per sign of u, in (m/s^3)/V.

    Returns
    -------
    Certificate
        The symbolic facts, Phi's bounds in (m/s^3)/V per sign and the certified sub-domain in Pa, m/s, m.

    References
    ----------
    .. [1] docs/specification.md, section 3, eqs. (2)-(3) (relative degree 3, Phi of eq. (3)).
    """
    terms = actuator_terms(params)
    m, nf = terms.model, terms.nf
    dom, cert = params.domain, params.certificate
    y_lim = dom.y_max
    box = {"p_N": [dom.p_min, dom.p_max], "p_P": [dom.p_min, dom.p_max],
           "v": [-dom.v_max, dom.v_max], "y": [-y_lim, y_lim]}

    lg_h_zero = is_identically_zero(nf.lglf[0])
    lg_lfh_zero = is_identically_zero(nf.lglf[1])

    # Grid over (p_N, p_P, y); Phi does not depend on v.
    n = cert.grid
    pg = np.linspace(dom.p_min, dom.p_max, n)
    yg = np.linspace(-y_lim, y_lim, max(5, n // 4))
    PN, PP, Y = (a.ravel() for a in np.meshgrid(pg, pg, yg, indexing="ij"))
    X = np.vstack([PN, PP, np.zeros_like(PN), Y])

    boxes0 = _initial_boxes(dom.p_min, dom.p_max, dom.v_max, dom.y_max, cert.boxes)
    signs = []
    phi_fns: list[ca.Function] = []
    unproved: list[tuple[np.ndarray, np.ndarray]] = []
    n_leaves = 0
    for s in (1, -1):
        phi_s = ca.Function("Phi_s", [m.x], [ca.simplify(ca.substitute(nf.Phi, m.su, ca.SX(s)))])
        phi_fns.append(phi_s)
        vals = np.asarray(phi_s.map(X.shape[1])(X)).ravel()
        k = int(np.argmin(vals))
        leaves_lo, leaves_hi, b_lo, proved = prove_lower_bound(phi_s, *boxes0, cert.phi_min)
        unproved.append((leaves_lo[:, ~proved], leaves_hi[:, ~proved]))
        n_leaves += len(b_lo)
        corner = {"p_N": dom.p_min if s > 0 else dom.p_max, "p_P": dom.p_max if s > 0 else dom.p_min}
        # Phi is smallest at the corner where the stroke makes the volumes largest.
        y_dense = np.linspace(-y_lim, y_lim, 1441)
        corner_vals = np.asarray(phi_s.map(y_dense.size)(
            np.vstack([np.full_like(y_dense, corner["p_N"]), np.full_like(y_dense, corner["p_P"]), 0 * y_dense,
                       y_dense])
        )).ravel()
        jy = int(np.argmin(corner_vals))
        corner["y"] = float(y_dense[jy])
        # Sharp bracket of the minimum; the grid and corner minimisers seed the incumbent U.
        seeds = np.array([[PN[k], corner["p_N"]], [PP[k], corner["p_P"]], [0.0, 0.0], [Y[k], corner["y"]]])
        mb = bound_minimum(phi_s, *boxes0, tol=min_tol, points=seeds)
        b_lo_box, b_hi_box = mb.lower_box
        signs.append(SignBound(
            sign=s,
            grid_min=float(vals[k]),
            grid_argmin={"p_N": float(PN[k]), "p_P": float(PP[k]), "y": float(Y[k])},
            interval_min=mb.lower,
            interval_argmin_box={"p_N": [float(b_lo_box[0]), float(b_hi_box[0])],
                                 "p_P": [float(b_lo_box[1]), float(b_hi_box[1])],
                                 "y": [float(b_lo_box[3]), float(b_hi_box[3])]},
            corner=corner,
            corner_phi=float(corner_vals[jy]),
            min_upper=mb.upper,
            min_upper_point=_state(mb.upper_point),
            min_tol=mb.tol,
            min_converged=mb.converged,
            min_boxes=mb.boxes,
            proof_leaf_min=float(np.min(b_lo)),
        ))

    # Smallest symmetric pressure trim t that removes every box not proved from the open sub-box
    # (p_min + t, p_max - t)^2: a box is outside once it is outside in ONE pressure, so a box needs
    # t >= min over p_N, p_P of its distance min(hi - p_min, p_max - lo) into the domain. The closed
    # sub-box follows by continuity of Phi.
    span = dom.p_max - dom.p_min
    trim = 0.0
    for u_lo, u_hi in unproved:
        if u_lo.shape[1]:
            need = np.minimum(np.minimum(u_hi[0] - dom.p_min, dom.p_max - u_lo[0]),
                              np.minimum(u_hi[1] - dom.p_min, dom.p_max - u_lo[1]))
            trim = max(trim, float(np.max(need)))
    sub = {"p_N": [dom.p_min + trim, dom.p_max - trim], "p_P": [dom.p_min + trim, dom.p_max - trim],
           "v": box["v"], "y": box["y"]} if trim < span / 2 else {}
    vol = sum(float(np.sum(np.prod((u_hi - u_lo)[[0, 1, 3]], axis=0))) for u_lo, u_hi in unproved)
    fraction = 1.0 - vol / (span * span * 2 * y_lim) / 2

    friction_free = _phi_friction_free(params)
    symbolic_ok = (nf.r == 3 and lg_h_zero and lg_lfh_zero and not is_identically_zero(nf.lglf[2])
                   and _u_free(terms) and friction_free)
    band, band_proved = _model_band(params, phi_fns, box, sub, all(u_lo.shape[1] == 0 for u_lo, _ in unproved))
    supply = _supply_proof(params, min_tol)
    ends = np.array([dom.p_min, dom.p_max])
    ch = characteristic(params, ends)
    truth = {"psi_pos_at_p_max": float(ch["psi_pos"][1]), "psi_neg_at_p_min": float(ch["psi_neg"][0])}

    return Certificate(
        truth_psi_at_ends=truth,
        relative_degree=nf.r,
        lg_h_zero=lg_h_zero,
        lg_lfh_zero=lg_lfh_zero,
        lglf2h_nonzero=not is_identically_zero(nf.lglf[2]),
        u_free_derivatives=_u_free(terms),
        phi_friction_free=friction_free,
        model_band=band,
        model_band_source=cert.model_band,
        passed=symbolic_ok and band_proved and (supply is None or supply.proved),
        supply=supply,
        phi_min_bound=cert.phi_min,
        signs=(signs[0], signs[1]),
        domain=box,
        certified_subdomain=sub,
        certified_fraction=fraction,
        boxes=n_leaves,
    )


@lru_cache(maxsize=16)
def _certified(params: Params) -> Certificate:
    return certify(params)


def model_band(params: Params) -> tuple[float, float]:
    """The chamber-pressure band [Pa] the step clamps its model to (``[certificate] model_band``).

    ``"domain"``: [domain.p_min, domain.p_max], with no proof run here (``verify`` and ``python -m codegen``
    refuse a domain the certificate does not cover). ``"certified"``: the band :func:`certify` proves
    Phi >= phi_min on (cached per parameter set).

    Parameters
    ----------
    params : Params
        Loaded parameters (domain in Pa, ``[certificate]``).

    Returns
    -------
    (float, float)
        Lower and upper end of the band, Pa, the same for p_N and p_P.

    Raises
    ------
    ValueError
        With ``"certified"`` when no pressure band is certified.
    """
    if params.certificate.model_band == "domain":
        return params.domain.p_min, params.domain.p_max
    c = _certified(params)
    if not c.passed:
        raise ValueError(f"certificate.model_band = 'certified': no pressure band around the domain's centre has "
                         f"Phi >= certificate.phi_min = {params.certificate.phi_min:g} (m/s^3)/V proved")
    lo, hi = c.model_band["p_N"]
    return lo, hi
