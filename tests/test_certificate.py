"""Relative-degree certificate (design/certificate.py): symbolic zeros, the Phi bound and its minimum, CLI.

Independent references: the spec's closed form of Phi (tests/closed_forms.py), exact rational
evaluation of the CasADi graphs with :class:`fractions.Fraction` (``exact_eval``, tests/closed_forms.py),
and scipy.optimize for the minimum of Phi. The interval arithmetic it rests on has its own tests:
tests/test_interval.py (design/interval.py) and tests/test_enclosure.py (design/enclosure.py).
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
from tests.closed_forms import closed_form_phi, exact_eval

ROOT = Path(__file__).resolve().parents[1]
BAR = 1e5


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


@pytest.fixture(scope="module")
def cert(p: Params) -> certificate.Certificate:
    return certificate.certify(p)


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
    lo, hi = certificate._initial_boxes(p.domain.p_min, p.domain.p_max, p.domain.v_max, p.domain.y_max, 4)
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
