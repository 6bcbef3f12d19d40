"""Phi, Psi, Lambda derived by the Lie engine against the closed forms of spec section 3.

The closed forms are written in tests/closed_forms.py, from model-and-control.md section 3, as the
independent reference. Note: the spec's Psi contains -y_ref'''; design.derived's Psi excludes it
(the control law subtracts y_ref'''), so the reference here omits that term too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from design import derived
from design import params as params_mod
from design.params import Params
from tests.closed_forms import closed_form_lambda, closed_form_phi, closed_form_psi_terms

N_POINTS = 2000


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


@pytest.fixture(scope="module")
def terms(p: Params) -> derived.ActuatorTerms:
    return derived.actuator_terms(p)


def random_states(p: Params, n: int, seed: int = 7) -> np.ndarray:
    """Random x = [p_N, p_P, v, y] in the operating domain: |y| < 72 mm, |v| < 1 m/s, 1..7 bar."""
    rng = np.random.default_rng(seed)
    return np.vstack([
        rng.uniform(1e5, 7e5, n),
        rng.uniform(1e5, 7e5, n),
        rng.uniform(-1.0, 1.0, n),
        rng.uniform(-0.072, 0.072, n),
    ])


@pytest.mark.parametrize("su", [1.0, -1.0])
def test_phi_closed_form(p: Params, terms: derived.ActuatorTerms, su: float) -> None:
    X = random_states(p, N_POINTS)
    got = np.asarray(terms.Phi.map(N_POINTS)(X, su)).ravel()
    # Spec section 3 closed form of Phi; sums of two positive terms, so plain relative tolerance.
    np.testing.assert_allclose(got, closed_form_phi(p, X, su), rtol=1e-12, atol=0)
    assert np.all(got > 0)  # spec section 3: Phi > 0 for both signs on the domain


def test_phi_sign_dependence(p: Params, terms: derived.ActuatorTerms) -> None:
    X = random_states(p, N_POINTS, seed=8)
    pos = np.asarray(terms.Phi.map(N_POINTS)(X, 1.0)).ravel()
    neg = np.asarray(terms.Phi.map(N_POINTS)(X, -1.0)).ravel()
    # psi(p,+) != psi(p,-) (valve-model.md), so Phi depends on sign u; mirror symmetry of eq. (1):
    # Phi(p_N, p_P, y, -) = Phi(p_P, p_N, -y, +).
    assert np.max(np.abs(pos - neg) / pos) > 0.1
    mirror = np.vstack([X[1], X[0], X[2], -X[3]])
    np.testing.assert_allclose(neg, np.asarray(terms.Phi.map(N_POINTS)(mirror, 1.0)).ravel(), rtol=1e-12)


def test_psi_closed_form(p: Params, terms: derived.ActuatorTerms) -> None:
    X = random_states(p, N_POINTS, seed=9)
    got = np.asarray(terms.Psi.map(N_POINTS)(X)).ravel()
    parts = closed_form_psi_terms(p, X)
    want = sum(parts)
    # Spec section 3 closed form of Psi (without -y_ref'''). Psi is a sum of terms of both signs, so
    # the rounding bound is relative to the size of the terms, not of their sum: 1e-12 of sum |term|.
    scale = np.sum(np.abs(parts), axis=0)
    np.testing.assert_array_less(np.abs(got - want), 1e-12 * scale)
    # ... and plain relative 1e-12 wherever the sum is not a cancellation.
    ok = np.abs(want) > 1e-3 * scale
    assert ok.mean() > 0.99
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=0)


def test_psi_independent_of_u_and_reference(terms: derived.ActuatorTerms) -> None:
    # Psi = L_f^3 h depends on x only; no sign-of-u symbol, no reference term.
    assert terms.Psi.n_in() == 1 and terms.Psi.nnz_in(0) == 4
    assert not ca.depends_on(terms.nf.Psi, terms.model.su)


def test_lambda_closed_form(p: Params, terms: derived.ActuatorTerms) -> None:
    rng = np.random.default_rng(10)
    F = rng.uniform(-3000, 3000, N_POINTS)
    dF = rng.uniform(-3000, 3000, N_POINTS)
    got = np.asarray(terms.Lambda.map(N_POINTS)(np.vstack([F, dF]))).ravel()
    M, b_v = p.plant.M, p.plant.b_v
    want = closed_form_lambda(p, F, dF)
    # Spec section 3: Lambda = b_v F / M^2 - F' / M (two terms of either sign: tolerance on their size).
    scale = np.abs(b_v * F / M**2) + np.abs(dF / M)
    np.testing.assert_array_less(np.abs(got - want), 1e-12 * scale)
    # Spec section 9: F = 500 sin(0.5 t) gives Lambda(0) = -F'(0)/M = -73.5 m/s^3.
    np.testing.assert_allclose(float(terms.Lambda([0.0, 250.0])), -250.0 / 3.4, rtol=1e-14)


def test_lambda_does_not_depend_on_state(terms: derived.ActuatorTerms) -> None:
    # d = [0, 0, -1/M, 0] is constant and enters only dv/dt, so Lambda has no x (spec section 3).
    assert not ca.depends_on(terms.nf.Lambda, terms.model.x)
    # ... nor on F'' (only r - 1 = 2 derivatives of F can appear in y''').
    assert not ca.depends_on(terms.nf.Lambda, terms.nf.w[2])


def test_lie_derivative_identities(p: Params, terms: derived.ActuatorTerms) -> None:
    # Spec section 3: L_d L_f h = -1/M (the force enters sigma_ddot itself) and L_g h = L_g L_f h = 0.
    nf, m = terms.nf, terms.model
    assert nf.r == 3
    ldlfh = ca.mtimes(ca.jacobian(nf.lf[1], m.x), m.d)
    np.testing.assert_allclose(float(ca.evalf(ldlfh)), -1.0 / p.plant.M, rtol=1e-15)
    X = random_states(p, 200, seed=11)
    # L_f h = v and L_f^2 h = (S (p_P - p_N) - b_v v)/M, eq. (1).
    lf1 = np.asarray(ca.Function("lf1", [m.x], [nf.lf[1]]).map(200)(X)).ravel()
    lf2 = np.asarray(ca.Function("lf2", [m.x], [nf.lf[2]]).map(200)(X)).ravel()
    np.testing.assert_allclose(lf1, X[2], rtol=0)
    np.testing.assert_allclose(lf2, (p.plant.S * (X[1] - X[0]) - p.plant.b_v * X[2]) / p.plant.M, rtol=1e-12,
                               atol=1e-9)


def test_terms_track_the_parameters(p: Params) -> None:
    # Changing M changes Phi by the factor 1/M (spec section 3 closed form): the terms are not hard-coded.
    from dataclasses import replace

    heavy = replace(p, plant=replace(p.plant, M=2 * p.plant.M))
    X = random_states(p, 100, seed=12)
    a = np.asarray(derived.actuator_terms(p).Phi.map(100)(X, 1.0)).ravel()
    b = np.asarray(derived.actuator_terms(heavy).Phi.map(100)(X, 1.0)).ravel()
    np.testing.assert_allclose(b, a / 2, rtol=1e-13)
