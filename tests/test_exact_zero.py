"""The exact zero test (design/exact_zero.py, through design/lie.py): is_identically_zero and zero_test.

Identities CasADi does not fold, decided by exact rational evaluation at random points with the
Schwartz-Zippel bound. References: Isidori, *Nonlinear Control Systems*, 3rd ed., sections 4.1-4.2 (relative degree,
normal form); Khalil, *Nonlinear Systems*, 3rd ed., section 13.2.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from design import lie, plant
from design import params as params_mod
from tests.conftest import evaluate

RNG = np.random.default_rng(20261212)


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
