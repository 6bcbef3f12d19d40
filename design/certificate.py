"""Relative-degree certificate of the actuator.

Three facts make the relative degree 3 over the operating domain:

1. :math:`L_g h \\equiv 0` and :math:`L_g L_f h \\equiv 0`, shown symbolically: the
   engine's expressions are the constant zero, for either sign of u.
2. y, y' and y'' do not depend on u once u and F_ext act (the extended
   derivatives are built with u as a symbol and checked with ``depends_on``).
3. :math:`\\Phi = L_g L_f^2 h > 0`, bounded from below twice: by a dense grid,
   and by interval arithmetic over boxes, which bounds every point of each box
   and so is a proof, not a sample. Interval evaluation runs the CasADi
   algorithm of Phi instruction by instruction on interval numbers.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from design.derived import ActuatorTerms, actuator_terms
from design.lie import is_identically_zero, lie
from design.params import Params
from design.valve import characteristic


def interval_eval(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Natural interval extension of an SX Function over boxes (vectorised over boxes).

    ``lo[i]``, ``hi[i]`` are arrays of the i-th scalar input's bounds (f's inputs
    flattened in order). Returns, for each nonzero of the first output, arrays
    (lower, upper) with lower <= f <= upper on every box. Supports the
    arithmetic ops that polynomials and rationals use.
    """
    if not f.is_a("SXFunction"):
        raise ValueError(f"interval_eval: {f.name()} must be an SX Function")
    offsets = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
    n = len(lo[0])
    reg_lo: dict[int, np.ndarray] = {}
    reg_hi: dict[int, np.ndarray] = {}
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        o = f.instruction_output(k)
        i = f.instruction_input(k)
        if op == ca.OP_CONST:
            c = f.instruction_constant(k)
            reg_lo[o[0]], reg_hi[o[0]] = np.full(n, c), np.full(n, c)
            continue
        if op == ca.OP_INPUT:
            j = offsets[i[0]] + i[1]
            reg_lo[o[0]], reg_hi[o[0]] = lo[j], hi[j]
            continue
        if op == ca.OP_OUTPUT:
            if o[0] == 0:
                out[o[1]] = (reg_lo[i[0]], reg_hi[i[0]])
            continue
        a_lo, a_hi = reg_lo[i[0]], reg_hi[i[0]]
        if op in (ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV):
            b_lo, b_hi = reg_lo[i[1]], reg_hi[i[1]]
            if op == ca.OP_ADD:
                r_lo, r_hi = a_lo + b_lo, a_hi + b_hi
            elif op == ca.OP_SUB:
                r_lo, r_hi = a_lo - b_hi, a_hi - b_lo
            else:
                if op == ca.OP_DIV:
                    spans0 = (b_lo <= 0) & (b_hi >= 0)
                    with np.errstate(divide="ignore"):
                        b_lo, b_hi = 1.0 / b_hi, 1.0 / b_lo
                    b_lo = np.where(spans0, -np.inf, b_lo)
                    b_hi = np.where(spans0, np.inf, b_hi)
                with np.errstate(invalid="ignore"):
                    cands = np.stack([a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi])
                cands = np.nan_to_num(cands, nan=0.0)  # 0 * inf: the factor is exactly 0
                r_lo, r_hi = cands.min(axis=0), cands.max(axis=0)
        elif op == ca.OP_NEG:
            r_lo, r_hi = -a_hi, -a_lo
        elif op == ca.OP_INV:
            spans0 = (a_lo <= 0) & (a_hi >= 0)
            with np.errstate(divide="ignore"):
                r_lo = np.where(spans0, -np.inf, 1.0 / a_hi)
                r_hi = np.where(spans0, np.inf, 1.0 / a_lo)
        elif op == ca.OP_TWICE:
            r_lo, r_hi = 2 * a_lo, 2 * a_hi
        elif op == ca.OP_SQ:
            m = np.maximum(a_lo**2, a_hi**2)
            r_lo = np.where((a_lo <= 0) & (a_hi >= 0), 0.0, np.minimum(a_lo**2, a_hi**2))
            r_hi = m
        elif op == ca.OP_ASSIGN:
            r_lo, r_hi = a_lo, a_hi
        else:
            raise ValueError(f"interval_eval: CasADi op {op} is not supported")
        # Widen by a few ulps so floating-point rounding cannot break the enclosure.
        reg_lo[o[0]] = np.nextafter(np.nextafter(r_lo, -np.inf), -np.inf)
        reg_hi[o[0]] = np.nextafter(np.nextafter(r_hi, np.inf), np.inf)
    zero = np.zeros(n)
    return [out.get(j, (zero, zero)) for j in range(f.nnz_out(0))]


def interval_bound(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of a scalar function over boxes: natural form meet mean-value form.

    Mean-value form: :math:`f(X) \\subseteq f(c) + \\nabla f(X)\\,(X - c)` with c the
    box centre and the gradient enclosed by :func:`interval_eval`; its
    overestimation shrinks with the square of the box width.
    """
    x = ca.SX.sym("x", f.nnz_in(0))
    fx = f(x)
    grad = ca.Function("grad", [x], [ca.densify(ca.jacobian(fx, x))])  # dense: nonzero j is column j
    nat_lo, nat_hi = interval_eval(f, lo, hi)[0]
    centre = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
    fc = np.asarray(f.map(len(lo[0]))(np.vstack(centre))).ravel()
    # Round the centre value outward by a relative 1e-13: the enclosure must hold for f itself.
    slack = 1e-13 * np.abs(fc)
    mv_lo, mv_hi = fc - slack, fc + slack
    for j, (g_lo, g_hi) in enumerate(interval_eval(grad, lo, hi)):
        r_lo, r_hi = lo[j] - centre[j], hi[j] - centre[j]
        with np.errstate(invalid="ignore"):
            c = np.stack([g_lo * r_lo, g_lo * r_hi, g_hi * r_lo, g_hi * r_hi])
        c = np.nan_to_num(c, nan=0.0, posinf=np.inf, neginf=-np.inf)  # inf * 0: a zero-width side adds nothing
        mv_lo, mv_hi = mv_lo + c.min(axis=0), mv_hi + c.max(axis=0)
    return np.maximum(nat_lo, mv_lo), np.minimum(nat_hi, mv_hi)


@dataclass(frozen=True)
class SignBound:
    """Lower bounds of Phi for one sign of u [(m/s^3)/V]."""

    sign: int
    grid_min: float
    grid_argmin: dict[str, float]
    interval_min: float
    interval_argmin_box: dict[str, list[float]]
    corner: dict[str, float]
    corner_phi: float


@dataclass(frozen=True)
class Certificate:
    """Everything ``python -m design verify`` reports."""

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

    def as_json(self) -> dict[str, Any]:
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
                    "vanishing_corner": s.corner,
                    "phi_at_corner": s.corner_phi,
                }
                for s in self.signs
            },
            "phi_bound": self.phi_min_bound,
            "certified_subdomain": self.certified_subdomain,
            "certified_fraction": self.certified_fraction,
            "interval_boxes": self.boxes,
            "domain": self.domain,
            "truth_psi_at_ends": self.truth_psi_at_ends,
            "units": {"p_N": "Pa", "p_P": "Pa", "v": "m/s", "y": "m", "Phi": "(m/s^3)/V"},
        }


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


MAX_DEPTH = 14  # bisections of a starting box before it is declared not proved


def _initial_boxes(dom: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n x n x n boxes over (p_N, p_P, y), the whole v range in each (Phi has no v)."""
    pe = np.linspace(dom.p_min, dom.p_max, n + 1)
    ye = np.linspace(-dom.y_max, dom.y_max, n + 1)
    idx = np.array(list(itertools.product(range(n), range(n), range(n)))).T
    lo = np.vstack([pe[idx[0]], pe[idx[1]], np.full(idx.shape[1], -dom.v_max), ye[idx[2]]])
    hi = np.vstack([pe[idx[0] + 1], pe[idx[1] + 1], np.full(idx.shape[1], dom.v_max), ye[idx[2] + 1]])
    return lo, hi


def _branch_and_bound(f: ca.Function, lo: np.ndarray, hi: np.ndarray, bound: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bisect boxes until each is proved f >= bound or MAX_DEPTH is reached.

    Returns the leaf boxes (lo, hi as 4 x N), their lower bounds and whether each is proved.
    """
    scale = (hi - lo).max(axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    done_lo, done_hi, done_lb, done_ok = [], [], [], []
    for depth in range(MAX_DEPTH + 1):
        lb, _ = interval_bound(f, list(lo), list(hi))
        ok = lb >= bound
        last = depth == MAX_DEPTH
        keep = ok | last
        done_lo.append(lo[:, keep])
        done_hi.append(hi[:, keep])
        done_lb.append(lb[keep])
        done_ok.append(ok[keep])
        lo, hi = lo[:, ~keep], hi[:, ~keep]
        if lo.shape[1] == 0:
            break
        # Split each open box across its widest dimension, measured against the start box (v never).
        rel = (hi - lo) / scale
        rel[2] = -1.0
        dim = np.argmax(rel, axis=0)
        cols = np.arange(lo.shape[1])
        mid = 0.5 * (lo[dim, cols] + hi[dim, cols])
        lo_b, hi_a = lo.copy(), hi.copy()
        hi_a[dim, cols] = mid
        lo_b[dim, cols] = mid
        lo, hi = np.hstack([lo, lo_b]), np.hstack([hi_a, hi])
    return np.hstack(done_lo), np.hstack(done_hi), np.concatenate(done_lb), np.concatenate(done_ok)


def certify(params: Params) -> Certificate:
    """Build the relative-degree certificate over the parameter file's domain."""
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

    boxes0 = _initial_boxes(dom, cert.boxes)
    signs = []
    unproved: list[tuple[np.ndarray, np.ndarray]] = []
    n_leaves = 0
    for s in (1, -1):
        phi_s = ca.Function("Phi_s", [m.x], [ca.simplify(ca.substitute(nf.Phi, m.su, ca.SX(s)))])
        vals = np.asarray(phi_s.map(X.shape[1])(X)).ravel()
        k = int(np.argmin(vals))
        leaves_lo, leaves_hi, b_lo, proved = _branch_and_bound(phi_s, *boxes0, cert.phi_min)
        kb = int(np.argmin(b_lo))
        lo, hi = leaves_lo, leaves_hi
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
        signs.append(SignBound(
            sign=s,
            grid_min=float(vals[k]),
            grid_argmin={"p_N": float(PN[k]), "p_P": float(PP[k]), "y": float(Y[k])},
            interval_min=float(b_lo[kb]),
            interval_argmin_box={"p_N": [float(lo[0, kb]), float(hi[0, kb])],
                                 "p_P": [float(lo[1, kb]), float(hi[1, kb])],
                                 "y": [float(lo[3, kb]), float(hi[3, kb])]},
            corner=corner,
            corner_phi=float(corner_vals[jy]),
        ))

    # Smallest symmetric pressure trim that removes every box not proved.
    span = dom.p_max - dom.p_min
    trim = 0.0
    for u_lo, u_hi in unproved:
        if u_lo.shape[1]:
            trim = max(trim, float(np.max(np.minimum(u_hi[0] - dom.p_min, dom.p_max - u_lo[0]))),
                       float(np.max(np.minimum(u_hi[1] - dom.p_min, dom.p_max - u_lo[1]))))
    sub = {"p_N": [dom.p_min + trim, dom.p_max - trim], "p_P": [dom.p_min + trim, dom.p_max - trim],
           "v": box["v"], "y": box["y"]} if trim < span / 2 else {}
    vol = sum(float(np.sum(np.prod((u_hi - u_lo)[[0, 1, 3]], axis=0))) for u_lo, u_hi in unproved)
    fraction = 1.0 - vol / (span * span * 2 * y_lim) / 2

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
        phi_min_bound=cert.phi_min,
        signs=(signs[0], signs[1]),
        domain=box,
        certified_subdomain=sub,
        certified_fraction=fraction,
        boxes=n_leaves,
    )


def format_certificate(c: Certificate) -> str:
    """Readable text of the certificate, for ``make verify``."""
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
        "  Phi = L_g L_f^2 h [(m/s^3)/V] lower bounds:",
    ]
    for s in c.signs:
        g = s.grid_argmin
        lines += [
            f"    sign u = {s.sign:+d}: grid min {s.grid_min:10.3f} at p_N = {g['p_N'] / bar:.3f} bar, "
            f"p_P = {g['p_P'] / bar:.3f} bar, y = {g['y'] * 1e3:+.1f} mm",
            f"                 interval lower bound {s.interval_min:10.3f} "
            f"(branch and bound, {c.boxes} leaf boxes, both signs)",
            f"                 vanishing corner p_N = {s.corner['p_N'] / bar:g} bar, "
            f"p_P = {s.corner['p_P'] / bar:g} bar,"
            f" y = {s.corner['y'] * 1e3:+g} mm: Phi = {s.corner_phi:.3f}",
        ]
    if c.certified_subdomain:
        sd = c.certified_subdomain
        lines.append(f"  Phi >= {c.phi_min_bound:g} proved (interval arithmetic, both signs) on p_N, p_P in "
                     f"[{sd['p_N'][0] / bar:.3f}, {sd['p_N'][1] / bar:.3f}] bar, whole stroke")
    else:
        lines.append(f"  Phi >= {c.phi_min_bound:g}: no symmetric pressure sub-box certified")
    t = c.truth_psi_at_ends
    lines.append(f"  ISO 6358 bench valve: psi(p_max, +) = {t['psi_pos_at_p_max']:.3g}, psi(p_min, -) = "
                 f"{t['psi_neg_at_p_min']:.3g} kg/(s V): the true Phi vanishes at those corners; the fitted "
                 "polynomials do not reach 0 there")
    lines.append(f"  certified boxes: {100 * c.certified_fraction:.1f} % of the domain "
                 f"(Phi >= {c.phi_min_bound:g}, both signs)")
    return "\n".join(lines)
