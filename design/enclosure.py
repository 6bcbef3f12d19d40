"""Interval forms and branch and bound: certified bounds of a scalar function over boxes.

Built on the natural interval extension of :mod:`design.interval` [1]_: the mean-value form
(:func:`mean_value_form`), their intersection (:func:`interval_bound`), the proof that f >= a bound
by bisection (:func:`prove_lower_bound`) [2]_ and the bracket L <= min f <= U of the minimum
(:func:`bound_minimum`). Boxes are columns of (lo, hi) arrays, one row per scalar input, in each
input's unit; bounds are in the unit of f (for Phi of the actuator: inputs p_N, p_P [Pa], v [m/s],
y [m]; Phi in (m/s^3)/V).

Why the forms are rigorous
--------------------------
Every rounding is outward, as in :mod:`design.interval` (see there), and:

* The mean-value form :math:`f(X) \\subseteq f(c) + \\nabla f(X)\\,(X - c)`
  holds for f smooth on the box and any point c of it (the segment from c to x
  stays in the box), so the rounded midpoint is clipped into the box and need
  not be the exact centre. f(c) is enclosed by :func:`~design.interval.interval_eval` on the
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

References
----------
.. [1] R. E. Moore, R. B. Kearfott and M. J. Cloud, *Introduction to Interval Analysis*,
   SIAM, 2009 (mean-value form, bisection).
.. [2] E. Hansen and G. W. Walster, *Global Optimization Using Interval Analysis*, 2nd ed.,
   Marcel Dekker, 2004 (interval branch and bound, monotonicity test).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from design.interval import Interval, interval_eval, interval_mul, round_down, round_up


def gradient_function(f: ca.Function) -> ca.Function:
    """Dense gradient of a scalar SX Function of one vector input (nonzero j is df/dx_j).

    Parameters
    ----------
    f : casadi.Function
        Scalar SX Function with a single vector input x, output unit [f], input units [x_j].

    Returns
    -------
    casadi.Function
        SX Function x -> (df/dx)^T as a dense row, so that nonzero j of the output is column j
        even where a partial derivative is structurally zero; nonzero j in [f]/[x_j] (Phi by p_N:
        (m/s^3)/(V Pa)).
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
        Scalar SX Function of one vector input, output unit [f] (Phi: (m/s^3)/V).
    lo, hi : list of numpy.ndarray
        Box bounds per input nonzero, one entry per box, in that input's unit (Phi: Pa, Pa, m/s, m).
    grad : casadi.Function, optional
        :func:`gradient_function` of f, to reuse across calls.

    Returns
    -------
    lower, upper : numpy.ndarray
        Enclosure of f over each box, in [f].
    fc_upper : numpy.ndarray
        Upper end of the enclosure of f at the point c of each box (:func:`_centre`): an upper bound
        of a value f takes in the box, in [f].

    References
    ----------
    .. [1] R. E. Moore, R. B. Kearfott and M. J. Cloud, *Introduction to Interval Analysis*, SIAM, 2009
       (mean value form).
    """
    return _forms(f, lo, hi, grad)[1]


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
        d_lo = np.where(d_lo == 0, 0.0, round_down(d_lo))
        d_hi = np.where(d_hi == 0, 0.0, round_up(d_hi))
        p_lo, p_hi = interval_mul(g_lo, g_hi, d_lo, d_hi)
        with np.errstate(invalid="ignore", over="ignore"):
            s_lo, s_hi = round_down(s_lo + p_lo), round_up(s_hi + p_hi)
    return np.where(smooth, s_lo, -np.inf), np.where(smooth, s_hi, np.inf), fc_hi


def interval_bound(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray], grad: ca.Function | None = None
                   ) -> Interval:
    """Enclosure of a scalar function over boxes: natural form meet mean-value form.

    Parameters
    ----------
    f, lo, hi, grad
        As for :func:`mean_value_form`: the scalar SX Function (output in [f]), the boxes' ends in
        each input's unit and, optionally, the gradient Function to reuse.

    Returns
    -------
    lower, upper : numpy.ndarray
        lower <= f <= upper on every box, in [f] (both forms enclose f, so their intersection does).
    """
    (nat_lo, nat_hi), (mv_lo, mv_hi, _) = _forms(f, lo, hi, grad)
    return np.maximum(nat_lo, mv_lo), np.minimum(nat_hi, mv_hi)


def _forms(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray], grad: ca.Function | None
           ) -> tuple[Interval, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Natural enclosure of f and the mean-value form's (lower, upper, fc_upper) over the boxes."""
    grad = gradient_function(f) if grad is None else grad
    nat = interval_eval(f, lo, hi)[0]
    return nat, _mean_value(f, lo, hi, interval_eval(grad, lo, hi), _smooth(nat))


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
# Open boxes after a bisection round beyond which a branch and bound stops splitting (bounds stay certified,
# only looser). It bounds the run time: a unit slip (V0 in cm^3) made the proof split every box 14 times.
MAX_OPEN_BOXES = 65_536


@dataclass(frozen=True)
class MinimumBound:
    """Bracket ``lower <= min f <= upper`` of a function's minimum over a box domain.

    Bounds are in the unit of f ([f]; Phi: (m/s^3)/V), boxes and points in each input's unit.

    Attributes
    ----------
    lower : float
        Certified lower bound L: the smallest enclosure lower end over leaves that partition the domain.
    upper : float
        Certified upper bound U: the enclosure's upper end of f at ``upper_point``, so U >= f(upper_point)
        >= min f.
    tol : float
        Target width of the bracket, in [f].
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
        Scalar SX Function of one vector input, output in [f] (Phi: (m/s^3)/V).
    lo, hi : numpy.ndarray
        Starting boxes, shape (n_inputs, n_boxes), in each input's unit (Phi: Pa, Pa, m/s, m); their
        union is the domain.
    tol : float
        Width of the bracket to reach, in the unit of f (default :data:`MIN_TOL`, (m/s^3)/V).
    points : numpy.ndarray, optional
        Extra candidate points (n_inputs, k) for U, e.g. a grid minimiser, in each input's unit; they
        must lie in the domain.
    max_depth : int
        Bisection rounds (dimensionless) before giving up, or the round after more than
        :data:`MAX_OPEN_BOXES` boxes were open; then L is the smallest lower end over all leaves (still
        certified) and ``converged`` tells whether U - L <= tol.

    Returns
    -------
    MinimumBound
        L <= min f <= U in [f], the boxes processed and where L and U were attained.

    References
    ----------
    .. [1] E. Hansen and G. W. Walster, *Global Optimization Using Interval Analysis*, 2nd ed.,
       Marcel Dekker, 2004 (interval branch and bound, monotonicity test).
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
        if lo.shape[1] > MAX_OPEN_BOXES:
            max_depth = depth + 1  # close everything next round
    return MinimumBound(lower=lower, upper=upper, tol=tol, converged=upper - lower <= tol, boxes=boxes,
                        lower_box=lower_box, upper_point=upper_point)


MAX_DEPTH = 14  # bisections of a starting box before it is declared not proved


def prove_lower_bound(f: ca.Function, lo: np.ndarray, hi: np.ndarray, bound: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bisect boxes until each is proved f >= bound, MAX_DEPTH is reached or MAX_OPEN_BOXES are open.

    A box is proved once the lower end of :func:`interval_bound` on it is >= ``bound``; it is
    then not split further, so the leaves' lower ends show the proof's margin, not the minimum.

    Parameters
    ----------
    f : casadi.Function
        Scalar SX Function of one vector input, output in [f] (Phi: (m/s^3)/V).
    lo, hi : numpy.ndarray
        Starting boxes, shape (n_inputs, n_boxes), in each input's unit (Phi: Pa, Pa, m/s, m).
    bound : float
        The bound to prove, in [f] (``[certificate] phi_min``, (m/s^3)/V).

    Returns
    -------
    leaves_lo, leaves_hi : numpy.ndarray
        The leaf boxes (n_inputs x N), in each input's unit.
    lower : numpy.ndarray
        Certified lower end of f on each leaf, in [f].
    proved : numpy.ndarray of bool
        Whether ``lower >= bound`` on the leaf (False only for leaves at MAX_DEPTH, or of the round where
        more than :data:`MAX_OPEN_BOXES` boxes were open).

    References
    ----------
    .. [1] E. Hansen and G. W. Walster, *Global Optimization Using Interval Analysis*, 2nd ed.,
       Marcel Dekker, 2004.
    """
    grad = gradient_function(f)
    dims = _split_dims(f)
    scale = _scale(lo, hi)
    done_lo, done_hi, done_lb, done_ok = [], [], [], []
    last_depth = MAX_DEPTH
    for depth in range(MAX_DEPTH + 1):
        lb, _ = interval_bound(f, list(lo), list(hi), grad)
        ok = lb >= bound
        last = depth == last_depth
        keep = ok | last
        done_lo.append(lo[:, keep])
        done_hi.append(hi[:, keep])
        done_lb.append(lb[keep])
        done_ok.append(ok[keep])
        lo, hi = lo[:, ~keep], hi[:, ~keep]
        if lo.shape[1] == 0:
            break
        lo, hi = _bisect(lo, hi, scale, dims)
        if lo.shape[1] > MAX_OPEN_BOXES:
            last_depth = depth + 1
    return np.hstack(done_lo), np.hstack(done_hi), np.concatenate(done_lb), np.concatenate(done_ok)
