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
from tests.closed_forms import (
    closed_form_accel,
    closed_form_lambda,
    closed_form_lambda_accel,
    closed_form_phi,
    closed_form_psi_accel,
    closed_form_psi_accel_terms,
    closed_form_psi_terms,
)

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
    got = np.asarray(terms.Lambda.map(N_POINTS)(np.vstack([F, dF]), np.zeros((4, N_POINTS)))).ravel()
    M, b_v = p.plant.M, p.plant.b_v
    want = closed_form_lambda(p, F, dF)
    # Spec section 3: Lambda = b_v F / M^2 - F' / M (two terms of either sign: tolerance on their size).
    scale = np.abs(b_v * F / M**2) + np.abs(dF / M)
    np.testing.assert_array_less(np.abs(got - want), 1e-12 * scale)
    # Spec section 9: F = 500 sin(0.5 t) gives Lambda(0) = -F'(0)/M = -73.5 m/s^3.
    np.testing.assert_allclose(float(terms.Lambda([0.0, 250.0], [3e5, 3e5, 0.0, 0.0])), -250.0 / 3.4, rtol=1e-14)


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


# --- the "acceleration" decomposition ------------------------------------------
#
# Reference: tests/closed_forms.py, closed_form_psi_accel / closed_form_lambda_accel, derived there
# from spec section 2, eq. (1) and section 3, eq. (3) with the signal a in place of the model of dv/dt.


@pytest.fixture(scope="module")
def accel(p: Params) -> derived.ActuatorTerms:
    return derived.actuator_terms(p, "acceleration")


def random_accelerations(n: int, seed: int) -> np.ndarray:
    """Random acceleration signals a in the operating domain, |a| < 50 m/s^2."""
    return np.random.default_rng(seed).uniform(-50.0, 50.0, n)


def test_decomposition_metadata(terms: derived.ActuatorTerms, accel: derived.ActuatorTerms) -> None:
    assert terms.decomposition == "model" and terms.signals == ()
    assert terms.nf.signals.numel() == 0 and terms.nf.available == ()
    assert accel.decomposition == "acceleration" and accel.signals == ("a",)
    # The signal stands for dv/dt, state index 2 of x = [p_N, p_P, v, y].
    assert accel.nf.available == (2,)
    assert accel.a.is_symbolic() and accel.a.name() == "a"
    assert accel.Psi.n_in() == 2 and accel.Psi.name_in() == ["x", "a"] and accel.Psi.nnz_in(0) == 4
    assert accel.Lambda.name_in() == terms.Lambda.name_in() == ["F", "x"]
    with pytest.raises(ValueError, match=r"allowed values are \[\]"):
        terms.signal("a")  # the model decomposition has no signal


def test_psi_accel_closed_form(p: Params, accel: derived.ActuatorTerms) -> None:
    X = random_states(p, N_POINTS, seed=21)
    a = random_accelerations(N_POINTS, seed=22)
    got = np.asarray(accel.Psi.map(N_POINTS)(X, a)).ravel()
    want = closed_form_psi_accel(p, X, a)
    parts = closed_form_psi_accel_terms(p, X, a)
    # closed_form_psi_accel (tests/closed_forms.py): terms of both signs, rounding bound 1e-12 of sum |term|.
    scale = np.sum(np.abs(parts), axis=0)
    np.testing.assert_array_less(np.abs(got - want), 1e-12 * scale)
    ok = np.abs(want) > 1e-3 * scale
    assert ok.mean() > 0.99
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=0)


def test_psi_accel_is_linear_in_a(p: Params, accel: derived.ActuatorTerms) -> None:
    # d Psi_a / d a = -b_v / M (closed_form_psi_accel): a constant, a enters linearly.
    dPsi = ca.jacobian(accel.nf.Psi, accel.a)
    assert not ca.depends_on(dPsi, ca.vertcat(accel.model.x, accel.a))
    np.testing.assert_allclose(float(ca.evalf(dPsi)), -p.plant.b_v / p.plant.M, rtol=1e-15)


def test_lambda_accel_closed_form(p: Params, accel: derived.ActuatorTerms) -> None:
    rng = np.random.default_rng(23)
    F = rng.uniform(-3000, 3000, N_POINTS)
    dF = rng.uniform(-3000, 3000, N_POINTS)
    got = np.asarray(accel.Lambda.map(N_POINTS)(np.vstack([F, dF]), np.zeros((4, N_POINTS)))).ravel()
    # closed_form_lambda_accel: Lambda_a = -F'/M, a single term, so a plain relative tolerance.
    np.testing.assert_allclose(got, closed_form_lambda_accel(p, dF), rtol=1e-14, atol=0)
    # Spec section 9: F = 500 sin(0.5 t) has F'(0) = 250 N/s: Lambda_a = -250/3.4 m/s^3, whatever F is.
    np.testing.assert_allclose(float(accel.Lambda([123.0, 250.0], [3e5, 3e5, 0.1, 0.0])), -250.0 / 3.4, rtol=1e-14)


def test_accel_decomposition_matches_eq3(p: Params, terms: derived.ActuatorTerms,
                                         accel: derived.ActuatorTerms) -> None:
    # Psi_a(x, a_true) + Lambda_a(F') = Psi(x) + Lambda(F, F') of eq. (3), with a_true the acceleration
    # of eq. (1): both decompositions split the same y''' (tests/closed_forms.py, derivation of Psi_a).
    X = random_states(p, N_POINTS, seed=24)
    rng = np.random.default_rng(25)
    F = rng.uniform(-3000, 3000, N_POINTS)
    dF = rng.uniform(-3000, 3000, N_POINTS)
    a_true = closed_form_accel(p, X, F)
    W = np.vstack([F, dF])
    lhs = np.asarray(accel.Psi.map(N_POINTS)(X, a_true)).ravel() + np.asarray(accel.Lambda.map(N_POINTS)(W, X)).ravel()
    rhs = np.asarray(terms.Psi.map(N_POINTS)(X)).ravel() + np.asarray(terms.Lambda.map(N_POINTS)(W, X)).ravel()
    # Rounding bound relative to the size of every term on both sides.
    M, b_v = p.plant.M, p.plant.b_v
    scale = (np.sum(np.abs(closed_form_psi_terms(p, X)), axis=0)
             + np.sum(np.abs(closed_form_psi_accel_terms(p, X, a_true)), axis=0)
             + np.abs(b_v * F / M**2) + 2 * np.abs(dF / M))
    np.testing.assert_array_less(np.abs(lhs - rhs), 1e-12 * scale)
    # (An exact zero_test of the difference does not apply: the two graphs round the float constants
    # b_v/M^2 and (b_v/M)(1/M) differently, so they differ as exact rationals by ~1 ulp.)


def test_phi_identical_between_decompositions(p: Params, terms: derived.ActuatorTerms,
                                             accel: derived.ActuatorTerms) -> None:
    # g_v = 0 (eq. (1)): the signal a does not contain u, so Phi = L_g L_f^2 h is unchanged.
    X = random_states(p, N_POINTS, seed=26)
    for su in (1.0, -1.0):
        np.testing.assert_array_equal(np.asarray(accel.Phi.map(N_POINTS)(X, su)),
                                      np.asarray(terms.Phi.map(N_POINTS)(X, su)))
    assert accel.Phi.serialize() == terms.Phi.serialize()


def test_accel_dependencies(accel: derived.ActuatorTerms) -> None:
    # Psi_a has no F (it is inside a); Lambda_a has no x, no a and no F (only F'); neither has F''.
    nf, m = accel.nf, accel.model
    assert not ca.depends_on(nf.Psi, nf.w)
    assert ca.depends_on(nf.Psi, accel.a)
    assert not ca.depends_on(nf.Psi, m.su)
    assert not ca.depends_on(nf.Lambda, m.x)
    assert not ca.depends_on(nf.Lambda, accel.a)
    assert not ca.depends_on(nf.Lambda, nf.w[0])
    assert ca.depends_on(nf.Lambda, nf.w[1])
    assert not ca.depends_on(nf.Lambda, nf.w[2])


def test_unknown_decomposition_raises(p: Params) -> None:
    with pytest.raises(ValueError, match=r"decomposition = 'jerk': allowed values are \['acceleration', 'model'\]"):
        derived.actuator_terms(p, "jerk")


def test_default_decomposition_is_model(p: Params, terms: derived.ActuatorTerms) -> None:
    # actuator_terms(p) and actuator_terms(p, "model") build the same CasADi graphs (generated C unchanged).
    explicit = derived.actuator_terms(p, "model")
    for name in ("Phi", "Psi", "Lambda"):
        assert getattr(explicit, name).serialize() == getattr(terms, name).serialize()
