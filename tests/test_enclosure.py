"""Enclosures and minima (design/enclosure.py, through design/certificate.py): the mean-value form,
interval_bound, bound_minimum.

Independent references: hand-computed ranges, the closed form of an affine function's range, the spec's
closed form of Phi (tests/closed_forms.py), and exact rational evaluation of the CasADi graphs with
:class:`fractions.Fraction` (``exact_at``, tests/closed_forms.py).
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from design import certificate
from design import params as params_mod
from design.params import Params
from tests.closed_forms import closed_form_phi, enclosure_misses, exact_at
from tests.conftest import check_enclosure, random_boxes, random_expression, sample_in, uses_op


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


# --- interval_bound: the natural extension met with the mean-value form -----------------------


@pytest.mark.parametrize("seed", range(12))
def test_interval_bound_encloses_random_functions(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    x = ca.SX.sym("x", 3)
    xs = [x[0], x[1], x[2]]
    # Every variable appears (dense gradient) and boxes have positive width: the setting of certify().
    # OP_INV (1/x, which CasADi's derivatives of a/b produce) is supported like OP_DIV, so no draw is filtered.
    e = random_expression(rng, xs, 5) - random_expression(rng, xs, 3) + 0.25 * (x[0] - x[1] + x[2])
    f = ca.Function("f", [x], [e])
    assert ca.jacobian(e, x).nnz() == 3
    c = rng.uniform(-3, 3, (3, 60))
    w = rng.uniform(0.01, 2, (3, 60))
    lo, hi = c - w / 2, c + w / 2
    b_lo, b_hi = certificate.interval_bound(f, list(lo), list(hi))
    check_enclosure(f, lo, hi, b_lo, b_hi, rng)
    # The meet with the mean-value form can only tighten the natural extension.
    (n_lo, n_hi), = certificate.interval_eval(f, list(lo), list(hi))
    ok = np.isfinite(b_lo) & np.isfinite(n_lo)
    assert np.all(b_lo[ok] >= n_lo[ok]) and np.all(b_hi[ok] <= n_hi[ok])


def test_interval_bound_sparse_gradient() -> None:
    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [x[2]])  # df/dx = [0, 0, 1]: one nonzero, at column 2
    lo = [np.array([0.0]), np.array([0.0]), np.array([0.0])]
    hi = [np.array([0.0]), np.array([0.0]), np.array([1.0])]
    b_lo, b_hi = certificate.interval_bound(f, lo, hi)
    # The range of x2 over x2 in [0, 1] is [0, 1] (by hand). Reading the sparse gradient's nonzero 0 as column 0
    # would give [0.5, 0.5]; the dense gradient gives [0, 1] up to the outward rounding (a few ulps).
    assert b_lo[0] <= 0.0 and b_hi[0] >= 1.0
    np.testing.assert_allclose([b_lo[0], b_hi[0]], [0.0, 1.0], rtol=0, atol=1e-15)


def test_interval_bound_zero_width_side_unbounded_gradient() -> None:
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [x[0] * x[0] / x[1]])  # d/dx0 = 2 x0 / x1: unbounded while x1 spans 0
    lo = [np.array([1.0]), np.array([-1.0])]  # x0 fixed at 1 (zero width); f(centre) = f(1, 0.5) = 2 is finite
    hi = [np.array([1.0]), np.array([2.0])]
    b_lo, b_hi = certificate.interval_bound(f, lo, hi)
    # 1/x1 over x1 in [-1, 2] takes every real value, so [-inf, inf] is the only enclosure; NaN is none at all.
    assert b_lo[0] == -np.inf and b_hi[0] == np.inf
    # With x1 away from 0 the zero-width side adds exactly nothing: x0^2/x1 on x0 = 1, x1 in [1, 2] is [0.5, 1].
    b_lo, b_hi = certificate.interval_bound(f, [np.array([1.0]), np.array([1.0])], [np.array([1.0]), np.array([2.0])])
    np.testing.assert_allclose([b_lo[0], b_hi[0]], [0.5, 1.0], rtol=1e-15)
    assert b_lo[0] <= 0.5 and b_hi[0] >= 1.0


def test_interval_bound_linear_is_tight() -> None:
    # For an affine function the mean-value form is exact: [min, max] over the box corners.
    x = ca.SX.sym("x", 3)
    a = np.array([2.0, -3.0, 0.5])
    f = ca.Function("f", [x], [ca.dot(ca.DM(a), x) + 1.0])
    rng = np.random.default_rng(3)
    lo, hi = random_boxes(rng, 3, 50)
    b_lo, b_hi = certificate.interval_bound(f, list(lo), list(hi))
    want_lo = 1.0 + np.sum(np.minimum(a[:, None] * lo, a[:, None] * hi), axis=0)
    want_hi = 1.0 + np.sum(np.maximum(a[:, None] * lo, a[:, None] * hi), axis=0)
    # Closed form of the range of a.x + 1 over a box; slack: the module's outward rounding (one ulp per
    # operation, about ten operations on numbers below 20).
    np.testing.assert_allclose(b_lo, want_lo, rtol=0, atol=1e-13)
    np.testing.assert_allclose(b_hi, want_hi, rtol=0, atol=1e-13)
    assert np.all(b_lo <= want_lo) and np.all(b_hi >= want_hi)


# --- rigour of the rounding --------------------------------------------------------------------


def _small_boxes(rng: np.random.Generator, centre_lo: np.ndarray, centre_hi: np.ndarray, n: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """n boxes with centres uniform in [centre_lo, centre_hi] and relative widths 1e-15..1e-3, some 0."""
    span = (centre_hi - centre_lo)[:, None]
    c = centre_lo[:, None] + rng.random((len(centre_lo), n)) * span
    w = span * 10.0 ** rng.uniform(-15, -3, c.shape) * (rng.random(c.shape) > 0.1)
    w[:, : n // 20] = 0.0  # a few points: the enclosure's width is then rounding alone
    return c - w / 2, c + w / 2


def _three_forms(f: ca.Function, lo: np.ndarray, hi: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    nat = certificate.interval_eval(f, list(lo), list(hi))[0]
    mv_lo, mv_hi, _ = certificate.mean_value_form(f, list(lo), list(hi))
    return {"natural": nat, "mean-value": (mv_lo, mv_hi), "meet": certificate.interval_bound(f, list(lo), list(hi))}


@pytest.mark.parametrize("sign", [1, -1])
def test_phi_enclosures_hold_the_exact_values(p: Params, phi_fns: dict[int, ca.Function], sign: int) -> None:
    # 500 small boxes x 20 points (corners lo, hi included) = 10^4 exact values of Phi per sign, each inside
    # the natural, the mean-value and the meet enclosure of its box.
    rng = np.random.default_rng(11 + sign)
    f = phi_fns[sign]
    lo, hi = _small_boxes(rng, np.array([1e5, 1e5, -1.0, -0.072]), np.array([7e5, 7e5, 1.0, 0.072]), 500)
    pts = sample_in(rng, lo, hi, 20)
    vals = exact_at(f, pts)
    assert sum(v is not None for row in vals for v in row) >= 10_000
    # The graph is the spec's Phi (closed form, tests/closed_forms.py), so the exact values are Phi's.
    np.testing.assert_allclose([float(v) for v in vals[7]], closed_form_phi(p, pts[:, 7, :], sign), rtol=1e-12)
    for name, (b_lo, b_hi) in _three_forms(f, lo, hi).items():
        assert enclosure_misses(vals, b_lo, b_hi) == [], name
        # Useful as well as valid: on a point box the width is rounding only (1e-12 relative at most).
        pt = np.all(lo == hi, axis=0)
        assert np.all(b_hi[pt] - b_lo[pt] <= 1e-12 * np.abs(b_hi[pt])), name


def round_to_nearest_mean_value(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray]
                                ) -> tuple[np.ndarray, np.ndarray]:
    """A mean-value form rounded to nearest instead of outward: kept to show the test can fail.

    f(c) by plain float evaluation with a relative slack of 1e-13; x - c, the products and the sums rounded
    to nearest.
    """
    grad = certificate.gradient_function(f)
    c = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
    fc = np.asarray(f.map(len(lo[0]))(np.vstack(c))).ravel()
    m_lo, m_hi = fc - 1e-13 * np.abs(fc), fc + 1e-13 * np.abs(fc)
    for j, (g_lo, g_hi) in enumerate(certificate.interval_eval(grad, lo, hi)):
        r_lo, r_hi = lo[j] - c[j], hi[j] - c[j]
        cands = np.stack([g_lo * r_lo, g_lo * r_hi, g_hi * r_lo, g_hi * r_hi])
        m_lo, m_hi = m_lo + cands.min(axis=0), m_hi + cands.max(axis=0)
    return m_lo, m_hi


def test_enclosures_survive_catastrophic_cancellation() -> None:
    # x0^2 - (x0 - 1)(x0 + 1) + x1 is exactly 1 + x1, but at x0 ~ 1e8..1e9 the float evaluation of x0^2
    # loses up to ulp(x0^2)/2 = 64: f(c) in floats is off by O(1..100) while 1e-13 |f(c)| is ~1e-13.
    x = ca.SX.sym("x", 2)
    e = x[0] * x[0] - (x[0] - 1) * (x[0] + 1) + x[1]
    f = ca.Function("f", [x], [e])
    # CasADi keeps the cancelling form (sq, then the product of x0 - 1 and x0 + 1): the test is not vacuous.
    assert uses_op(e, x, ca.OP_SQ) and uses_op(e, x, ca.OP_MUL)
    rng = np.random.default_rng(21)
    n = 500
    c0, c1 = rng.uniform(1e8, 1e9, n), rng.uniform(-1, 1, n)
    w0 = np.spacing(c0) * rng.integers(0, 8, n)  # 0 to 8 ulps of x0
    w1 = 10.0 ** rng.uniform(-12, -4, n)
    lo, hi = np.stack([c0 - w0, c1 - w1]), np.stack([c0 + w0, c1 + w1])
    pts = sample_in(rng, lo, hi, 20)
    vals = exact_at(f, pts)
    assert vals[0][0] == 1 + Fraction(float(pts[1, 0, 0]))  # the oracle: exactly 1 + x1
    assert sum(len(row) for row in vals) >= 10_000
    forms = _three_forms(f, lo, hi)
    for name, (b_lo, b_hi) in forms.items():
        assert enclosure_misses(vals, b_lo, b_hi) == [], name
    # The mean-value form is the sharp one here (its width is f(c)'s rounding, not the x0 width times 4e9).
    mv_w, nat_w = forms["mean-value"][1] - forms["mean-value"][0], forms["natural"][1] - forms["natural"][0]
    assert np.median(mv_w) < np.median(nat_w)
    # The pre-fix computation excludes the exact value at the centre of most of these boxes: this test fails on it.
    (n_lo, n_hi), = certificate.interval_eval(f, list(lo), list(hi))
    o_lo, o_hi = round_to_nearest_mean_value(f, list(lo), list(hi))
    centres = ((lo + hi) / 2)[:, :, None]
    old_misses = enclosure_misses(exact_at(f, centres), np.maximum(n_lo, o_lo), np.minimum(n_hi, o_hi))
    assert len(old_misses) > n // 2


def test_bound_minimum_of_known_functions() -> None:
    x = ca.SX.sym("x", 2)
    cases = [
        ((x[0] - 0.25) ** 2 + (x[1] + 0.5) ** 2 + 1.0, 1.0),  # interior minimum, exactly 1 at (0.25, -0.5)
        (x[0] + 2 * x[1], -3.0),                                # at the corner (-1, -1)
        (-(x[0] * x[0]) + x[1] * x[1], -1.0),                  # concave in x0: on the faces x0 = +-1, x1 = 0
    ]
    lo, hi = np.array([[-1.0, -1.0]]).T, np.array([[1.0, 1.0]]).T
    for e, want in cases:
        f = ca.Function("f", [x], [e])
        for tol in (1e-3, 1e-9):
            mb = certificate.bound_minimum(f, lo, hi, tol=tol)
            assert mb.converged and mb.upper - mb.lower <= tol
            assert mb.lower <= want <= mb.upper, (e, mb)
            # U is the value at a point of the domain (up to its outward rounding).
            assert np.all((mb.upper_point >= -1) & (mb.upper_point <= 1))
            assert float(ca.evalf(ca.substitute(e, x, ca.DM(mb.upper_point)))) <= mb.upper
