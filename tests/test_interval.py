"""Interval arithmetic on CasADi graphs (design/interval.py, through design/certificate.py): interval_eval.

Independent references: hand-computed ranges, the defining property of an enclosure checked at sampled
points, and exact rational evaluation of the same graphs with :class:`fractions.Fraction`
(``exact_at``, tests/closed_forms.py) for the outward rounding.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from design import certificate
from tests.closed_forms import enclosure_misses, exact_at
from tests.conftest import check_enclosure, random_boxes, random_expression, sample_in, uses_op

# --- interval arithmetic ---------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("seed", range(12))
def test_interval_eval_encloses_random_functions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = ca.SX.sym("x", 3)
    xs = [x[0], x[1], x[2]]
    e = random_expression(rng, xs, 5) + random_expression(rng, xs, 4) * x[0]
    f = ca.Function("f", [x], [e])
    lo, hi = random_boxes(rng, 3, 60)
    (b_lo, b_hi), = certificate.interval_eval(f, list(lo), list(hi))
    assert np.all(b_lo <= b_hi)
    assert check_enclosure(f, lo, hi, b_lo, b_hi, rng) > 0


def test_interval_eval_flags_poles() -> None:
    # x1 * (2/x0) with x1 = 0 exactly and x0 in [-1, 1]: the product rule 0 * inf = 0 alone would return [0, 0],
    # but the function is undefined at x0 = 0, so the only honest enclosure is (-inf, inf) ...
    x = ca.SX.sym("x", 2)
    e = x[1] * (2 / x[0])
    assert uses_op(e, x, ca.OP_MUL)  # CasADi keeps the product (x1 * (1/x0) would become x1/x0)
    f = ca.Function("f", [x], [e])
    (lo, hi), = certificate.interval_eval(f, [np.array([-1.0, 1.0]), np.array([0.0, 0.0])],
                                          [np.array([1.0, 2.0]), np.array([0.0, 0.0])])
    assert (lo[0], hi[0]) == (-np.inf, np.inf)
    # ... while with x0 in [1, 2] it is defined, and exactly 0.
    assert abs(lo[1]) <= 5e-324 and abs(hi[1]) <= 5e-324
    # A mean-value form must not be trusted on a box with a pole, even when f(c) and the gradient look finite.
    b_lo, b_hi = certificate.interval_bound(f, [np.array([-1.0]), np.array([0.0])], [np.array([1.0]), np.array([0.0])])
    assert (b_lo[0], b_hi[0]) == (-np.inf, np.inf)


def test_interval_eval_reciprocal() -> None:
    x = ca.SX.sym("x")
    f = ca.Function("g", [x], [1 / (1 + x**2)])
    assert uses_op(1 / (1 + x**2), x, ca.OP_INV)  # CasADi writes 1/e as OP_INV: the op this test is about
    (lo, hi), = certificate.interval_eval(f, [np.array([-1.0])], [np.array([2.0])])
    np.testing.assert_allclose([lo[0], hi[0]], [0.2, 1.0], rtol=1e-14)  # by hand


def test_interval_eval_polynomial_and_rational_by_hand() -> None:
    x = ca.SX.sym("x")
    # x^2 - 2x on [0, 3]: natural extension (x*x - 2x) = [0, 9] - [0, 6] = [-6, 9] (by hand);
    # the true range is [-1, 3].
    f = ca.Function("f", [x], [x * x - 2 * x])
    (lo, hi), = certificate.interval_eval(f, [np.array([0.0])], [np.array([3.0])])
    np.testing.assert_allclose([lo[0], hi[0]], [-6.0, 9.0], rtol=1e-14)
    # 2 / (1 + x^2) on [-1, 2]: sq gives [0, 4], so [2/5, 2] exactly (by hand).
    g = ca.Function("g", [x], [2 / (1 + x**2)])
    (lo, hi), = certificate.interval_eval(g, [np.array([-1.0])], [np.array([2.0])])
    np.testing.assert_allclose([lo[0], hi[0]], [0.4, 2.0], rtol=1e-14)
    # A denominator spanning 0 gives an unbounded (but valid) enclosure.
    h = ca.Function("h", [x], [3 / x])
    (lo, hi), = certificate.interval_eval(h, [np.array([-1.0])], [np.array([2.0])])
    assert lo[0] <= -1e300 and hi[0] >= 1e300


def test_interval_eval_several_inputs() -> None:
    a, b = ca.SX.sym("a"), ca.SX.sym("b", 2)
    f = ca.Function("f", [a, b], [a * b[1] - b[0]])
    # a in [1, 2], b0 in [0, 1], b1 in [-1, 3]: [1,2]*[-1,3] - [0,1] = [-2, 6] - [0, 1] = [-3, 6] (by hand).
    lo = [np.array([1.0]), np.array([0.0]), np.array([-1.0])]
    hi = [np.array([2.0]), np.array([1.0]), np.array([3.0])]
    (r_lo, r_hi), = certificate.interval_eval(f, lo, hi)
    np.testing.assert_allclose([r_lo[0], r_hi[0]], [-3.0, 6.0], rtol=1e-14)


def test_interval_eval_rejects_unsupported() -> None:
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="not supported"):
        certificate.interval_eval(ca.Function("s", [x], [ca.sin(x)]), [np.array([0.0])], [np.array([1.0])])
    xm = ca.MX.sym("x")
    with pytest.raises(ValueError, match="SX Function"):
        certificate.interval_eval(ca.Function("m", [xm], [2 * xm]), [np.array([0.0])], [np.array([1.0])])


# --- rigour of the rounding --------------------------------------------------------------------


def _random_doubles(rng: np.random.Generator, n: int) -> np.ndarray:
    """Doubles of random sign and magnitude 1e-6..1e6, most of whose sums, products and quotients are inexact."""
    return rng.uniform(-1, 1, n) * 10.0 ** rng.integers(-6, 7, n)


@pytest.mark.parametrize("name", ["add", "sub", "mul", "div", "inv", "sq", "twice", "neg"])
def test_each_op_rounds_outward_by_one_ulp(name: str) -> None:
    # Degenerate boxes [a, a], [b, b]: the exact result (Fraction) must lie in the enclosure. Rounding to
    # nearest alone puts the computed end on the wrong side of the exact value for about half of the inexact
    # results, so an op without its outward step fails here; a width above 2 ulps means more than one ulp.
    x = ca.SX.sym("x", 2)
    e = {"add": x[0] + x[1], "sub": x[0] - x[1], "mul": x[0] * x[1], "div": x[0] / x[1], "inv": 1 / x[0],
         "sq": x[0] ** 2, "twice": x[0] + x[0], "neg": -x[0]}[name]
    op = {"add": ca.OP_ADD, "sub": ca.OP_SUB, "mul": ca.OP_MUL, "div": ca.OP_DIV, "inv": ca.OP_INV,
          "sq": ca.OP_SQ, "twice": ca.OP_TWICE, "neg": ca.OP_NEG}[name]
    assert uses_op(e, x, op)
    f = ca.Function("f", [x], [e])
    rng = np.random.default_rng(7)
    a, b = _random_doubles(rng, 2000), _random_doubles(rng, 2000)
    (lo, hi), = certificate.interval_eval(f, [a, b], [a, b])
    pts = np.stack([a, b])[:, :, None]
    vals = exact_at(f, pts)
    assert enclosure_misses(vals, lo, hi) == []
    inexact = np.array([Fraction(float(row[0])) != row[0] for row in vals])  # exact result is not a double
    if name == "neg":
        assert np.all(lo == hi)  # negation is exact and not widened
    else:
        assert np.all(lo[inexact] < hi[inexact])
        assert np.all(hi <= np.nextafter(np.nextafter(lo, np.inf), np.inf))  # at most 2 ulps wide: one each side
    if name in ("add", "sub", "mul", "div", "inv", "sq"):
        assert inexact.mean() > 0.3  # the draw does exercise the rounding


@pytest.mark.parametrize("seed", range(8))
def test_interval_eval_encloses_exact_values_of_random_functions(seed: int) -> None:
    # Tiny boxes (width 0 to a few ulps): the enclosure is then a few ulps wide and only the outward rounding
    # keeps the exact value (Fraction arithmetic on the same graph) inside.
    rng = np.random.default_rng(300 + seed)
    x = ca.SX.sym("x", 3)
    xs = [x[0], x[1], x[2]]
    f = ca.Function("f", [x], [random_expression(rng, xs, 5) + random_expression(rng, xs, 4) * x[0]])
    c = rng.uniform(-3, 3, (3, 80))
    w = np.abs(np.spacing(c)) * rng.integers(0, 4, (3, 80))  # np.spacing is negative for negative c
    lo, hi = c - w, c + w
    pts = sample_in(rng, lo, hi, 6)
    vals = exact_at(f, pts)
    (b_lo, b_hi), = certificate.interval_eval(f, list(lo), list(hi))
    assert enclosure_misses(vals, b_lo, b_hi) == []
    b_lo, b_hi = certificate.interval_bound(f, list(lo), list(hi))
    assert enclosure_misses(vals, b_lo, b_hi) == []
