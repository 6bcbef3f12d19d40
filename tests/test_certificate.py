"""Relative-degree certificate (design/certificate.py): symbolic zeros, interval proofs, CLI.

Independent references: the spec's closed form of Phi (tests/closed_forms.py), exact rational
evaluation of the CasADi graphs with :class:`fractions.Fraction` (:func:`exact_eval`), and
scipy.optimize for the minimum of Phi.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

from design import certificate, derived
from design import params as params_mod
from design.lie import is_identically_zero
from design.params import Params
from tests.closed_forms import closed_form_phi

ROOT = Path(__file__).resolve().parents[1]
BAR = 1e5


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


@pytest.fixture(scope="module")
def cert(p: Params) -> certificate.Certificate:
    return certificate.certify(p)


@pytest.fixture(scope="module")
def phi_fns(p: Params) -> dict[int, ca.Function]:
    """Phi for sign u = +1 and -1 as SX Functions of x = [p_N, p_P, v, y], built as certify() builds them."""
    terms = derived.actuator_terms(p)
    m, nf = terms.model, terms.nf
    return {s: ca.Function("Phi_s", [m.x], [ca.simplify(ca.substitute(nf.Phi, m.su, ca.SX(s)))]) for s in (1, -1)}


def _program(f: ca.Function) -> list[tuple[int, list[int], list[int], float]]:
    """The instruction list of an SX Function: (op, output, input, constant) per instruction."""
    return [(f.instruction_id(k), f.instruction_output(k), f.instruction_input(k),
             f.instruction_constant(k) if f.instruction_id(k) == ca.OP_CONST else 0.0)
            for k in range(f.n_instructions())]


def exact_eval(f: ca.Function, x: np.ndarray, program: list | None = None) -> Fraction | None:
    """Exact rational value of the first output nonzero of an SX Function at the point x.

    Runs the same instruction list as ``certificate.interval_eval``, but in Fraction arithmetic on the
    graph's double constants and the double inputs: no rounding at all. None where a divisor is 0.
    """
    offsets = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
    r: dict[int, Fraction] = {}
    for op, o, i, const in _program(f) if program is None else program:
        if op == ca.OP_CONST:
            r[o[0]] = Fraction(const)
        elif op == ca.OP_INPUT:
            r[o[0]] = Fraction(float(x[offsets[i[0]] + i[1]]))
        elif op == ca.OP_OUTPUT:
            if o[0] == 0 and o[1] == 0:
                return r[i[0]]
        elif op in (ca.OP_DIV, ca.OP_INV):
            num, den = (r[i[0]], r[i[1]]) if op == ca.OP_DIV else (Fraction(1), r[i[0]])
            if den == 0:
                return None
            r[o[0]] = num / den
        elif op == ca.OP_ADD:
            r[o[0]] = r[i[0]] + r[i[1]]
        elif op == ca.OP_SUB:
            r[o[0]] = r[i[0]] - r[i[1]]
        elif op == ca.OP_MUL:
            r[o[0]] = r[i[0]] * r[i[1]]
        elif op == ca.OP_NEG:
            r[o[0]] = -r[i[0]]
        elif op == ca.OP_TWICE:
            r[o[0]] = 2 * r[i[0]]
        elif op == ca.OP_SQ:
            r[o[0]] = r[i[0]] * r[i[0]]
        elif op == ca.OP_ASSIGN:
            r[o[0]] = r[i[0]]
        else:
            raise ValueError(f"exact_eval: op {op}")
    return Fraction(0)  # structural zero output


def exact_at(f: ca.Function, pts: np.ndarray) -> list[list[Fraction | None]]:
    """:func:`exact_eval` at pts of shape (dim, boxes, points): one list of values per box."""
    prog = _program(f)
    return [[exact_eval(f, pts[:, b, j], prog) for j in range(pts.shape[2])] for b in range(pts.shape[1])]


def enclosure_misses(vals: list[list[Fraction | None]], b_lo: np.ndarray, b_hi: np.ndarray) -> list[tuple]:
    """(box, point, value, lower, upper) of every exact value outside its box's enclosure [b_lo, b_hi]."""
    misses = []
    for b, row in enumerate(vals):
        # NaN is no enclosure at all; an infinite end bounds nothing on its side.
        if np.isnan(b_lo[b]) or np.isnan(b_hi[b]):
            misses.append((b, -1, None, float(b_lo[b]), float(b_hi[b])))
            continue
        lo_b = Fraction(float(b_lo[b])) if np.isfinite(b_lo[b]) else None
        hi_b = Fraction(float(b_hi[b])) if np.isfinite(b_hi[b]) else None
        for j, v in enumerate(row):
            if v is not None and ((lo_b is not None and v < lo_b) or (hi_b is not None and v > hi_b)):
                misses.append((b, j, float(v), float(b_lo[b]), float(b_hi[b])))
    return misses


# --- symbolic part ---------------------------------------------------------------------------


def test_relative_degree_three(cert: certificate.Certificate) -> None:
    # Spec section 3: u appears first in sigma''', so r = 3.
    assert cert.relative_degree == 3
    assert cert.lg_h_zero is True
    assert cert.lg_lfh_zero is True
    assert cert.lglf2h_nonzero is True
    assert cert.u_free_derivatives is True


def test_lg_terms_are_symbolic_zeros(p: Params) -> None:
    terms = derived.actuator_terms(p)
    nf, m = terms.nf, terms.model
    for k in (0, 1):
        e = ca.simplify(ca.SX(nf.lglf[k]))
        assert is_identically_zero(nf.lglf[k])
        # The constant zero, not a small expression: no dependence on x or on sign u, value exactly 0.
        assert not ca.depends_on(e, m.x) and not ca.depends_on(e, m.su)
        assert e.nnz() == 0 or float(ca.evalf(e)) == 0.0
    assert not is_identically_zero(nf.lglf[2])
    assert ca.depends_on(nf.lglf[2], m.x)


def test_is_identically_zero_is_not_fooled_by_small_values(p: Params) -> None:
    x = derived.actuator_terms(p).model.x
    # Numerically negligible over the domain, but not zero: must not count as zero.
    assert not is_identically_zero(1e-300 * x[0])
    assert not is_identically_zero(1e-300 * x[0] * x[3] + 0 * x[1])
    assert not is_identically_zero(ca.SX(1e-300))
    assert is_identically_zero(0 * x[0] + (x[1] - x[1]))


# --- interval arithmetic ---------------------------------------------------------------------


def random_expression(rng: np.random.Generator, xs: list[ca.SX], depth: int) -> ca.SX:
    """A random polynomial/rational expression tree over xs with + - * / sq neg and constants."""
    if depth == 0 or rng.random() < 0.15:
        if rng.random() < 0.3:
            return ca.SX(float(rng.uniform(-3, 3)))
        return xs[int(rng.integers(len(xs)))]
    op = rng.choice(["add", "sub", "mul", "div", "sq", "neg", "twice"])
    a = random_expression(rng, xs, depth - 1)
    if op == "sq":
        return a * a if rng.random() < 0.5 else a**2
    if op == "neg":
        return -a
    if op == "twice":
        return a + a
    b = random_expression(rng, xs, depth - 1)
    if op == "add":
        return a + b
    if op == "sub":
        return a - b
    if op == "mul":
        return a * b
    # Rational: keep most denominators away from 0 so most bounds are finite.
    return a / (1.5 + b * b) if rng.random() < 0.7 else a / b


def random_boxes(rng: np.random.Generator, n_dim: int, n_box: int) -> tuple[np.ndarray, np.ndarray]:
    c = rng.uniform(-3, 3, (n_dim, n_box))
    w = rng.uniform(0, 2, (n_dim, n_box)) * (rng.random((n_dim, n_box)) > 0.1)  # some zero-width sides
    return c - w / 2, c + w / 2


def sample_in(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """n points per box, including the corners lo and hi: shape (dim, boxes, n)."""
    t = rng.random((*lo.shape, n))
    t[..., 0], t[..., 1] = 0.0, 1.0
    return lo[..., None] + t * (hi - lo)[..., None]


def uses_op(e: ca.SX, x: ca.SX, op: int) -> bool:
    f = ca.Function("u", [x], [e])
    return any(f.instruction_id(k) == op for k in range(f.n_instructions()))


def check_enclosure(f: ca.Function, lo: np.ndarray, hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray,
                    rng: np.random.Generator) -> int:
    pts = sample_in(rng, lo, hi, 40)
    dim, nb, ns = pts.shape
    vals = np.asarray(f.map(nb * ns)(pts.reshape(dim, -1))).reshape(nb, ns)
    finite = np.isfinite(vals)
    # The defining property of an interval enclosure: every point value lies in [lo, hi].
    inside = (vals >= b_lo[:, None]) & (vals <= b_hi[:, None])
    assert np.all(inside | ~finite), f"{f}: {np.sum(~inside & finite)} sample values outside the enclosure"
    return int(np.sum(finite))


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
    """The mean-value form as design/certificate.py computed it before issue 12: kept to show the test can fail.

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


# --- Phi bounds ------------------------------------------------------------------------------


def test_phi_interval_lower_bound_below_grid_min(cert: certificate.Certificate, p: Params) -> None:
    rng = np.random.default_rng(5)
    n = 20000
    X = np.vstack([rng.uniform(1e5, 7e5, n), rng.uniform(1e5, 7e5, n), rng.uniform(-1, 1, n),
                   rng.uniform(-0.072, 0.072, n)])
    for s in cert.signs:
        assert s.interval_min <= s.grid_min
        # A valid lower bound is below every sampled value of the spec's closed form (spec section 3).
        assert s.interval_min <= float(np.min(closed_form_phi(p, X, s.sign)))
        assert s.interval_min <= s.corner_phi
        # The proof succeeded over the whole domain for the configured bound: every leaf of it is above phi_min.
        assert s.interval_min >= p.certificate.phi_min
        assert s.proof_leaf_min >= p.certificate.phi_min
    assert cert.certified_fraction == 1.0
    assert cert.certified_subdomain["p_N"] == [1e5, 7e5]


def test_phi_grid_min_matches_closed_form(cert: certificate.Certificate, p: Params) -> None:
    # Independent recomputation of the sampling check on the same grid (41 pressures, 10 strokes).
    pg = np.linspace(1e5, 7e5, p.certificate.grid)
    yg = np.linspace(-0.072, 0.072, max(5, p.certificate.grid // 4))
    PN, PP, Y = (a.ravel() for a in np.meshgrid(pg, pg, yg, indexing="ij"))
    X = np.vstack([PN, PP, 0 * PN, Y])
    for s in cert.signs:
        vals = closed_form_phi(p, X, s.sign)
        np.testing.assert_allclose(s.grid_min, np.min(vals), rtol=1e-12)  # spec section 3 closed form
        # The minimum sits at the corner spec section 3 names: p_P -> 7 bar with p_N -> 1 bar (u > 0), or the mirror.
        corner = (1e5, 7e5) if s.sign > 0 else (7e5, 1e5)
        assert (s.grid_argmin["p_N"], s.grid_argmin["p_P"]) == corner
        assert (s.corner["p_N"], s.corner["p_P"]) == corner
        cx = np.array([[corner[0]], [corner[1]], [0.0], [s.corner["y"]]])
        np.testing.assert_allclose(s.corner_phi, closed_form_phi(p, cx, s.sign)[0], rtol=1e-12)


def test_truth_psi_vanishes_at_the_ends(cert: certificate.Certificate) -> None:
    # valve-model.md: psi(p,+) -> 0 as p -> p_s and psi(p,-) -> 0 as p -> p_a (the true Phi vanishes at the corners).
    assert cert.truth_psi_at_ends == {"psi_pos_at_p_max": 0.0, "psi_neg_at_p_min": 0.0}


def independent_minimum(p: Params, sign: int) -> tuple[float, np.ndarray]:
    """Minimum of the spec's closed form of Phi near its corner, without the module: scipy and a dense grid.

    L-BFGS-B over (p_N, p_P, y) in bar and mm from the corner, and a grid of 11 x 11 pressures within 0.05 bar
    of the corner times 14401 strokes (0.01 mm apart); returns the smaller value and its state.
    """
    corner = (1.0, 7.0, 18.5) if sign > 0 else (7.0, 1.0, -18.5)

    def phi(z: np.ndarray) -> float:
        return float(closed_form_phi(p, np.array([z[0] * BAR, z[1] * BAR, 0.0, z[2] * 1e-3]), sign))

    res = minimize(phi, np.array(corner), method="L-BFGS-B", bounds=[(1, 7), (1, 7), (-72, 72)],
                   options={"ftol": 1e-15, "gtol": 1e-12})
    best, arg = float(res.fun), np.array([res.x[0] * BAR, res.x[1] * BAR, 0.0, res.x[2] * 1e-3])
    near = np.linspace(0.0, 0.05, 11) * BAR
    pn = 1e5 + near if sign > 0 else 7e5 - near
    pp = 7e5 - near if sign > 0 else 1e5 + near
    PN, PP, Y = (a.ravel() for a in np.meshgrid(pn, pp, np.linspace(-0.072, 0.072, 14401), indexing="ij"))
    X = np.vstack([PN, PP, 0 * PN, Y])
    vals = closed_form_phi(p, X, sign)
    k = int(np.argmin(vals))
    if vals[k] < best:
        best, arg = float(vals[k]), X[:, k]
    return best, arg


def test_sharp_minimum_bracket(cert: certificate.Certificate, p: Params, phi_fns: dict[int, ca.Function]) -> None:
    for s in cert.signs:
        L, U, tol = s.interval_min, s.min_upper, s.min_tol
        assert tol == certificate.MIN_TOL
        assert s.min_converged and 0 <= U - L <= tol
        assert L <= s.grid_min and L <= s.corner_phi
        m_ind, x_ind = independent_minimum(p, s.sign)
        # L is certified, so it is below the independent minimum (float noise of the closed form: 1e-12 rel) ...
        assert L <= m_ind * (1 + 1e-12)
        # ... and sharp: within tol of it. The proof's stopping value (~50) or the grid minimum (133.9) fail here.
        assert m_ind - L <= tol
        assert abs(U - m_ind) <= tol
        # U is a value of Phi at a point: the exact value there (Fraction) is <= U, and U is that value up to
        # rounding (closed form).
        pt = s.min_upper_point
        xu = np.array([pt["p_N"], pt["p_P"], 0.0, pt["y"]])
        assert exact_eval(phi_fns[s.sign], xu) <= Fraction(U)
        np.testing.assert_allclose(U, closed_form_phi(p, xu, s.sign), rtol=1e-12)
        # Both sit at the vanishing corner (p_N = 1 bar, p_P = 7 bar for u > 0), y near 18.5 mm.
        assert (pt["p_N"], pt["p_P"]) == ((1e5, 7e5) if s.sign > 0 else (7e5, 1e5))
        assert abs(pt["y"] - x_ind[3]) < 1e-3 and abs(abs(x_ind[3]) - 0.0185) < 1e-3
        box = s.interval_argmin_box
        assert box["p_N"][0] <= x_ind[0] <= box["p_N"][1] and box["p_P"][0] <= x_ind[1] <= box["p_P"][1]
        assert s.min_boxes > 0
    # Phi(p_N, p_P, y) = Phi_-(p_P, p_N, -y): the two signs mirror each other.
    a, b = cert.signs
    np.testing.assert_allclose([a.interval_min, a.min_upper], [b.interval_min, b.min_upper], rtol=1e-12)


def test_bound_minimum_tolerance_is_honoured(p: Params, phi_fns: dict[int, ca.Function]) -> None:
    # A tighter tolerance tightens the bracket around the same minimum; it still holds the independent one.
    m_ind, _ = independent_minimum(p, 1)
    lo, hi = certificate._initial_boxes(p.domain, 4)
    for tol in (0.05, 1e-6):
        mb = certificate.bound_minimum(phi_fns[1], lo, hi, tol=tol)
        assert mb.converged and mb.upper - mb.lower <= tol
        assert mb.lower <= m_ind * (1 + 1e-12) and m_ind - mb.lower <= tol + 1e-9 * m_ind


def test_certificate_fails_for_a_bound_above_the_minimum(p: Params) -> None:
    # The true minimum of Phi is about 133.13 (m/s^3)/V at the corner (closed form); a bound of 140 cannot be
    # proved near the corners, but it holds on a smaller symmetric pressure box.
    bound = 140.0
    corner = np.array([[1e5], [7e5], [0.0], [0.0185]])
    assert closed_form_phi(p, corner, 1.0)[0] < bound
    q = replace(p, certificate=replace(p.certificate, phi_min=bound, boxes=2, grid=5))
    c = certificate.certify(q)
    assert c.certified_fraction < 1.0
    for s in c.signs:
        # Not certified, and refuted: L < 140 and U, a value of Phi at a point of the domain, is below 140.
        assert s.interval_min < bound and s.min_upper < bound
        pt = s.min_upper_point
        assert closed_form_phi(p, np.array([pt["p_N"], pt["p_P"], 0.0, pt["y"]]), s.sign) < bound
    # The certified sub-box is a strict symmetric trim [1 bar + t, 7 bar - t], 0 < t < 3 bar, that leaves the
    # refuting corners out ...
    sd = c.certified_subdomain
    t = sd["p_N"][0] - 1e5
    assert 0 < t < 3e5
    assert sd["p_N"] == sd["p_P"] == [1e5 + t, 7e5 - t]
    assert sd["v"] == [-1.0, 1.0] and sd["y"] == [-0.072, 0.072]
    # ... and the claim on it is true: the closed form is >= 140 at 2 10^5 points of the sub-box, both signs.
    rng = np.random.default_rng(9)
    n = 200_000
    X = np.vstack([rng.uniform(1e5 + t, 7e5 - t, n), rng.uniform(1e5 + t, 7e5 - t, n), np.zeros(n),
                   rng.uniform(-0.072, 0.072, n)])
    X[:2, :4] = [[1e5 + t, 1e5 + t, 7e5 - t, 7e5 - t], [7e5 - t, 1e5 + t, 1e5 + t, 7e5 - t]]  # its corners
    for sign in (1, -1):
        assert float(np.min(closed_form_phi(p, X, sign))) >= bound
    text = certificate.format_certificate(c)
    assert (f"Phi >= 140 proved (interval arithmetic, both signs, {c.boxes} leaf boxes) on p_N, p_P in "
            f"[{(1e5 + t) / BAR:.3f}, {(7e5 - t) / BAR:.3f}] bar, whole stroke") in text
    assert "no symmetric pressure sub-box certified" not in text
    assert "certified boxes: 100.0 %" not in text


def test_no_sub_box_when_the_bound_fails_at_the_centre(p: Params) -> None:
    # Just above Phi's value at p_N = p_P = 4 bar (about 1196, closed form) every symmetric sub-box holds a refuting
    # point, so none may be reported.
    centre = np.array([[4e5], [4e5], [0.0], [0.0]])
    assert max(closed_form_phi(p, centre, s)[0] for s in (1, -1)) < 1250.0
    q = replace(p, certificate=replace(p.certificate, phi_min=1250.0, boxes=2, grid=5))
    c = certificate.certify(q)
    assert c.certified_subdomain == {}
    assert "Phi >= 1250: no symmetric pressure sub-box certified" in certificate.format_certificate(c)


def test_format_certificate(cert: certificate.Certificate) -> None:
    text = certificate.format_certificate(cert)
    assert "relative degree r = 3" in text
    assert "L_g h          identically zero: True" in text
    for s in cert.signs:
        assert (f"min Phi in [L, U] = [{s.interval_min:.4f}, {s.min_upper:.4f}] (interval branch and bound, "
                f"U - L = {s.min_upper - s.interval_min:.2g} <= tol {s.min_tol:g}, {s.min_boxes} boxes processed)"
                ) in text
    assert f"Phi >= 50 proved (interval arithmetic, both signs, {cert.boxes} leaf boxes) on p_N, p_P in " \
           "[1.000, 7.000] bar, whole stroke" in text


# --- command line ------------------------------------------------------------------------------


def test_cli_verify_json() -> None:
    out = subprocess.run([sys.executable, "-m", "harness.design_cli", "verify", "--json"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1  # one JSON object
    data = json.loads(lines[0])
    assert data["relative_degree"] == 3
    assert data["lg_h_zero"] is True and data["lg_lfh_zero"] is True
    assert set(data["phi_min"]) == {"positive", "negative"}
    for sign in ("positive", "negative"):
        entry = data["phi_min"][sign]
        for key in ("grid_min", "grid_argmin", "interval_lower_bound", "interval_argmin_box", "vanishing_corner"):
            assert key in entry
        assert entry["interval_lower_bound"] <= entry["grid_min"]
        assert set(entry["grid_argmin"]) == {"p_N", "p_P", "y"}
        mb = entry["min_bracket"]
        assert mb["lower"] == entry["interval_lower_bound"] <= mb["upper"] <= entry["grid_min"]
        assert mb["converged"] is True and mb["gap"] == mb["upper"] - mb["lower"] <= mb["tol"]
        assert mb["boxes_processed"] > 0 and set(mb["upper_point"]) == {"p_N", "p_P", "y"}
        assert entry["proof_leaf_min"] >= data["phi_bound"]
    # Operating domain, spec section 2.
    assert data["domain"] == {"p_N": [1e5, 7e5], "p_P": [1e5, 7e5], "v": [-1.0, 1.0], "y": [-0.072, 0.072]}


def test_cli_verify_text() -> None:
    out = subprocess.run([sys.executable, "-m", "harness.design_cli", "verify"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "relative degree r = 3" in out.stdout
