"""Lie derivatives and the relative degree (design/lie_derivative.py, through design/lie.py) on textbook
systems with known answers.

References: Isidori, *Nonlinear Control Systems*, 3rd ed., sections 4.1-4.2 (relative degree,
normal form); Khalil, *Nonlinear Systems*, 3rd ed., section 13.2.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from design import lie
from tests.conftest import evaluate

RNG = np.random.default_rng(20261212)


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
