"""Relative-degree certificate (design/certificate.py): symbolic zeros, interval proofs, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from design import certificate, derived
from design import params as params_mod
from design.lie import is_identically_zero
from design.params import Params
from design.valve import polyval

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


@pytest.fixture(scope="module")
def cert(p: Params) -> certificate.Certificate:
    return certificate.certify(p)


def closed_form_phi(p: Params, X: np.ndarray, su: float) -> np.ndarray:
    """Spec section 3: Phi = S k r T / M (psi(p_P, sign u)/V_P + psi(p_N, -sign u)/V_N)."""
    pl, fit = p.plant, p.fit
    V_P, V_N = pl.V0 + pl.S * X[3], pl.V0 - pl.S * X[3]
    psi_P = polyval(fit.psi_pos if su > 0 else fit.psi_neg, X[1])
    psi_N = polyval(fit.psi_neg if su > 0 else fit.psi_pos, X[0])
    return pl.S * pl.k * pl.r * pl.T / pl.M * (psi_P / V_P + psi_N / V_N)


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


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("seed", range(12))
def test_interval_bound_encloses_random_functions(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    x = ca.SX.sym("x", 3)
    xs = [x[0], x[1], x[2]]
    # Every variable appears (dense gradient) and boxes have positive width: the setting of certify(), where
    # the known defects below (sparse gradient, zero-width side) do not arise.
    # OP_INV (1/x, which CasADi's derivatives of a/b can produce) is not supported (see test_interval_eval_reciprocal):
    # draw until neither f nor its gradient uses it.
    for _ in range(50):
        e = random_expression(rng, xs, 5) - random_expression(rng, xs, 3) + 0.25 * (x[0] - x[1] + x[2])
        if not (uses_op(e, x, ca.OP_INV) or uses_op(ca.jacobian(e, x), x, ca.OP_INV)):
            break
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
    # The range of x2 over x2 in [0, 1] is [0, 1] (by hand); the module returns [0.5, 0.5].
    assert b_lo[0] <= 0.0 and b_hi[0] >= 1.0


def test_interval_bound_zero_width_side_unbounded_gradient() -> None:
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [x[0] * x[0] / x[1]])  # d/dx0 = 2 x0 / x1: unbounded while x1 spans 0
    lo = [np.array([1.0]), np.array([-1.0])]  # x0 fixed at 1 (zero width); f(centre) = f(1, 0.5) = 2 is finite
    hi = [np.array([1.0]), np.array([2.0])]
    b_lo, b_hi = certificate.interval_bound(f, lo, hi)
    # A valid (if useless) enclosure of 1/x1 over [-1, 2] is [-inf, inf]; NaN is no enclosure at all.
    assert not np.isnan(b_lo[0]) and not np.isnan(b_hi[0])


def test_interval_eval_reciprocal() -> None:
    x = ca.SX.sym("x")
    f = ca.Function("g", [x], [1 / (1 + x**2)])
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
    # Closed form of the range of a.x + 1 over a box; slack: the module's outward rounding (a few ulps, 1e-13 rel).
    np.testing.assert_allclose(b_lo, want_lo, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b_hi, want_hi, rtol=1e-12, atol=1e-12)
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
        # The proof succeeded over the whole domain for the configured bound.
        assert s.interval_min >= p.certificate.phi_min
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


def test_certificate_fails_for_a_bound_above_the_minimum(p: Params) -> None:
    # The true minimum of Phi is about 133 (m/s^3)/V at the corner (closed form); a bound of 140 cannot be proved.
    corner = np.array([[1e5], [7e5], [0.0], [0.0185]])
    assert closed_form_phi(p, corner, 1.0)[0] < 140.0
    q = replace(p, certificate=replace(p.certificate, phi_min=140.0, boxes=2, grid=5))
    c = certificate.certify(q)
    assert c.certified_fraction < 1.0
    assert any(s.interval_min < 140.0 for s in c.signs)
    assert "no symmetric pressure sub-box certified" in certificate.format_certificate(c) or c.certified_subdomain


def test_format_certificate(cert: certificate.Certificate) -> None:
    text = certificate.format_certificate(cert)
    assert "relative degree r = 3" in text
    assert "L_g h          identically zero: True" in text


# --- command line ------------------------------------------------------------------------------


def test_cli_verify_json() -> None:
    out = subprocess.run([sys.executable, "-m", "design", "verify", "--json"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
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
    # Operating domain, spec section 2.
    assert data["domain"] == {"p_N": [1e5, 7e5], "p_P": [1e5, 7e5], "v": [-1.0, 1.0], "y": [-0.072, 0.072]}


def test_cli_verify_text() -> None:
    out = subprocess.run([sys.executable, "-m", "design", "verify"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "relative degree r = 3" in out.stdout
