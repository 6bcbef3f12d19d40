"""The relative-degree certificate's report: its dataclasses and their readable text.

:func:`design.certificate.certify` builds a :class:`Certificate` (the certificate of [1]_);
:func:`format_certificate` prints it for ``make verify`` and the codegen report,
:meth:`Certificate.as_json` serialises it. Units: Pa, m/s, m, Phi in (m/s^3)/V (shown in bar and mm by
:func:`format_certificate`).

References
----------
.. [1] docs/specification.md, section 3, eqs. (2)-(3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class SignBound:
    """Bounds of Phi for one sign of u [(m/s^3)/V].

    ``interval_min`` is the certified lower bound L of min Phi from :func:`bound_minimum`
    (``interval_argmin_box`` the leaf where it is attained) and ``min_upper`` the certified
    upper bound U at the point ``min_upper_point``: L <= min Phi <= U, U - L <= ``min_tol``
    when ``min_converged``. ``proof_leaf_min`` is the smallest lower end over the leaves of
    the Phi >= phi_min proof, which stops splitting a box as soon as it is proved: it shows
    the proof's margin, not the minimum.

    Attributes
    ----------
    sign : int
        sign u, +1 or -1 (dimensionless).
    grid_min : float
        Smallest Phi on the grid, (m/s^3)/V.
    grid_argmin : dict of str to float
        Where ``grid_min`` is taken: {p_N, p_P [Pa], y [m]}.
    interval_min : float
        Certified lower bound L <= min Phi, (m/s^3)/V.
    interval_argmin_box : dict of str to list of float
        The leaf where L is attained: {p_N, p_P [Pa], y [m]: [lo, hi]}.
    corner : dict of str to float
        The vanishing corner {p_N, p_P [Pa], y [m]}, y where Phi is smallest along it.
    corner_phi : float
        Phi at ``corner``, (m/s^3)/V.
    min_upper : float
        Certified upper bound U >= min Phi, (m/s^3)/V.
    min_upper_point : dict of str to float
        Where U is taken: {p_N, p_P [Pa], y [m]}.
    min_tol : float
        Target width of [L, U], (m/s^3)/V.
    min_converged : bool
        U - L <= ``min_tol``.
    min_boxes : int
        Boxes processed by :func:`bound_minimum` (dimensionless).
    proof_leaf_min : float
        Smallest lower end over the proof's leaves, (m/s^3)/V.
    """

    sign: int
    grid_min: float
    grid_argmin: dict[str, float]
    interval_min: float
    interval_argmin_box: dict[str, list[float]]
    corner: dict[str, float]
    corner_phi: float
    min_upper: float
    min_upper_point: dict[str, float]
    min_tol: float
    min_converged: bool
    min_boxes: int
    proof_leaf_min: float


@dataclass(frozen=True)
class Certificate:
    """Everything ``python -m design verify`` reports.

    Attributes
    ----------
    relative_degree : int
        r from the Lie engine (dimensionless; 3).
    lg_h_zero, lg_lfh_zero, lglf2h_nonzero : bool
        :math:`L_g h \\equiv 0`, :math:`L_g L_f h \\equiv 0`, :math:`L_g L_f^2 h \\not\\equiv 0`.
    u_free_derivatives : bool
        y, y', y'' are free of u and y''' depends on u.
    phi_min_bound : float
        The bound ``[certificate] phi_min`` to prove, (m/s^3)/V.
    signs : (SignBound, SignBound)
        Bounds of Phi for sign u = +1 and -1.
    domain : dict of str to list of float
        The operating domain {p_N, p_P [Pa], v [m/s], y [m]: [lo, hi]}.
    truth_psi_at_ends : dict of str to float
        The ISO 6358 bench valve's flow gains at the vanishing corners, kg/(s V).
    certified_subdomain : dict of str to list of float
        Symmetric pressure sub-box on which Phi >= phi_min is proved (keys and units of ``domain``);
        empty when there is none.
    certified_fraction : float
        Fraction of the domain's volume covered by proved boxes, both signs (dimensionless, 0..1).
    boxes : int
        Leaf boxes of the proofs, both signs (dimensionless).
    phi_friction_free : bool
        Phi, built with symbols for the friction parameters, does not depend on them, so the bound
        holds whatever friction the step is retuned to.
    model_band : dict of str to list of float
        The box the step clamps its model to (keys and units of ``domain``): the domain, or with
        ``model_band_source = "certified"`` the certified pressure band; empty when none is certified.
    model_band_source : str
        ``"domain"`` or ``"certified"`` (``[certificate] model_band``).
    supply : SupplyProof or None
        The proof over the supply range (``design.certificate.SupplyProof``) when ``valve.p_s_min`` <
        ``valve.p_s``; None for a fixed supply.
    passed : bool
        The verdict: relative degree 3 shown symbolically and Phi >= ``phi_min_bound`` proved on all of
        ``model_band``, both signs.
    """

    relative_degree: int
    lg_h_zero: bool
    lg_lfh_zero: bool
    lglf2h_nonzero: bool
    u_free_derivatives: bool
    phi_min_bound: float
    signs: tuple[SignBound, SignBound]
    domain: dict[str, list[float]]
    truth_psi_at_ends: dict[str, float]
    certified_subdomain: dict[str, list[float]]
    certified_fraction: float
    boxes: int
    phi_friction_free: bool
    model_band: dict[str, list[float]]
    model_band_source: str
    passed: bool
    supply: Any = None

    def as_json(self) -> dict[str, Any]:
        """The certificate as a JSON-ready dict.

        Returns
        -------
        dict of str to Any
            Every field, nested per sign; units as in the attributes (Pa, m/s, m, (m/s^3)/V), listed
            under ``"units"``.
        """
        return {
            "relative_degree": self.relative_degree,
            "lg_h_zero": self.lg_h_zero,
            "lg_lfh_zero": self.lg_lfh_zero,
            "lglf2h_nonzero": self.lglf2h_nonzero,
            "u_free_derivatives": self.u_free_derivatives,
            "phi_min": {
                ("positive" if s.sign > 0 else "negative"): {
                    "grid_min": s.grid_min,
                    "grid_argmin": s.grid_argmin,
                    "interval_lower_bound": s.interval_min,
                    "interval_argmin_box": s.interval_argmin_box,
                    "min_bracket": {
                        "lower": s.interval_min,
                        "upper": s.min_upper,
                        "upper_point": s.min_upper_point,
                        "gap": s.min_upper - s.interval_min,
                        "tol": s.min_tol,
                        "converged": s.min_converged,
                        "boxes_processed": s.min_boxes,
                    },
                    "proof_leaf_min": s.proof_leaf_min,
                    "vanishing_corner": s.corner,
                    "phi_at_corner": s.corner_phi,
                }
                for s in self.signs
            },
            "phi_bound": self.phi_min_bound,
            "certified_subdomain": self.certified_subdomain,
            "certified_fraction": self.certified_fraction,
            "interval_boxes": self.boxes,
            "phi_friction_free": self.phi_friction_free,
            "model_band": self.model_band,
            "model_band_source": self.model_band_source,
            "passed": self.passed,
            "supply": None if self.supply is None else {
                "p_s_range": list(self.supply.p_s_range), "proved": self.supply.proved,
                "min_lower": self.supply.min_lower, "min_upper": self.supply.min_upper,
                "min_point": self.supply.min_point, "boxes": self.supply.boxes},
            "verdict": verdict(self),
            "domain": self.domain,
            "truth_psi_at_ends": self.truth_psi_at_ends,
            "units": {"p_N": "Pa", "p_P": "Pa", "v": "m/s", "y": "m", "Phi": "(m/s^3)/V"},
        }


def format_certificate(c: Certificate) -> str:
    """Readable text of the certificate, for ``make verify``.

    Parameters
    ----------
    c : Certificate
        The certificate (SI units).

    Returns
    -------
    str
        Several lines; pressures shown in bar, y in mm, v in m/s, Phi in (m/s^3)/V.
    """
    bar = 1e5
    lines = [
        "Relative-degree certificate: electropneumatic actuator, output h = y",
        f"  domain: p_N, p_P in [{c.domain['p_N'][0] / bar:g}, {c.domain['p_N'][1] / bar:g}] bar, "
        f"|v| <= {c.domain['v'][1]:g} m/s, |y| <= {c.domain['y'][1] * 1e3:g} mm",
        f"  L_g h          identically zero: {c.lg_h_zero}",
        f"  L_g L_f h      identically zero: {c.lg_lfh_zero}",
        f"  L_g L_f^2 h    not identically zero: {c.lglf2h_nonzero}",
        f"  y, y', y'' free of u; y''' depends on u: {c.u_free_derivatives}",
        f"  => relative degree r = {c.relative_degree}",
        f"  Phi free of the friction parameters (b_v, F_c, F_s, v_s, v_w; symbolic): {c.phi_friction_free}",
        "  Phi = L_g L_f^2 h [(m/s^3)/V]: sampled and certified bounds of its minimum",
    ]
    for s in c.signs:
        g = s.grid_argmin
        lines += [
            f"    sign u = {s.sign:+d}: grid min {s.grid_min:10.3f} at p_N = {g['p_N'] / bar:.3f} bar, "
            f"p_P = {g['p_P'] / bar:.3f} bar, y = {g['y'] * 1e3:+.1f} mm",
            f"                 min Phi in [L, U] = [{s.interval_min:.4f}, {s.min_upper:.4f}] "
            f"(interval branch and bound, U - L = {s.min_upper - s.interval_min:.2g}"
            f"{' <= ' if s.min_converged else ' > '}tol {s.min_tol:g}, {s.min_boxes} boxes processed)",
            f"                 U is Phi at p_N = {s.min_upper_point['p_N'] / bar:.3f} bar, "
            f"p_P = {s.min_upper_point['p_P'] / bar:.3f} bar, y = {s.min_upper_point['y'] * 1e3:+.2f} mm",
            f"                 vanishing corner p_N = {s.corner['p_N'] / bar:g} bar, "
            f"p_P = {s.corner['p_P'] / bar:g} bar,"
            f" y = {s.corner['y'] * 1e3:+g} mm: Phi = {s.corner_phi:.3f}",
        ]
    if c.certified_subdomain:
        sd = c.certified_subdomain
        lines.append(f"  Phi >= {c.phi_min_bound:g} proved (interval arithmetic, both signs, {c.boxes} leaf boxes) "
                     f"on p_N, p_P in [{sd['p_N'][0] / bar:.3f}, {sd['p_N'][1] / bar:.3f}] bar, whole stroke")
    else:
        lines.append(f"  Phi >= {c.phi_min_bound:g}: no symmetric pressure sub-box certified")
    t = c.truth_psi_at_ends
    lines.append(f"  ISO 6358 bench valve: psi(p_max, +) = {t['psi_pos_at_p_max']:.3g}, psi(p_min, -) = "
                 f"{t['psi_neg_at_p_min']:.3g} kg/(s V): the true Phi vanishes at those corners; the fitted "
                 "polynomials do not reach 0 there")
    lines.append(f"  certified boxes: {percent_floor(c.certified_fraction)} of the domain "
                 f"(Phi >= {c.phi_min_bound:g}, both signs)")
    lines.append("  model band (the step clamps its model's pressures to it): " + _band_text(c))
    if c.supply is not None:
        sp, pt = c.supply, c.supply.min_point
        lines.append(f"  supply p_s in [{sp.p_s_range[0] / bar:g}, {sp.p_s_range[1] / bar:g}] bar (run-time tunable; "
                     f"the model's pressures clamped to [p_min, p_s]): Phi >= {c.phi_min_bound:g} "
                     f"{'proved' if sp.proved else 'NOT proved'} ({sp.boxes} leaf boxes); min Phi >= the relaxation's "
                     f"min in "
                     f"[{sp.min_lower:.4f}, {sp.min_upper:.4f}] at p_s = {pt['p_s'] / bar:.3f} bar, "
                     f"p_N = {pt['p_N'] / bar:.3f} bar, p_P = {pt['p_P'] / bar:.3f} bar, y = {pt['y'] * 1e3:+.2f} mm")
    lines.append(verdict(c))
    return "\n".join(lines)


def percent_floor(fraction: float) -> str:
    """A fraction as a percentage rounded down, so that anything short of all never reads as 100 %.

    Parameters
    ----------
    fraction : float
        Between 0 and 1 (dimensionless).

    Returns
    -------
    str
        ``"100 %"`` only for 1 exactly; otherwise three decimals rounded down and the part not covered,
        e.g. ``"99.994 % (0.0058 % not proved)"``.
    """
    if fraction >= 1.0:
        return "100 %"
    return f"{math.floor(fraction * 1e5) / 1e3:.3f} % ({100 * (1 - fraction):.3g} % not proved)"


def _band_text(c: Certificate) -> str:
    bar = 1e5
    if not c.model_band:
        return "none certified"
    b = c.model_band
    what = "the domain" if c.model_band_source == "domain" else "the certified sub-domain ([certificate] model_band)"
    return (f"p_N, p_P in [{b['p_N'][0] / bar:.5g}, {b['p_N'][1] / bar:.5g}] bar, |y| <= {b['y'][1] * 1e3:g} mm "
            f"({what})")


def verdict(c: Certificate) -> str:
    """One line: PASS, or FAIL with the bound, the minimum and where it is taken.

    Parameters
    ----------
    c : Certificate
        The certificate.

    Returns
    -------
    str
        ``"PASS: ..."`` or ``"FAIL: ..."``; pressures in bar, y in mm, Phi in (m/s^3)/V.
    """
    bar = 1e5
    symbolic = c.relative_degree == 3 and c.lg_h_zero and c.lg_lfh_zero and c.lglf2h_nonzero \
        and c.u_free_derivatives and c.phi_friction_free
    if c.passed:
        supply = ("" if c.supply is None else f", for every supply p_s in [{c.supply.p_s_range[0] / bar:g}, "
                  f"{c.supply.p_s_range[1] / bar:g}] bar")
        return (f"PASS: relative degree 3, and Phi >= {c.phi_min_bound:g} (m/s^3)/V proved on the model band "
                f"{_band_text(c)}{supply}")
    if not symbolic:
        return f"FAIL: the relative degree is not shown to be 3 (r = {c.relative_degree})"
    if c.supply is not None and not c.supply.proved and c.model_band and (c.model_band_source != "domain" or all(
            s.interval_min >= c.phi_min_bound for s in c.signs)):
        pt = c.supply.min_point
        return (f"FAIL: Phi >= {c.phi_min_bound:g} (m/s^3)/V is not proved over the supply range p_s in "
                f"[{c.supply.p_s_range[0] / bar:g}, {c.supply.p_s_range[1] / bar:g}] bar: min Phi in "
                f"[{c.supply.min_lower:.4f}, {c.supply.min_upper:.4f}] at p_s = {pt['p_s'] / bar:.3f} bar, "
                f"p_N = {pt['p_N'] / bar:.3f} bar, p_P = {pt['p_P'] / bar:.3f} bar, y = {pt['y'] * 1e3:+.2f} mm; "
                "raise valve.p_s_min")
    if not c.model_band:
        return (f"FAIL: certificate.model_band = 'certified', but no pressure band around the domain's centre has "
                f"Phi >= {c.phi_min_bound:g} (m/s^3)/V proved")
    worst = min(c.signs, key=lambda s: s.min_upper)
    pt = worst.min_upper_point
    fix = (f"; it is proved on p_N, p_P in [{c.certified_subdomain['p_N'][0] / bar:.5g}, "
           f"{c.certified_subdomain['p_N'][1] / bar:.5g}] bar: set [certificate] model_band = \"certified\" to "
           "clamp the model there" if c.certified_subdomain and c.model_band_source == "domain" else "")
    return (f"FAIL: Phi >= {c.phi_min_bound:g} (m/s^3)/V is not proved on the model band {_band_text(c)}: "
            f"min Phi in [{worst.interval_min:.4f}, {worst.min_upper:.4f}] (sign u = {worst.sign:+d}), "
            f"Phi = {worst.min_upper:.4f} at p_N = {pt['p_N'] / bar:.3f} bar, p_P = {pt['p_P'] / bar:.3f} bar, "
            f"y = {pt['y'] * 1e3:+.2f} mm{fix}"
            + ("" if worst.min_converged else " (the bracket did not converge: the branch and bound stopped at its box "
               "budget; check the plant's units)"))
