"""The generic Lie-derivative engine (design/lie.py) on textbook systems with known answers.

References: Isidori, *Nonlinear Control Systems*, 3rd ed., sections 4.1-4.2 (relative degree,
normal form); Khalil, *Nonlinear Systems*, 3rd ed., section 13.2.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from design import lie

RNG = np.random.default_rng(20261212)


def evaluate(x: ca.SX, e: ca.SX, points: np.ndarray, w: ca.SX | None = None, W: np.ndarray | None = None
             ) -> np.ndarray:
    """Evaluate e(x[, w]) at the columns of points (and of W)."""
    if w is None:
        return np.asarray(ca.Function("f", [x], [e]).map(points.shape[1])(points)).ravel()
    return np.asarray(ca.Function("f", [x, w], [e]).map(points.shape[1])(points, W)).ravel()


# --- (1) controllable canonical form, n = 4 ---------------------------------------------------


def canonical(a: np.ndarray, b: float) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    n = a.size
    x = ca.SX.sym("x", n)
    f = ca.vertcat(x[1:], -ca.dot(ca.DM(a), x))
    g = ca.vertcat(ca.SX.zeros(n - 1), b)
    return x, f, g, x[0]


def test_canonical_form() -> None:
    a = np.array([2.0, -3.0, 0.5, 7.0])
    b = 2.5
    x, f, g, h = canonical(a, b)
    # Closed form: y^(k) = x_{k+1} (k < n), y^(n) = -a.x + b u, so r = n = 4, Phi = b, Psi = -a.x.
    assert lie.relative_degree(f, g, h, x) == 4
    nf = lie.normal_form(f, g, h, x)
    assert nf.r == 4
    assert len(nf.lf) == 5 and len(nf.lglf) == 4
    for k in range(3):
        assert lie.is_identically_zero(nf.lglf[k])
    pts = RNG.uniform(-5, 5, (4, 200))
    for k in range(4):
        np.testing.assert_allclose(evaluate(x, nf.lf[k], pts), pts[k], rtol=1e-15)  # L_f^k h = x_{k+1}
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), b, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), -a @ pts, rtol=1e-13, atol=1e-13)
    assert float(ca.evalf(nf.Lambda)) == 0.0  # no disturbance direction given
    assert lie.relative_degree_at(f, g, h, x, [1.0, 2.0, 3.0, 4.0]) == 4


@pytest.mark.parametrize("k_out", [1, 2, 3])
def test_canonical_form_other_outputs(k_out: int) -> None:
    # h = x_{k+1} has relative degree n - k (Isidori 4.1).
    a = np.array([1.0, 1.0, 1.0, 1.0])
    x, f, g, _ = canonical(a, 1.0)
    assert lie.relative_degree(f, g, x[k_out], x) == 4 - k_out


def test_lie_k_and_lie() -> None:
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(x[1], -x[0])  # harmonic oscillator: L_f^2 x1 = -x1, L_f^4 x1 = x1
    pts = RNG.uniform(-3, 3, (2, 50))
    np.testing.assert_allclose(evaluate(x, lie.lie_k(x[0], f, x, 2), pts), -pts[0], rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, lie.lie_k(x[0], f, x, 4), pts), pts[0], rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, lie.lie_k(x[0], f, x, 0), pts), pts[0], rtol=0)  # L_f^0 h = h
    h = x[0] ** 2 * x[1]
    # L_f h = dh/dx . f = 2 x1 x2 * x2 + x1^2 * (-x1), by hand.
    np.testing.assert_allclose(evaluate(x, lie.lie(h, f, x), pts), 2 * pts[0] * pts[1] ** 2 - pts[0] ** 3, rtol=1e-13)
    with pytest.raises(ValueError, match="k = -1"):
        lie.lie_k(x[0], f, x, -1)


# --- (2) mass-spring-damper: m q'' = -k q - c q' + u ----------------------------------------------

MASS, STIFF, DAMP = 3.0, 40.0, 1.5


def mechanical() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    x = ca.SX.sym("x", 2)  # [q, q']
    q, dq = x[0], x[1]
    f = ca.vertcat(dq, (-STIFF * q - DAMP * dq) / MASS)
    g = ca.vertcat(0, 1.0 / MASS)
    return x, f, g, q


def test_mechanical_normal_form() -> None:
    x, f, g, h = mechanical()
    nf = lie.normal_form(f, g, h, x)
    # Closed form: q'' = (-k q - c q')/m + u/m: r = 2, Phi = 1/m, Psi = (-k q - c q')/m.
    assert nf.r == 2
    assert lie.is_identically_zero(nf.lglf[0])
    pts = RNG.uniform(-2, 2, (2, 300))
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1.0 / MASS, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), (-STIFF * pts[0] - DAMP * pts[1]) / MASS, rtol=1e-13,
                               atol=1e-14)
    np.testing.assert_allclose(evaluate(x, nf.lf[1], pts), pts[1], rtol=1e-15)


def test_mechanical_force_disturbance() -> None:
    x, f, g, h = mechanical()
    d = ca.vertcat(0, 1.0 / MASS)  # external force w acts like u
    nf = lie.normal_form(f, g, h, x, d=d)
    assert nf.r == 2 and nf.w.numel() == 2
    W = RNG.uniform(-10, 10, (2, 200))
    pts = RNG.uniform(-2, 2, (2, 200))
    # Closed form: Lambda = w / m (matched disturbance).
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), W[0] / MASS, rtol=1e-15)
    # Psi and Phi unchanged by the disturbance.
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), (-STIFF * pts[0] - DAMP * pts[1]) / MASS, rtol=1e-13,
                               atol=1e-14)


def test_mechanical_state_dependent_unmatched_disturbance() -> None:
    x, f, g, h = mechanical()
    c0 = 0.3
    d = ca.vertcat(c0, x[0])  # w enters q' directly (c0 w) and q'' through q w
    nf = lie.normal_form(f, g, h, x, d=d)
    W = RNG.uniform(-10, 10, (2, 200))
    pts = RNG.uniform(-2, 2, (2, 200))
    # By hand: y' = q' + c0 w, y'' = f2 + g2 u + q w + c0 w', so Lambda = q w + c0 w'.
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), pts[0] * W[0] + c0 * W[1], rtol=1e-13, atol=1e-14)
    # Lambda vanishes exactly when w = 0.
    assert np.all(evaluate(x, nf.Lambda, pts, nf.w, np.zeros((2, 200))) == 0.0)


def test_disturbance_changes_relative_degree_raises() -> None:
    # x1' = x2 + w x3, x2' = x3, x3' = u, y = x1: r = 3 generically, but once w acts, u appears in y''.
    x = ca.SX.sym("x", 3)
    f = ca.vertcat(x[1], x[2], 0)
    g = ca.vertcat(0, 0, 1)
    assert lie.relative_degree(f, g, x[0], x) == 3
    with pytest.raises(ValueError, match="relative degree differs"):
        lie.normal_form(f, g, x[0], x, d=ca.vertcat(x[2], 0, 0))


# --- (3) relative degree not well defined at a point --------------------------------------------


def test_relative_degree_undefined_at_a_point() -> None:
    # x1' = x2, x2' = x1 u, y = x1: L_g h = 0, L_g L_f h = x1. r = 2 generically, but at x1 = 0
    # L_g L_f h vanishes while not identically zero: the relative degree is not defined there
    # (Isidori, section 4.1: r is defined at x0 only if L_g L_f^(r-1) h(x0) != 0).
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(x[1], 0)
    g = ca.vertcat(0, x[0])
    h = x[0]
    assert lie.relative_degree(f, g, h, x) == 2
    assert lie.relative_degree_at(f, g, h, x, [0.0, 1.0]) is None
    assert lie.relative_degree_at(f, g, h, x, [0.0, -3.0]) is None
    assert lie.relative_degree_at(f, g, h, x, [1.0, 0.0]) == 2
    assert lie.relative_degree_at(f, g, h, x, [-1e-3, 5.0]) == 2
    # With a tolerance, points with |L_g L_f h| <= tol also count as undefined.
    assert lie.relative_degree_at(f, g, h, x, [1e-3, 0.0], tol=1e-2) is None
    nf = lie.normal_form(f, g, h, x)
    pts = RNG.uniform(-2, 2, (2, 100))
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), pts[0], rtol=1e-15)  # Phi = x1 by hand


def test_no_relative_degree_raises() -> None:
    # x1' = -x1, x2' = u, y = x1: u never reaches y.
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(-x[0], 0)
    g = ca.vertcat(0, 1)
    with pytest.raises(ValueError, match="u does not reach y"):
        lie.relative_degree(f, g, x[0], x)
    with pytest.raises(ValueError):
        lie.normal_form(f, g, x[0], x)
    # max_order limits the search: the canonical chain's x1 needs 4 derivatives.
    xc, fc, gc, hc = canonical(np.ones(4), 1.0)
    with pytest.raises(ValueError):
        lie.relative_degree(fc, gc, hc, xc, max_order=3)


# --- is_identically_zero ---------------------------------------------------------------------


def test_is_identically_zero() -> None:
    x = ca.SX.sym("x", 2)
    assert lie.is_identically_zero(ca.SX(0))
    assert lie.is_identically_zero(ca.SX.zeros(3, 1))
    assert lie.is_identically_zero(x[0] - x[0])
    assert lie.is_identically_zero(0 * x[1])
    # Tiny but nonzero is not zero.
    assert not lie.is_identically_zero(1e-300 * x[0])
    assert not lie.is_identically_zero(ca.SX(5e-324))
    assert not lie.is_identically_zero(x[0] * x[1])
    assert not lie.is_identically_zero(ca.vertcat(0, x[0]))


def test_relative_degree_one_with_disturbance() -> None:
    # x' = -2 x + 3 u + x w, y = x: r = 1, Phi = 3, Psi = -2 x, Lambda = x w (by hand).
    x = ca.SX.sym("x", 1)
    nf = lie.normal_form(-2 * x, ca.SX(3.0), x[0], x, d=x)
    assert nf.r == 1 and nf.w.numel() == 1
    pts = RNG.uniform(-2, 2, (1, 50))
    W = RNG.uniform(-5, 5, (1, 50))
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 3.0, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), -2 * pts[0], rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), pts[0] * W[0], rtol=1e-15)
