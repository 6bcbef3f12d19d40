"""Relative-degree certificate of the actuator.

Three facts make the relative degree 3 over the operating domain:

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

Why the interval bounds are rigorous
------------------------------------
The enclosures hold for the real-valued function that the SX graph denotes
(exact arithmetic on its double constants), not merely for its floating-point
evaluation:

* IEEE-754 ``+``, ``-``, ``*`` and ``/`` are correctly rounded: the computed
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
* The mean-value form :math:`f(X) \\subseteq f(c) + \\nabla f(X)\\,(X - c)`
  holds for f smooth on the box and any point c of it (the segment from c to x
  stays in the box), so the rounded midpoint is clipped into the box and need
  not be the exact centre. f(c) is enclosed by :func:`interval_eval` on the
  degenerate box [c, c], with no guessed slack.
* A box's natural and mean-value enclosures both contain f(box), so their
  intersection does.

The bracket of the minimum
--------------------------
:func:`bound_minimum` keeps an incumbent U, the upper end of the enclosure of
f at a point of the domain (so U >= f(point) >= min f), and closes every box
whose lower end is >= U - tol; when none is open, L = the smallest lower end
over the closed boxes, which partition the domain, and U - tol <= L <= min f
<= U. Its monotonicity test (a partial derivative of certified sign moves the
box's minimum onto one face) makes the minimum at the domain's corner, where
Phi's gradient points into the domain, converge in a few rounds.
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

Interval = tuple[np.ndarray, np.ndarray]


def _down(x: np.ndarray) -> np.ndarray:
    """Lower end of a correctly rounded result: one ulp toward -inf (NaN: unbounded)."""
    with np.errstate(over="ignore"):
        return np.where(np.isnan(x), -np.inf, np.nextafter(x, -np.inf))


def _up(x: np.ndarray) -> np.ndarray:
    """Upper end of a correctly rounded result: one ulp toward +inf (NaN: unbounded)."""
    with np.errstate(over="ignore"):
        return np.where(np.isnan(x), np.inf, np.nextafter(x, np.inf))


def _mul(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray) -> Interval:
    """Outward-rounded interval product."""
    with np.errstate(invalid="ignore", over="ignore"):
        cands = np.stack([a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi])
    # NaN only from 0 * inf: an endpoint exactly 0 times an unbounded factor contributes exactly 0.
    cands = np.where(np.isnan(cands), 0.0, cands)
    return _down(cands.min(axis=0)), _up(cands.max(axis=0))


def _div(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray) -> Interval:
    """Outward-rounded interval quotient; unbounded when the divisor interval contains 0."""
    excludes0 = (b_lo > 0) | (b_hi < 0)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        cands = np.stack([a_lo / b_lo, a_lo / b_hi, a_hi / b_lo, a_hi / b_hi])
    # On a divisor interval without 0, a / b is monotone in each argument: the extremes are at endpoints.
    # NaN (inf / inf) leaves the quotient unbounded, as does a divisor interval holding 0.
    bad = ~excludes0 | np.isnan(cands).any(axis=0)
    cands = np.where(bad, 0.0, cands)  # placeholder for the unbounded boxes, replaced below
    r_lo, r_hi = _down(cands.min(axis=0)), _up(cands.max(axis=0))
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
        ``lo[i]``, ``hi[i]``: arrays (one entry per box) of the i-th scalar input's bounds.

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        For each nonzero of the first output, (lower, upper) with lower <= f <= upper on every box.

    Raises
    ------
    ValueError
        If f is not an SX Function or uses an op other than + - * / inv sq twice neg, constants and copies.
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
                    r_lo, r_hi = _down(a_lo + b_lo), _up(a_hi + b_hi)
            elif op == ca.OP_SUB:
                with np.errstate(invalid="ignore", over="ignore"):
                    r_lo, r_hi = _down(a_lo - b_hi), _up(a_hi - b_lo)
            elif op == ca.OP_MUL:
                r_lo, r_hi = _mul(a_lo, a_hi, b_lo, b_hi)
            else:
                r_lo, r_hi = _div(a_lo, a_hi, b_lo, b_hi)
                pole = pole | ~((b_lo > 0) | (b_hi < 0))
        elif op == ca.OP_NEG:
            r_lo, r_hi = -a_hi, -a_lo  # exact
        elif op == ca.OP_INV:
            one = np.ones(n)
            r_lo, r_hi = _div(one, one, a_lo, a_hi)
            pole = pole | ~((a_lo > 0) | (a_hi < 0))
        elif op == ca.OP_TWICE:
            with np.errstate(over="ignore"):
                r_lo, r_hi = _down(2.0 * a_lo), _up(2.0 * a_hi)  # exact unless it overflows
        elif op == ca.OP_SQ:
            with np.errstate(over="ignore", under="ignore"):
                s_lo, s_hi = a_lo * a_lo, a_hi * a_hi
            spans0 = (a_lo <= 0) & (a_hi >= 0)
            # A square is >= 0: clamping the lower end at 0 keeps it valid and undoes the widening below 0.
            r_lo = np.where(spans0, 0.0, np.maximum(_down(np.minimum(s_lo, s_hi)), 0.0))
            r_hi = _up(np.maximum(s_lo, s_hi))
        elif op == ca.OP_ASSIGN:
            r_lo, r_hi = a_lo, a_hi
        else:
            raise ValueError(f"interval_eval: CasADi op {op} is not supported")
        reg_lo[o[0]], reg_hi[o[0]], reg_pole[o[0]] = r_lo, r_hi, pole
    zero = np.zeros(n)  # a structural zero of the output is exactly 0
    return [out.get(j, (zero, zero)) for j in range(f.nnz_out(0))]


def gradient_function(f: ca.Function) -> ca.Function:
    """Dense gradient of a scalar SX Function of one vector input (nonzero j is df/dx_j).

    Parameters
    ----------
    f : casadi.Function
        Scalar SX Function with a single vector input.

    Returns
    -------
    casadi.Function
        SX Function x -> (df/dx)^T as a dense row, so that nonzero j of the output is column j
        even where a partial derivative is structurally zero.
    """
    x = ca.SX.sym("x", f.nnz_in(0))
    return ca.Function("grad", [x], [ca.densify(ca.jacobian(f(x), x))])


def _centre(lo: list[np.ndarray], hi: list[np.ndarray]) -> list[np.ndarray]:
    """A point of each box near its middle; clipped, so it lies in the box whatever the rounding."""
    return [np.clip(0.5 * a + 0.5 * b, a, b) for a, b in zip(lo, hi, strict=True)]


def mean_value_form(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray], grad: ca.Function | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean-value enclosure :math:`f(c) + \\nabla f(X)\\,(X - c)` of a scalar function over boxes.

    Its overestimation shrinks with the square of the box width (the natural
    extension's only linearly). Every rounding is outward (module docstring).

    Parameters
    ----------
    f : casadi.Function
        Scalar SX Function of one vector input.
    lo, hi : list of numpy.ndarray
        Box bounds per input nonzero, one entry per box.
    grad : casadi.Function, optional
        :func:`gradient_function` of f, to reuse across calls.

    Returns
    -------
    lower, upper : numpy.ndarray
        Enclosure of f over each box.
    fc_upper : numpy.ndarray
        Upper end of the enclosure of f at the point c of each box (:func:`_centre`): an upper bound
        of a value f takes in the box.
    """
    grad = gradient_function(f) if grad is None else grad
    return _mean_value(f, lo, hi, interval_eval(grad, lo, hi), _smooth(interval_eval(f, lo, hi)[0]))


def _smooth(nat: Interval) -> np.ndarray:
    """Boxes on which f is certified smooth: a finite natural enclosure means no divisor interval held 0."""
    return np.isfinite(nat[0]) & np.isfinite(nat[1])


def _mean_value(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray], g: list[Interval], smooth: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`mean_value_form` with the gradient enclosure ``g`` (one interval per input) given.

    The mean value theorem needs f differentiable on the box; where that is not certified (``smooth`` False)
    the enclosure is (-inf, inf).
    """
    c = _centre(lo, hi)
    (fc_lo, fc_hi), = interval_eval(f, c, c)
    s_lo, s_hi = fc_lo, fc_hi
    for j, (g_lo, g_hi) in enumerate(g):
        with np.errstate(invalid="ignore", over="ignore"):
            d_lo, d_hi = lo[j] - c[j], hi[j] - c[j]
        # x - y rounds to 0 only when x == y (gradual underflow), so a zero difference is exact and stays 0:
        # a zero-width side then adds exactly nothing even against an unbounded gradient.
        d_lo = np.where(d_lo == 0, 0.0, _down(d_lo))
        d_hi = np.where(d_hi == 0, 0.0, _up(d_hi))
        p_lo, p_hi = _mul(g_lo, g_hi, d_lo, d_hi)
        with np.errstate(invalid="ignore", over="ignore"):
            s_lo, s_hi = _down(s_lo + p_lo), _up(s_hi + p_hi)
    return np.where(smooth, s_lo, -np.inf), np.where(smooth, s_hi, np.inf), fc_hi


def interval_bound(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray], grad: ca.Function | None = None
                   ) -> Interval:
    """Enclosure of a scalar function over boxes: natural form meet mean-value form.

    Parameters
    ----------
    f : casadi.Function
        Scalar SX Function of one vector input.
    lo, hi : list of numpy.ndarray
        Box bounds per input nonzero, one entry per box.
    grad : casadi.Function, optional
        :func:`gradient_function` of f, to reuse across calls.

    Returns
    -------
    lower, upper : numpy.ndarray
        lower <= f <= upper on every box (both forms enclose f, so their intersection does).
    """
    grad = gradient_function(f) if grad is None else grad
    nat_lo, nat_hi = nat = interval_eval(f, lo, hi)[0]
    mv_lo, mv_hi, _ = _mean_value(f, lo, hi, interval_eval(grad, lo, hi), _smooth(nat))
    return np.maximum(nat_lo, mv_lo), np.minimum(nat_hi, mv_hi)


def _split_dims(f: ca.Function) -> np.ndarray:
    """Mask of the inputs f depends on: splitting a box along any other input cannot tighten a bound."""
    x = ca.SX.sym("x", f.nnz_in(0))
    fx = f(x)
    return np.array([bool(ca.depends_on(fx, x[j])) for j in range(x.numel())])


def _bisect(lo: np.ndarray, hi: np.ndarray, scale: np.ndarray, dims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split each box (columns of lo, hi) in two across its widest side relative to ``scale``, among ``dims``."""
    rel = (hi - lo) / scale
    rel[~dims] = -1.0
    dim = np.argmax(rel, axis=0)
    cols = np.arange(lo.shape[1])
    mid = 0.5 * (lo[dim, cols] + hi[dim, cols])  # any split point works: the halves still cover the box
    lo_b, hi_a = lo.copy(), hi.copy()
    hi_a[dim, cols] = mid
    lo_b[dim, cols] = mid
    return np.hstack([lo, lo_b]), np.hstack([hi_a, hi])


def _scale(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    scale = (hi - lo).max(axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    return scale


MIN_TOL = 1e-3  # (m/s^3)/V: the bracket [L, U] of min Phi is refined until U - L <= MIN_TOL (~1e-5 relative)
MIN_MAX_DEPTH = 40  # bisection rounds of bound_minimum before it gives up (reported as converged = False)


@dataclass(frozen=True)
class MinimumBound:
    """Bracket ``lower <= min f <= upper`` of a function's minimum over a box domain.

    Attributes
    ----------
    lower : float
        Certified lower bound L: the smallest enclosure lower end over leaves that partition the domain.
    upper : float
        Certified upper bound U: the enclosure's upper end of f at ``upper_point``, so U >= f(upper_point)
        >= min f.
    tol : float
        Target width of the bracket.
    converged : bool
        ``upper - lower <= tol``.
    boxes : int
        Boxes processed (enclosures computed), starting boxes included.
    lower_box : (numpy.ndarray, numpy.ndarray)
        The leaf (lo, hi) whose lower end is L; after the monotonicity test it may be a face.
    upper_point : numpy.ndarray
        The point of the domain where U was taken.
    """

    lower: float
    upper: float
    tol: float
    converged: bool
    boxes: int
    lower_box: tuple[np.ndarray, np.ndarray]
    upper_point: np.ndarray


def bound_minimum(f: ca.Function, lo: np.ndarray, hi: np.ndarray, tol: float = MIN_TOL,
                  points: np.ndarray | None = None, max_depth: int = MIN_MAX_DEPTH) -> MinimumBound:
    """Branch and bound for the global minimum of a scalar function over the union of boxes.

    Each round encloses f and its gradient on the open boxes. Where a partial
    derivative has a certified sign over a box, f is monotone in that input
    there, so the box's minimum lies on one face and the box is replaced by that
    face (the monotonicity test; it is what lets the minimum at the domain's
    corner converge). The incumbent U is lowered with the enclosure's upper end
    at each box's point c; every box whose lower end is >= U - tol is closed
    (it cannot hold a value below U - tol) and the rest are bisected. U only
    decreases, so every closed box keeps lower end >= U_final - tol; when no box
    is open, L = min over the closed boxes' lower ends satisfies
    U - tol <= L <= min f <= U.

    Parameters
    ----------
    f : casadi.Function
        Scalar SX Function of one vector input.
    lo, hi : numpy.ndarray
        Starting boxes, shape (n_inputs, n_boxes); their union is the domain.
    tol : float
        Width of the bracket to reach, in the unit of f.
    points : numpy.ndarray, optional
        Extra candidate points (n_inputs, k) for U, e.g. a grid minimiser; they must lie in the domain.
    max_depth : int
        Bisection rounds before giving up; then L is the smallest lower end over all leaves
        (still certified) and ``converged`` tells whether U - L <= tol.

    Returns
    -------
    MinimumBound
    """
    grad = gradient_function(f)
    dims = _split_dims(f)
    scale = _scale(lo, hi)
    lo, hi = lo.astype(float), hi.astype(float)
    upper, upper_point = np.inf, 0.5 * (lo[:, 0] + hi[:, 0])
    if points is not None and points.shape[1]:
        (_, p_hi), = interval_eval(f, list(points), list(points))
        k = int(np.argmin(p_hi))
        upper, upper_point = float(p_hi[k]), points[:, k].copy()
    lower, lower_box = np.inf, (lo[:, 0].copy(), hi[:, 0].copy())
    boxes = 0
    for depth in range(max_depth + 1):
        boxes += lo.shape[1]
        g = interval_eval(grad, list(lo), list(hi))
        smooth = _smooth(interval_eval(f, list(lo), list(hi))[0])
        # Monotonicity test: df/dx_j > 0 on a box where f is smooth puts its minimum on the face x_j = lo_j
        # (< 0: on hi_j). The box's gradient enclosure holds on the face, so several inputs can be fixed at once.
        for j, (g_lo, g_hi) in enumerate(g):
            hi[j] = np.where(smooth & (g_lo > 0), lo[j], hi[j])
            lo[j] = np.where(smooth & (g_hi < 0), hi[j], lo[j])
        lo_l, hi_l = list(lo), list(hi)
        nat_lo, _ = interval_eval(f, lo_l, hi_l)[0]
        # The face is inside the box: the box's gradient enclosure and smoothness still hold on it.
        mv_lo, _, fc_hi = _mean_value(f, lo_l, hi_l, g, smooth)
        lb = np.maximum(nat_lo, mv_lo)
        k = int(np.argmin(fc_hi))
        if fc_hi[k] < upper:
            upper, upper_point = float(fc_hi[k]), np.array([c[k] for c in _centre(lo_l, hi_l)])
        # A box reduced to a point cannot be split further; its enclosure is as tight as it gets.
        closed = (lb >= upper - tol) | np.all((hi - lo)[dims] == 0, axis=0)
        if depth == max_depth:
            closed[:] = True
        if np.any(closed):
            kc = int(np.argmin(np.where(closed, lb, np.inf)))
            if lb[kc] < lower:
                lower, lower_box = float(lb[kc]), (lo[:, kc].copy(), hi[:, kc].copy())
        lo, hi = lo[:, ~closed], hi[:, ~closed]
        if lo.shape[1] == 0:
            break
        lo, hi = _bisect(lo, hi, scale, dims)
    return MinimumBound(lower=lower, upper=upper, tol=tol, converged=upper - lower <= tol, boxes=boxes,
                        lower_box=lower_box, upper_point=upper_point)


@dataclass(frozen=True)
class SignBound:
    """Bounds of Phi for one sign of u [(m/s^3)/V].

    ``interval_min`` is the certified lower bound L of min Phi from :func:`bound_minimum`
    (``interval_argmin_box`` the leaf where it is attained) and ``min_upper`` the certified
    upper bound U at the point ``min_upper_point``: L <= min Phi <= U, U - L <= ``min_tol``
    when ``min_converged``. ``proof_leaf_min`` is the smallest lower end over the leaves of
    the Phi >= phi_min proof, which stops splitting a box as soon as it is proved: it shows
    the proof's margin, not the minimum.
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
    grad = gradient_function(f)
    dims = _split_dims(f)
    scale = _scale(lo, hi)
    done_lo, done_hi, done_lb, done_ok = [], [], [], []
    for depth in range(MAX_DEPTH + 1):
        lb, _ = interval_bound(f, list(lo), list(hi), grad)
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
        lo, hi = _bisect(lo, hi, scale, dims)
    return np.hstack(done_lo), np.hstack(done_hi), np.concatenate(done_lb), np.concatenate(done_ok)


def _state(x: np.ndarray) -> dict[str, float]:
    return {"p_N": float(x[0]), "p_P": float(x[1]), "y": float(x[3])}


def certify(params: Params, min_tol: float = MIN_TOL) -> Certificate:
    """Build the relative-degree certificate over the parameter file's domain.

    Parameters
    ----------
    params : Params
        Parameter file (domain, ``[certificate]`` settings, fits).
    min_tol : float
        Target width U - L [(m/s^3)/V] of the bracket of min Phi, per sign of u.

    Returns
    -------
    Certificate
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

    boxes0 = _initial_boxes(dom, cert.boxes)
    signs = []
    unproved: list[tuple[np.ndarray, np.ndarray]] = []
    n_leaves = 0
    for s in (1, -1):
        phi_s = ca.Function("Phi_s", [m.x], [ca.simplify(ca.substitute(nf.Phi, m.su, ca.SX(s)))])
        vals = np.asarray(phi_s.map(X.shape[1])(X)).ravel()
        k = int(np.argmin(vals))
        leaves_lo, leaves_hi, b_lo, proved = _branch_and_bound(phi_s, *boxes0, cert.phi_min)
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
    lines.append(f"  certified boxes: {100 * c.certified_fraction:.1f} % of the domain "
                 f"(Phi >= {c.phi_min_bound:g}, both signs)")
    return "\n".join(lines)
