"""One step of the discrete controllers (design/control_law.py), spec sections 4-7 and 8 (reference [18]).

States are built by field name (control_law.STATE_NAMES), so the tests do not depend on the layout.

Profiles: the tests of the law's mechanics (closed forms of eq. (3), the observer fed with the
measured acceleration, sign resolution, saturation, the Phi floor, delta propagation, the t_F clamp,
the [18] step, the Q = I closed forms of M and A_c) are written around a measured v and a and the
paper's eq. (3) decomposition, so they build their controller from ``params.load(profile="accelerometer")``
(v, a measured, decomposition "model", Q = I). The shipped default (``params.load()``: the ESO on y and
the pressures, decomposition "acceleration", Q = diag(1e6, 1e4, 100)) has its own tests in
tests/test_control_law_eso.py, which exercise the estimator path.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla

from design import control_law as cl
from design import nominal, plan
from design import params as params_mod
from design.params import Params
from tests.closed_forms import phi_cf, psi_cf
from tests.conftest import DELTA, DIAG, IDX, MEAS, REF, make_state, status_of, step

SQ2 = math.sqrt(2.0)
K_FB = np.array([1.0, 1 + SQ2, 1 + SQ2])  # B^T M for Q = I, closed form (spec section 5)
M_CLOSED = np.array([[1 + SQ2, 1 + SQ2, 1.0], [1 + SQ2, 2 + 2 * SQ2, 1 + SQ2], [1.0, 1 + SQ2, 1 + SQ2]])
AC_CLOSED = np.eye(3, k=1) - np.outer([0, 0, 1], K_FB)


@pytest.fixture(scope="module")
def p() -> Params:
    """The law's mechanics: v and a measured, eq. (3), Q = I (see the module docstring)."""
    return params_mod.load(profile="accelerometer")


@pytest.fixture(scope="module")
def ctl(p: Params) -> dict[str, cl.Controller]:
    return {kind: cl.build(p, kind) for kind in ("proposed", "ism")}


# Independent references: phi_cf, psi_cf are the spec section 3 closed forms (tests/closed_forms.py).
# MEAS (p_N, p_P, v, y, a: asymmetric pressures, Phi(+) != Phi(-)) and REF (y_ref and its first three
# derivatives) are in tests/conftest.py.
XS = np.array([MEAS[3] - REF[0], MEAS[2] - REF[1], MEAS[4] - REF[2]])  # spec section 4: x_s


def proposed_state(p: Params, target: float, t: float = 0.5, delta: np.ndarray | None = None) -> np.ndarray:
    """State for which the implicit correction sees w = 0 (e = 0, z = v1) and u_tilde - Psi = target.

    The observer prior equals the observed signal (the measured acceleration a), the previous
    estimate equals the current one (no extrapolation term), and the reference moved as predicted.
    """
    delta = np.array([0.1, 0.2, 0.3]) if delta is None else delta
    psi = psi_cf(p, MEAS[:4], REF[3])
    Ts = p.controller.Ts
    k, n_f = round(t / Ts), round(p.controller.t_F / Ts)  # the state counts samples
    active = k < n_f  # samples k < N = t_F / Ts (ZOH reading)
    u_n = -K_FB @ XS + (delta[2] if active else 0.0)
    v1 = u_n - psi - target  # u_tilde = u_n - z = u_n - v1
    return make_state(k=k, delta_1=delta[0], delta_2=delta[1], delta_3=delta[2], s_mem=MEAS[4], v1=v1,
                      N_F=n_f, z_prev=v1, y_ref_prev=REF[0] - Ts * REF[1])


# --- proposed controller ---------------------------------------------------------------------


@pytest.mark.parametrize("target", [2000.0, -1500.0, 50.0, -50.0])
def test_input_transformation(p: Params, ctl: dict[str, cl.Controller], target: float) -> None:
    state = proposed_state(p, target)
    u, nxt, d = step(ctl["proposed"], state)
    su = 1.0 if target >= 0 else -1.0
    phi, psi = phi_cf(p, MEAS[:4], su), psi_cf(p, MEAS[:4], REF[3])
    # Spec section 3 closed forms of Phi (with sign u) and Psi (with -y_ref''').
    np.testing.assert_allclose(d[DIAG["Phi"]], phi, rtol=1e-12)
    np.testing.assert_allclose(d[DIAG["Psi"]], psi, rtol=1e-12, atol=1e-9)
    # Spec section 4, eq. (4): u = (u_tilde - Psi) / Phi, unsaturated here.
    np.testing.assert_allclose(d[DIAG["u_tilde"]] - d[DIAG["Psi"]], target, rtol=1e-9)
    np.testing.assert_allclose(u, target / phi, rtol=1e-9)
    np.testing.assert_allclose(u, (d[DIAG["u_tilde"]] - d[DIAG["Psi"]]) / d[DIAG["Phi"]], rtol=1e-13)
    assert abs(u) < p.domain.u_max
    assert status_of(d) & cl.STATUS_SATURATED == 0
    assert status_of(d) & ~cl.STATUS_NOMINAL_OFF == 0  # clean inputs: no other bit
    assert d[DIAG["u_raw"]] == u
    # x_s and the pieces of u_tilde (spec sections 4-6): u_n = -B^T M x_s + B^T delta, u_d = -z, z = v1 when e = 0.
    np.testing.assert_allclose(d[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]], XS, rtol=1e-14)
    assert d[DIAG["e"]] == 0.0
    np.testing.assert_allclose(d[DIAG["z"]], state[IDX["v1"]], rtol=1e-14)
    np.testing.assert_allclose(d[DIAG["u_n"]], -K_FB @ XS + state[IDX["delta_3"]], rtol=1e-12)
    np.testing.assert_allclose(d[DIAG["u_d"]], -state[IDX["v1"]], rtol=1e-14)
    assert nxt[IDX["u_prev"]] == u


def test_sign_resolution(p: Params, ctl: dict[str, cl.Controller]) -> None:
    phi_pos, phi_neg = phi_cf(p, MEAS[:4], 1.0), phi_cf(p, MEAS[:4], -1.0)
    assert abs(phi_pos - phi_neg) > 0.05 * phi_pos  # the test point distinguishes the signs
    for target, want, other in ((800.0, phi_pos, phi_neg), (-800.0, phi_neg, phi_pos)):
        u, _, d = step(ctl["proposed"], proposed_state(p, target))
        # Spec section 3: sign u = sign(u_tilde - Psi), and Phi is evaluated with that sign.
        np.testing.assert_allclose(d[DIAG["Phi"]], want, rtol=1e-12)
        assert abs(d[DIAG["Phi"]] - other) > 0.01 * other
        assert np.sign(u) == np.sign(target)


@pytest.mark.parametrize("target", [1e6, -1e6])
def test_saturation(p: Params, ctl: dict[str, cl.Controller], target: float) -> None:
    state = proposed_state(p, target)
    u, nxt, d = step(ctl["proposed"], state)
    phi, psi = d[DIAG["Phi"]], d[DIAG["Psi"]]
    # Spec section 2: |u| <= 10 V; the status says it clipped.
    assert u == math.copysign(p.domain.u_max, target)
    assert status_of(d) & cl.STATUS_SATURATED
    np.testing.assert_allclose(d[DIAG["u_raw"]], target / phi_cf(p, MEAS[:4], np.sign(target)), rtol=1e-9)
    # Spec section 6: the observer is fed the virtual control actually applied, Phi u_sat + Psi (anti-windup).
    # It observes the measured acceleration a, whose derivative is sigma''' + y_ref''' = u_tilde + Lambda + y_ref''':
    # prior+ = a_hat + Ts (u_tilde_applied + y_ref''' + v1+), with a_hat = a and v1+ = v1 here (w = 0).
    Ts = p.controller.Ts
    np.testing.assert_allclose(nxt[IDX["s_mem"]], MEAS[4] + Ts * (phi * u + psi + REF[3] + state[IDX["v1"]]),
                               rtol=1e-12)
    assert nxt[IDX["u_prev"]] == u


def test_phi_floor(p: Params) -> None:
    floor = 1e5  # above any Phi on the domain
    q = replace(p, controller=replace(p.controller, phi_floor=floor))
    c = cl.build(q, "proposed")
    u, _, d = step(c, proposed_state(q, 3e5))
    assert status_of(d) & cl.STATUS_PHI_FLOOR
    # Eq. (4) with the divisor floored at controller.phi_floor.
    np.testing.assert_allclose(d[DIAG["u_raw"]], 3e5 / floor, rtol=1e-9)
    np.testing.assert_allclose(u, 3.0, rtol=1e-9)


def test_delta_propagation_and_nominal_off(p: Params, ctl: dict[str, cl.Controller]) -> None:
    Ts, t_F = p.controller.Ts, p.controller.t_F
    delta = np.array([0.9, 0.8, 0.3])
    E = sla.expm(-AC_CLOSED.T * Ts)  # spec section 7, closed-form A_c
    # Before t_F: delta advances exactly, the delta term is on. The sample at t_F is held over
    # [t_F, t_F + Ts], i.e. after t_F, so eq. (14)'s "t > t_F" branch applies to it (ZOH reading).
    for t in (0.0, 1.0, t_F - Ts):
        state = proposed_state(p, 100.0, t=t, delta=delta)
        _, nxt, d = step(ctl["proposed"], state)
        np.testing.assert_allclose(nxt[DELTA], E @ delta, rtol=1e-12)
        assert nxt[IDX["k"]] == round(t / Ts) + 1  # one more sample, exactly
        assert status_of(d) & cl.STATUS_NOMINAL_OFF == 0
        np.testing.assert_allclose(d[DIAG["u_n"]], -K_FB @ XS + delta[2], rtol=1e-12)  # eq. (14), t <= t_F
    # After t_F: the delta term is off and delta is frozen (spec section 6: delta is unstable).
    for t in (t_F, t_F + Ts, t_F + 1.0, 50.0):
        state = proposed_state(p, 100.0, t=t, delta=delta)
        _, nxt, d = step(ctl["proposed"], state)
        assert status_of(d) & cl.STATUS_NOMINAL_OFF
        np.testing.assert_array_equal(nxt[DELTA], delta)
        np.testing.assert_allclose(d[DIAG["u_n"]], -K_FB @ XS, rtol=1e-12)  # eq. (14), t > t_F
        np.testing.assert_allclose(d[DIAG["u_tilde"]] - d[DIAG["Psi"]], 100.0, rtol=1e-9)


def test_explicit_observer_step(p: Params) -> None:
    q = replace(p, controller=replace(p.controller, observer="explicit"))
    c = cl.build(q, "proposed")
    state = proposed_state(q, 0.0)
    state[IDX["s_mem"]] -= 0.04  # prior 0.04 m/s^2 below the measurement
    _, nxt, d = step(c, state)
    k1, k2, Ts = q.controller.k1, q.controller.k2, q.controller.Ts
    # Forward Euler of eq. (11): e = s - s_prior, z = k1 sqrt|e| sign e + v1; v1+ = v1 + Ts k2 sign e.
    np.testing.assert_allclose(d[DIAG["e"]], 0.04, rtol=1e-9)
    np.testing.assert_allclose(d[DIAG["z"]], k1 * math.sqrt(0.04) + state[IDX["v1"]], rtol=1e-9)
    np.testing.assert_allclose(nxt[IDX["v1"]], state[IDX["v1"]] + Ts * k2, rtol=1e-12)


def test_paper_u_d_without_extrapolation(p: Params) -> None:
    # Spec section 6, eq. (15): u_d = -(G B)^-1 z = -z, whatever the previous estimate was.
    q = replace(p, controller=replace(p.controller, z_extrapolation=0.0))
    c = cl.build(q, "proposed")
    state = proposed_state(q, 500.0)
    state[IDX["z_prev"]] += 123.0
    _, _, d = step(c, state)
    np.testing.assert_allclose(d[DIAG["u_d"]], -d[DIAG["z"]], rtol=1e-14)


# --- reference [18]: integral sliding mode ------------------------------------------------------------


def test_ism_step(p: Params, ctl: dict[str, cl.Controller]) -> None:
    Ts, K = p.controller.Ts, p.controller.K_ism
    delta = np.array([0.1, 0.2, 0.3])
    u_n = -K_FB @ XS + delta[2]
    psi = psi_cf(p, MEAS[:4], REF[3])
    integral = 0.7
    for offset, u_d in ((0.0, 0.0), (0.01, -K), (-0.01, K)):
        # s_ism = sigma'' - sigma''(0) - int u_n (spec section 8); sigma''(0) chosen so that s_ism = offset.
        state = make_state(k=round(0.5 / Ts), delta_1=delta[0], delta_2=delta[1], delta_3=delta[2],
                           s_mem=XS[2] - integral - offset, v1=integral, N_F=round(p.controller.t_F / Ts),
                           y_ref_prev=REF[0] - Ts * REF[1])
        u, nxt, d = step(ctl["ism"], state)
        np.testing.assert_allclose(d[DIAG["e"]], offset, atol=1e-12)
        # u_d = -K sign(s_ism), sign(0) = 0.
        np.testing.assert_allclose(d[DIAG["u_d"]], u_d, rtol=1e-14, atol=0)
        np.testing.assert_allclose(d[DIAG["u_tilde"]], u_n + u_d, rtol=1e-12)
        v = u_n + u_d - psi
        phi = phi_cf(p, MEAS[:4], 1.0 if v >= 0 else -1.0)
        expect = float(np.clip(v / phi, -10, 10))
        # Eq. (4) and the |u| <= 10 V saturation, with the closed-form Phi, Psi (spec section 3).
        np.testing.assert_allclose(u, expect, rtol=1e-9)
        assert bool(status_of(d) & cl.STATUS_SATURATED) == (abs(v / phi) > 10)
        # sigma''(0) is kept, the integral of u_n advances by forward Euler.
        assert nxt[IDX["s_mem"]] == state[IDX["s_mem"]]
        np.testing.assert_allclose(nxt[IDX["v1"]], integral + Ts * u_n, rtol=1e-12)


# --- init ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["proposed", "ism"])
@pytest.mark.parametrize("meas,ref,table", [
    # y_ref = 0.04 sin t: x_s(0) = [0, -0.04, 0] (spec section 5 table).
    (np.array([5.3e5, 5.3e5, 0.0, 0.0, 0.0]), np.array([0.0, 0.04, 0.0, -0.04]), [0.9079, 0.8989, 0.2791]),
    # y_ref = 0.04 constant, y(0) = 0: x_s(0) = [-0.04, 0, 0].
    (np.array([5.3e5, 5.3e5, 0.0, 0.0, 0.0]), np.array([0.04, 0.0, 0.0, 0.0]), [0.9485, 0.9079, 0.2709]),
])
def test_init_delta0(ctl: dict[str, cl.Controller], kind: str, meas: np.ndarray, ref: np.ndarray,
                     table: list[float]) -> None:
    state, status = ctl[kind].init(2.0, meas, ref)
    state = np.asarray(state).ravel()
    xs0 = np.array([meas[3] - ref[0], meas[2] - ref[1], meas[4] - ref[2]])
    # Same delta(0) as design.nominal's sampled-loop design (scipy expm/logm + solve).
    Ts = 1e-3
    np.testing.assert_allclose(state[DELTA], plan.delta0_sampled(ctl[kind].chain, 2.0, xs0, Ts), rtol=1e-11)
    # The continuous design is the paper's table (spec section 5); the sampled one differs by O(Ts).
    np.testing.assert_allclose(nominal.delta0(ctl[kind].chain, 2.0, xs0), table, atol=5e-5)
    np.testing.assert_allclose(state[DELTA], table, atol=2e-3)
    # Spec section 7: t = 0, s_hat(0) = s(0) (e(0) = 0), v1(0) = 0; reference [18] keeps sigma''(0).
    assert state[IDX["k"]] == 0.0 and state[IDX["v1"]] == 0.0 and state[IDX["N_F"]] == 2000.0
    assert state[IDX["s_mem"]] == (meas[4] if kind == "proposed" else xs0[2])
    assert int(status) == 0


@pytest.mark.parametrize("t_F_in,t_F_used,clamped", [
    (0.01, 0.05, True), (0.0, 0.05, True), (-3.0, 0.05, True), (50.0, 10.0, True),
    (0.05, 0.05, False), (10.0, 10.0, False), (3.0, 3.0, False),
])
def test_init_clamps_t_f(p: Params, ctl: dict[str, cl.Controller], t_F_in: float, t_F_used: float,
                         clamped: bool) -> None:
    meas = np.array([5.3e5, 5.3e5, 0.0, 0.0, 0.0])
    ref = np.array([0.04, 0.0, 0.0, 0.0])
    assert (p.controller.t_F_min, p.controller.t_F_max) == (0.05, 10.0)
    state, status = ctl["proposed"].init(t_F_in, meas, ref)
    state = np.asarray(state).ravel()
    assert state[IDX["N_F"]] == round(t_F_used / p.controller.Ts)
    assert bool(int(status) & cl.STATUS_TF_CLAMP) == clamped
    # delta(0) is that of the clamped t_F (design.nominal reference).
    np.testing.assert_allclose(state[DELTA], plan.delta0_sampled(ctl["proposed"].chain, t_F_used,
                                                                     [-0.04, 0.0, 0.0], 1e-3), rtol=1e-10)


def test_init_nonfinite_t_f(p: Params, ctl: dict[str, cl.Controller]) -> None:
    meas = np.array([5.3e5, 5.3e5, 0.0, 0.0, 0.0])
    ref = np.array([0.04, 0.0, 0.0, 0.0])
    for bad in (math.nan, math.inf):
        state, status = ctl["proposed"].init(bad, meas, ref)
        state = np.asarray(state).ravel()
        assert np.all(np.isfinite(state))
        assert int(status) & cl.STATUS_TF_CLAMP
        assert state[IDX["N_F"]] == round(p.controller.t_F / p.controller.Ts)  # NaN/Inf -> the nominal t_F


def test_build_rejects_unknown_kind(p: Params) -> None:
    with pytest.raises(ValueError, match="kind"):
        cl.build(p, "pid")


def test_chain_and_transition(ctl: dict[str, cl.Controller], p: Params) -> None:
    # Spec section 5 closed-form M; spec section 7 exact delta update.
    np.testing.assert_allclose(ctl["proposed"].chain.M, M_CLOSED, rtol=1e-12)
    np.testing.assert_allclose(ctl["proposed"].E_delta, sla.expm(-AC_CLOSED.T * p.controller.Ts), rtol=1e-12,
                               atol=1e-15)
