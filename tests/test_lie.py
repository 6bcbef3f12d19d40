"""The generic Lie-derivative engine (design/lie.py) on textbook systems with known answers.

References: Isidori, *Nonlinear Control Systems*, 3rd ed., sections 4.1-4.2 (relative degree,
normal form); Khalil, *Nonlinear Systems*, 3rd ed., section 13.2.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from design import lie, plant
from design import params as params_mod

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


def unfolded_zero(x1: ca.SX) -> ca.SX:
    """(x1 + 1)^2 - x1^2 - 2 x1 - 1: identically zero by expansion, but not folded by CasADi."""
    return (x1 + 1) ** 2 - x1**2 - 2 * x1 - 1


def textbook_unfolded() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    # x1' = x2 + e(x1) u, x2' = u, y = x1 with e = unfolded_zero: truly the double integrator, r = 2
    # (Isidori 4.1), but L_g h = e(x1) is an identically zero expression CasADi does not fold.
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(x[1], 0)
    g = ca.vertcat(unfolded_zero(x[0]), 1)
    return x, f, g, x[0]


def test_unfolded_zero_is_not_folded_by_casadi() -> None:
    # Precondition of the tests below: the symbolic step alone (the old test) calls it nonzero.
    x1 = ca.SX.sym("x1")
    s = ca.simplify(unfolded_zero(x1))
    assert not (s.nnz() == 0 or s.is_zero())
    assert ca.depends_on(s, x1)


def test_relative_degree_with_unfolded_zero() -> None:
    x, f, g, h = textbook_unfolded()
    # Old behaviour returned r = 1 here (L_g h looked nonzero); the truth is r = 2.
    assert lie.relative_degree(f, g, h, x) == 2
    nf = lie.normal_form(f, g, h, x, d=ca.vertcat(0, 1))
    assert nf.r == 2
    pts = RNG.uniform(-3, 3, (2, 50))
    # Phi = L_g L_f h = 1 and Psi = L_f^2 h = 0 by hand; the evaluation is exact (no rounding), so rtol=0.
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1.0, rtol=0)
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), 0.0, rtol=0, atol=0)
    assert lie.relative_degree_at(f, g, h, x, [0.5, -2.0]) == 2


def test_zero_test_unfolded_polynomial_zero() -> None:
    x1 = ca.SX.sym("x1")
    res = lie.zero_test(unfolded_zero(x1))
    assert res.zero and res.method == "exact" and res.points == 8
    # Stated bound: numerator degree 2 (sq of a degree-1 term), no divisions, so |S| = 2^32 * 2 and
    # p_false_zero = (2 / 2^33)^8 = 2^-256; rtol 1e-12 covers the float conversion of the exact Fraction.
    assert res.degree == 2 and res.sample_bits == 33
    assert res.p_false_zero == pytest.approx(2.0**-256, rel=1e-12)
    assert lie.is_identically_zero(unfolded_zero(x1))
    assert lie.is_identically_zero(unfolded_zero(x1), ca.vertcat(x1))


def test_zero_test_unfolded_rational_zero() -> None:
    x1 = ca.SX.sym("x1")
    e = x1 / (x1**2 + 1) - x1 / (1 + x1**2) * 1
    s = ca.simplify(e)
    assert not (s.nnz() == 0 or s.is_zero())  # CasADi leaves it: the exact step is what decides
    res = lie.zero_test(e)
    assert res.zero and res.method == "exact"
    # Schwartz-Zippel with the counted degrees (numerator 3, divisor numerators 2 + 2) bounds the
    # false-zero probability far below anything a test could observe; 1e-70 is a loose ceiling on it.
    assert res.p_false_zero < 1e-70
    # A pole at a sampled point must only cause a redraw, never "not zero": with bits=1 the set is
    # [-8, 8) (degree 2 + divisor degrees 2 + 1 = 5, rounded up to 8, times 2^1) and x1 = 0 is hit with
    # probability 1/16 per draw; the redraw count shows the path is exercised.
    e2 = x1 / (x1 * x1) - 1 / x1
    results = [lie.zero_test(e2, bits=1, seed=s) for s in range(20)]
    assert all(r.zero for r in results)
    assert results[0].sample_bits == 4
    assert sum(r.redraws for r in results) > 0


def test_zero_test_constpow_zero() -> None:
    x1 = ca.SX.sym("x1")
    e = x1**1000 * x1 - x1**1001  # CasADi keeps x^1000 as constpow, an integer exponent: supported
    assert lie.zero_test(e).zero
    assert not lie.zero_test(x1**1000 * x1 - x1**1000).zero


def test_zero_test_small_nonzeros_are_nonzero() -> None:
    x = ca.SX.sym("x", 2)
    x1, x2 = x[0], x[1]
    # Each is nonzero as a rational function; a float evaluation with a tolerance would call them 0
    # (values 1e-300 x, 1e-9, -1e-60 are below any sensible atol, and (1e150 d)^3 overflows to inf).
    cases = [
        1e-300 * x1,
        x1 - x1**2 / x1 + 1e-9,  # x - x = 0 rationally, plus 1e-9 (exact value of the double)
        (x1 + 1e-30) * (x1 - 1e-30) - x1**2,  # exactly -(1e-30)^2 (the double's value); float gives 0
        (1e150 * x1 - 1e150 * x2) ** 3,
        ca.vertcat(unfolded_zero(x1), 1e-300 * x2),  # a matrix is nonzero if one entry is
    ]
    for e in cases:
        res = lie.zero_test(e, x)
        # Nonzero is reported from an exact nonzero value, so it is certain: p_false_zero = 0 exactly.
        assert not res.zero and res.method == "exact" and res.p_false_zero == 0.0
        assert not lie.is_identically_zero(e, x)
    # The float evaluation does lose it: at x1 = 3 the third case evaluates to exactly 0.0.
    assert float(ca.Function("c", [x], [cases[2]])([3.0, 0.0])) == 0.0
    assert lie.zero_test(ca.vertcat(unfolded_zero(x1), 0)).zero


def test_zero_test_unsupported_ops_raise() -> None:
    x = ca.SX.sym("x", 2)
    for e, name in [(ca.sqrt(x[0]) + x[0], "sqrt"), (ca.sin(x[0]), "sin"), (ca.fabs(x[0]) - x[0], "fabs"),
                    (x[0] ** 2.5, "constpow"), (x[0] ** x[1], "pow")]:
        with pytest.raises(ValueError, match=rf"op {name}\b"):
            lie.zero_test(e)
    # Folded away before the exact step: no op is looked at, so no error.
    assert lie.zero_test(0 * ca.sin(x[0])).method == "symbolic"
    # Division by an identically zero denominator: undefined everywhere, so an error, not an answer.
    with pytest.raises(ValueError, match="identically zero denominator"):
        lie.zero_test(1 / unfolded_zero(x[0]))
    with pytest.raises(ValueError, match="purely symbolic"):
        lie.zero_test(unfolded_zero(x[0]), ca.vertcat(x[0] + 1))


def test_zero_test_schwartz_zippel_bound_holds() -> None:
    # x1 (x1 - 1) with bits=1: S = [-2, 2), degree 2, so one point calls it zero with probability
    # exactly 2/4 = the stated bound. Over 400 seeds the false-zero frequency must not exceed the bound
    # by more than 0.1 (4 binomial standard deviations, sqrt(0.25/400) = 0.025).
    x1 = ca.SX.sym("x1")
    e = x1 * (x1 - 1)
    results = [lie.zero_test(e, bits=1, points=1, seed=s) for s in range(400)]
    assert all(r.p_false_zero == 0.5 for r in results if r.zero)  # exact: Fraction(2, 4) as a float
    freq = sum(r.zero for r in results) / len(results)
    assert freq <= 0.5 + 0.1
    assert freq > 0.0  # the small set does produce false zeros: the bound is not vacuous here
    # Deterministic: the same seed gives the same answer.
    assert lie.zero_test(e, bits=1, points=1, seed=3) == lie.zero_test(e, bits=1, points=1, seed=3)


def test_actuator_lie_derivatives_zero_test() -> None:
    m = plant.actuator(params_mod.load())
    lfh = [lie.lie_k(m.h, m.f, m.x, k) for k in range(3)]
    lglf = [lie.lie(e, m.g, m.x) for e in lfh]
    # Spec section 3 (r = 3): L_g h and L_g L_f h are identically zero, L_g L_f^2 h is not.
    assert lie.zero_test(lglf[0], m.x).zero
    assert lie.zero_test(lglf[1], m.x).zero
    res = lie.zero_test(lglf[2], m.x)
    assert not res.zero and res.p_false_zero == 0.0  # proved nonzero by an exact value
    assert lie.relative_degree(m.f, m.g, m.h, m.x) == 3
    # A true zero built from the actuator's rational Phi and Psi that CasADi does not fold.
    Phi, Psi = lglf[2], lie.lie(lfh[2], m.f, m.x)
    z = Phi * (Psi + 1) - Phi * Psi - Phi
    assert not ca.simplify(z).is_zero()
    assert lie.zero_test(z, m.x).zero
    assert not lie.zero_test(z + 1e-300 * Phi, m.x).zero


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


# --- normal_form_with_signals: an available signal replaces the model of a derivative -------------
#
# Mass-spring-damper driven by a force actuator with lag (relative degree 3), x = [q, q', F_a]:
#     m q'' = -k q - c q' + F_a + w,   tau F_a' = u - F_a,   y = q.
# By hand: y'' = (-k q - c q' + F_a + w)/m, and differentiating once more,
#     y''' = (-k q' - c q'' + F_a')/m + w'/m.
# Model of q'' (normal_form): q'' = (-k q - c q' + F_a + w)/m, so
#     Phi = 1/(m tau),  Psi = (-k q' - c (-k q - c q' + F_a)/m - F_a/tau)/m,  Lambda = -c w/m^2 + w'/m.
# Acceleration signal s for q'' (available = {1: s}); s contains w, so
#     Phi = 1/(m tau),  Psi_s = (-k q' - c s - F_a/tau)/m,  Lambda_s = w'/m.
# Dyadic constants keep every float operation exact, so identities can go through the exact zero_test.

LM, LK, LC, LTAU = 2.0, 40.0, 1.5, 0.25


def lagged() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    x = ca.SX.sym("x", 3)  # [q, q', F_a]
    q, dq, Fa = x[0], x[1], x[2]
    f = ca.vertcat(dq, (-LK * q - LC * dq + Fa) / LM, -Fa / LTAU)
    g = ca.vertcat(0, 0, 1.0 / LTAU)
    d = ca.vertcat(0, 1.0 / LM, 0)
    return x, f, g, q, d


def test_signals_textbook_model_case() -> None:
    x, f, g, h, d = lagged()
    nf = lie.normal_form(f, g, h, x, d=d)
    assert nf.r == 3 and nf.signals.numel() == 0 and nf.available == ()
    pts = RNG.uniform(-2, 2, (3, 300))
    W = RNG.uniform(-10, 10, (3, 300))
    q, dq, Fa = pts
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1 / (LM * LTAU), rtol=1e-15)
    want = (-LK * dq - LC * (-LK * q - LC * dq + Fa) / LM - Fa / LTAU) / LM  # by hand, above
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), want, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), -LC * W[0] / LM**2 + W[1] / LM, rtol=1e-14,
                               atol=1e-14)


def test_signals_textbook_acceleration() -> None:
    x, f, g, h, d = lagged()
    s = ca.SX.sym("s")
    nf = lie.normal_form_with_signals(f, g, h, x, d=d, available={1: s})
    assert nf.r == 3 and nf.available == (1,) and nf.signals.numel() == 1 and nf.signals[0].name() == "s"
    pts = RNG.uniform(-2, 2, (3, 300))
    S = RNG.uniform(-50, 50, (1, 300))
    W = RNG.uniform(-10, 10, (3, 300))
    q, dq, Fa = pts
    xs = ca.vertcat(x, s)
    # Hand-derived answer above: Psi_s = (-k q' - c s - F_a/tau)/m, Lambda_s = w'/m, Phi = 1/(m tau).
    np.testing.assert_allclose(evaluate(xs, nf.Psi, np.vstack([pts, S])), (-LK * dq - LC * S[0] - Fa / LTAU) / LM,
                               rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), W[1] / LM, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1 / (LM * LTAU), rtol=1e-15)
    assert not ca.depends_on(nf.Psi, ca.vertcat(x[0], nf.w))  # no q (it came only through q''), no w
    assert not ca.depends_on(nf.Lambda, ca.vertcat(x, s, nf.w[0]))
    # Same y''' as the model decomposition once s is the true q'' (exact zero test: dyadic constants).
    model = lie.normal_form(f, g, h, x, d=d)
    s_true = f[1] + d[1] * nf.w[0]
    diff = (ca.substitute(nf.Psi, s, s_true) + nf.Lambda
            - ca.substitute(model.Psi + model.Lambda, model.w, nf.w))
    res = lie.zero_test(diff, ca.vertcat(x, nf.w))
    assert res.zero and res.p_false_zero < 1e-60


def test_signals_two_signals_and_unused_signal() -> None:
    x, f, g, h, d = lagged()
    sq, s, sy = ca.SX.sym("sq"), ca.SX.sym("s"), ca.SX.sym("sy")
    # Signals for q' and q'': by hand Psi = (-k sq - c s - F_a/tau)/m; ordered by state index.
    nf = lie.normal_form_with_signals(f, g, h, x, d=d, available={1: s, 0: sq})
    assert nf.available == (0, 1) and [nf.signals[j].name() for j in range(2)] == ["sq", "s"]
    pts = RNG.uniform(-2, 2, (5, 200))
    want = (-LK * pts[3] - LC * pts[4] - pts[2] / LTAU) / LM
    np.testing.assert_allclose(evaluate(ca.vertcat(x, sq, s), nf.Psi, pts), want, rtol=1e-13, atol=1e-12)
    # Without a disturbance direction Lambda is 0, as in normal_form.
    nf0 = lie.normal_form_with_signals(f, g, h, x, available={1: sy})
    assert float(ca.evalf(nf0.Lambda)) == 0.0 and ca.depends_on(nf0.Psi, sy)


def test_signals_state_dependent_disturbance_stays_in_lambda() -> None:
    # F_a' = (u - F_a)/tau + F_a w as well: w also drives F_a, which has no signal, so that part stays.
    x, f, g, h, _ = lagged()
    d = ca.vertcat(0, 1.0 / LM, x[2])
    s = ca.SX.sym("s")
    model = lie.normal_form(f, g, h, x, d=d)
    nf = lie.normal_form_with_signals(f, g, h, x, d=d, available={1: s})
    pts = RNG.uniform(-2, 2, (3, 200))
    W = RNG.uniform(-10, 10, (3, 200))
    # By hand: model Lambda = -c w/m^2 + w'/m + F_a w/m; with s for q'': Lambda_s = w'/m + F_a w/m.
    np.testing.assert_allclose(evaluate(x, model.Lambda, pts, model.w, W),
                               -LC * W[0] / LM**2 + W[1] / LM + pts[2] * W[0] / LM, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), W[1] / LM + pts[2] * W[0] / LM, rtol=1e-13,
                               atol=1e-13)


def test_signals_empty_is_normal_form() -> None:
    x, f, g, h, d = lagged()
    for avail in (None, {}):
        a, b = lie.normal_form_with_signals(f, g, h, x, d=d, available=avail), lie.normal_form(f, g, h, x, d=d)
        assert a.r == b.r and a.available == () and a.signals.numel() == 0
        for name in ("Phi", "Psi", "Lambda"):
            assert str(getattr(a, name)) == str(getattr(b, name))


def test_signals_reject_signal_containing_u() -> None:
    # Lagged system: g_2 = 1/tau != 0, so a signal for F_a' would contain u and hide the input.
    x, f, g, h, d = lagged()
    with pytest.raises(ValueError, match=r"available\[2\]: g\[2\] is not identically zero"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={2: ca.SX.sym("sF")})
    # Force-driven mass-spring-damper (r = 2): the acceleration contains u (g_1 = 1/m).
    xm, fm, gm, hm = mechanical()
    with pytest.raises(ValueError, match="would contain u"):
        lie.normal_form_with_signals(fm, gm, hm, xm, available={1: ca.SX.sym("acc")})
    # ... also when g_i is zero only up to a sign symbol it does not vanish for: g = su (not zero).
    su = ca.SX.sym("su")
    with pytest.raises(ValueError, match="would contain u"):
        lie.normal_form_with_signals(fm, ca.vertcat(0, su), hm, xm, available={1: ca.SX.sym("acc")})


def test_signals_reject_bad_arguments() -> None:
    x, f, g, h, d = lagged()
    s = ca.SX.sym("s")
    with pytest.raises(ValueError, match=r"available\[3\]: not a state index; allowed are the integers 0..2"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={3: s})
    with pytest.raises(ValueError, match="not a state index"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={"v": s})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="one scalar symbol"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={1: 2 * s})
    with pytest.raises(ValueError, match="one scalar symbol"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={1: ca.SX.sym("s2", 2)})
    with pytest.raises(ValueError, match="state or disturbance symbol"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={1: x[0]})
    with pytest.raises(ValueError, match=r"already used for available\[0\]"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={0: s, 1: s})
