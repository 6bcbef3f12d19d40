"""One step of the discrete controllers (design/control_law.py), spec sections 4-7 and 8 (reference [18]).

States are built by field name (control_law.STATE_NAMES), so the tests do not depend on the layout.

Profiles (issue 11): the tests of the law's mechanics (closed forms of eq. (3), the observer fed with the
measured acceleration, sign resolution, saturation, the Phi floor, delta propagation, the t_F clamp,
the [18] step, the Q = I closed forms of M and A_c) are written around a measured v and a and the
paper's eq. (3) decomposition, so they build their controller from ``params.load(profile="accelerometer")``
(v, a measured, decomposition "model", Q = I). The shipped default (``params.load()``: the ESO on y and
the pressures, decomposition "acceleration", Q = diag(1e6, 1e4, 100)) has its own tests at the end
(fixtures ``pb``, ``ctl_b``), which exercise the estimator path.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla

from design import control_law as cl
from design import estimator, nominal
from design import params as params_mod
from design.params import Params
from tests.closed_forms import closed_form_psi_accel, phi_cf, psi_cf

SQ2 = math.sqrt(2.0)
K_FB = np.array([1.0, 1 + SQ2, 1 + SQ2])  # B^T M for Q = I, closed form (spec section 5)
M_CLOSED = np.array([[1 + SQ2, 1 + SQ2, 1.0], [1 + SQ2, 2 + 2 * SQ2, 1 + SQ2], [1.0, 1 + SQ2, 1 + SQ2]])
AC_CLOSED = np.eye(3, k=1) - np.outer([0, 0, 1], K_FB)

DIAG = {name: i for i, name in enumerate(cl.DIAG_NAMES)}
IDX = {name: i for i, name in enumerate(cl.STATE_NAMES)}
DELTA = slice(IDX["delta_1"], IDX["delta_3"] + 1)


@pytest.fixture(scope="module")
def p() -> Params:
    """The law's mechanics: v and a measured, eq. (3), Q = I (see the module docstring)."""
    return params_mod.load(profile="accelerometer")


@pytest.fixture(scope="module")
def ctl(p: Params) -> dict[str, cl.Controller]:
    return {kind: cl.build(p, kind) for kind in ("proposed", "ism")}


# Independent references: phi_cf, psi_cf are the spec section 3 closed forms (tests/closed_forms.py).
MEAS = np.array([2.0e5, 6.0e5, 0.1, 0.01, 0.5])  # p_N, p_P, v, y, a: asymmetric pressures, Phi(+) != Phi(-)
REF = np.array([0.005, 0.05, 0.2, 0.3])          # y_ref and its first three derivatives
XS = np.array([MEAS[3] - REF[0], MEAS[2] - REF[1], MEAS[4] - REF[2]])  # spec section 4: x_s


def make_state(**values: float) -> np.ndarray:
    """A controller state vector built by field name; unnamed fields are 0."""
    unknown = set(values) - set(cl.STATE_NAMES)
    assert not unknown, unknown
    return np.array([float(values.get(name, 0.0)) for name in cl.STATE_NAMES])


def proposed_state(p: Params, target: float, t: float = 0.5, delta: np.ndarray | None = None) -> np.ndarray:
    """State for which the implicit correction sees w = 0 (e = 0, z = v1) and u_tilde - Psi = target.

    The observer prior equals the observed signal (the measured acceleration a), the previous
    estimate equals the current one (no extrapolation term), and the reference moved as predicted.
    """
    delta = np.array([0.1, 0.2, 0.3]) if delta is None else delta
    psi = psi_cf(p, MEAS[:4], REF[3])
    Ts = p.controller.Ts
    k, n_f = round(t / Ts), round(p.controller.t_F / Ts)  # the state counts samples (issue 12)
    active = k < n_f  # samples k < N = t_F / Ts (ZOH reading)
    u_n = -K_FB @ XS + (delta[2] if active else 0.0)
    v1 = u_n - psi - target  # u_tilde = u_n - z = u_n - v1
    return make_state(k=k, delta_1=delta[0], delta_2=delta[1], delta_3=delta[2], s_mem=MEAS[4], v1=v1,
                      N_F=n_f, z_prev=v1, y_ref_prev=REF[0] - Ts * REF[1])


def step(c: cl.Controller, state: np.ndarray, meas: np.ndarray = MEAS, ref: np.ndarray = REF
         ) -> tuple[float, np.ndarray, np.ndarray]:
    u, nxt, diag = c.step(state, meas, ref)
    return float(u), np.asarray(nxt).ravel(), np.asarray(diag).ravel()


def status_of(d: np.ndarray) -> int:
    return int(d[DIAG["status"]])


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
    np.testing.assert_allclose(state[DELTA], nominal.delta0_sampled(ctl[kind].chain, 2.0, xs0, Ts), rtol=1e-11)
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
    np.testing.assert_allclose(state[DELTA], nominal.delta0_sampled(ctl["proposed"].chain, t_F_used,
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


# --- the shipped default: the ESO inside the step (issue 11) ------------------------------------------
#
# Independent references: the chain [y, v, a, w, dw] of design/estimator.py discretised by hand
# (a chain of integrators: Ad = sum_k (Ts N)^k / k!, Bd = [Ts^3/6, Ts^2/2, Ts, 0, 0]), Psi_a of the
# acceleration decomposition (tests/closed_forms.py) and Phi of eq. (3).

P_NP_B = (2.0e5, 6.0e5)  # p_N, p_P [Pa]: as MEAS, Phi(+) != Phi(-)
Y_B, V_B, A_B = 0.01, 0.1, 0.5  # the true y [m], v [m/s], a [m/s^2] of the default-config tests
W_B, DW_B = 3.0, -20.0  # the estimator's disturbance prior w [m/s^3] and its rate [m/s^4]
EST = slice(IDX["y_hat"], IDX["dw_hat"] + 1)


def chain_closed_form(Ts: float) -> tuple[np.ndarray, np.ndarray]:
    n = estimator.N_STATE
    Ad = np.array([[Ts ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(n)] for i in range(n)])
    return Ad, np.array([Ts**3 / 6, Ts**2 / 2, Ts, 0.0, 0.0])


@pytest.fixture(scope="module")
def pb() -> Params:
    """The shipped default configuration (design/actuator.toml without a profile)."""
    q = params_mod.load()
    assert q.estimator.kind == "eso" and q.controller.decomposition == "acceleration"
    return q


@pytest.fixture(scope="module")
def ctl_b(pb: Params) -> dict[str, cl.Controller]:
    return {kind: cl.build(pb, kind) for kind in ("proposed", "ism")}


def bench_meas(v: float = np.nan, a: float = np.nan, y: float = Y_B) -> np.ndarray:
    """What the bench gives the step: p_N, p_P, y; v and a are not measured (NaN, as harness.simulate's bench)."""
    return np.array([*P_NP_B, v, y, a])


def eso_state(pb: Params, y_hat: float = Y_B, v1: float = 0.0) -> np.ndarray:
    """Plan running (k < N_F), observer on the sliding set (s_mem = a), estimator prior [y_hat, v, a, w, dw]."""
    Ts = pb.controller.Ts
    return make_state(k=500, delta_1=0.1, delta_2=0.2, delta_3=0.3, s_mem=A_B, v1=v1, N_F=round(pb.controller.t_F / Ts),
                      z_prev=v1, y_ref_prev=REF[0] - Ts * REF[1], y_hat=y_hat, v_hat=V_B, a_hat=A_B, w_hat=W_B,
                      dw_hat=DW_B)


def test_default_reads_only_pressures_and_position(pb: Params, p: Params) -> None:
    # The bench has no velocity or acceleration sensor: with an estimator the step reads p_N, p_P, y.
    assert cl.measured_fields(pb) == tuple(cl.MEAS_NAMES.index(n) for n in ("p_N", "p_P", "y"))
    assert cl.measured_fields(p) == tuple(range(len(cl.MEAS_NAMES)))  # the accelerometer profile reads all five


def test_eso_estimate_equal_to_a_consistent_prior(pb: Params, ctl_b: dict[str, cl.Controller]) -> None:
    c, Ts = ctl_b["proposed"], pb.controller.Ts
    # A prior that predicted the measured y exactly: no innovation, so the estimate is the prior,
    # the true v and a, and x_s (spec section 4) is built from it.
    x = eso_state(pb)
    _, _, d0 = step(c, x, bench_meas())
    x[IDX["v1"]] = x[IDX["z_prev"]] = d0[DIAG["u_n"]] - d0[DIAG["Psi"]] - 400.0  # u_tilde - Psi = 400: unsaturated
    u, nxt, d = step(c, x, bench_meas())
    xs = np.array([Y_B - REF[0], V_B - REF[1], A_B - REF[2]])
    np.testing.assert_allclose(d[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]], xs, rtol=1e-14)
    assert status_of(d) & ~cl.STATUS_NOMINAL_OFF == 0  # v, a are NaN: not read, so no fault and no fallback
    assert d[DIAG["e"]] == 0.0  # the super-twisting observer runs on a_hat: s_mem = a_hat, on its sliding set
    # The acceleration decomposition: Psi_a(p_N, p_P, v_hat, y, a_hat) - y_ref''', Phi of eq. (3) with sign u.
    X = np.array([*P_NP_B, V_B, Y_B])
    np.testing.assert_allclose(d[DIAG["Psi"]], float(closed_form_psi_accel(pb, X, A_B)) - REF[3], rtol=1e-12,
                               atol=1e-9)
    np.testing.assert_allclose(d[DIAG["Phi"]], phi_cf(pb, X, 1.0), rtol=1e-12)
    np.testing.assert_allclose(u, 400.0 / phi_cf(pb, X, 1.0), rtol=1e-9)
    # The default nominal law: u_n = -B^T M x_s + delta_3 with the configured Q (spec sections 4-5).
    chain = nominal.chain(3, np.diag(pb.controller.Q_diag))
    np.testing.assert_allclose(d[DIAG["u_n"]], -(chain.B.T @ chain.M) @ xs + 0.3, rtol=1e-12)
    # The next prior: the chain moved over Ts with the known jerk Psi + Phi u (+ y_ref''', which Psi excludes).
    # Its part linear in the estimate is taken at the predicted prior (design.estimator.propagate):
    # x+ = z + Bd (c z) / (1 - c Bd), z = Ad x + Bd (j - c x), c = dj/d(y, v, a), here by central
    # differences of the spec's closed forms (eq. (3) with a, and Phi).
    Ad, Bd = chain_closed_form(Ts)
    jerk = d[DIAG["Phi"]] * u + d[DIAG["Psi"]] + REF[3]

    def j_cf(yva: np.ndarray) -> float:
        Xc = np.array([*P_NP_B, yva[1], yva[0]])
        return float(closed_form_psi_accel(pb, Xc, yva[2])) + phi_cf(pb, Xc, 1.0) * u

    at, h = np.array([Y_B, V_B, A_B]), np.array([1e-6, 1e-4, 1e-2])
    grad = np.array([(j_cf(at + h[i] * np.eye(3)[i]) - j_cf(at - h[i] * np.eye(3)[i])) / (2 * h[i]) for i in range(3)])
    assert grad[1] < 0 and grad[2] < 0  # the pneumatic spring and the damping, so 1 - c Bd >= 1
    cvec = np.concatenate([grad, [0.0, 0.0]])
    xh = np.array([Y_B, V_B, A_B, W_B, DW_B])
    z = Ad @ xh + Bd * (jerk - cvec @ xh)
    # Difference quotients of smooth closed forms: ~1e-9 relative on c, far less on the prior.
    np.testing.assert_allclose(nxt[EST], z + Bd * (cvec @ z) / (1.0 - cvec @ Bd), rtol=1e-9, atol=1e-12)
    # v and a are neither checked nor used: any value gives the same sample, bit for bit.
    for v, a in ((0.0, 0.0), (1e300, -np.inf), (-7.0, 3e4)):
        u2, nxt2, d2 = step(c, x, bench_meas(v, a))
        assert u2 == u and np.array_equal(nxt2, nxt) and np.array_equal(d2, d)


def test_eso_innovation_enters_before_the_law(pb: Params, ctl_b: dict[str, cl.Controller]) -> None:
    c, Ts = ctl_b["proposed"], pb.controller.Ts
    K = estimator.eso_gain(pb.estimator, Ts)
    assert 0.0 < K[0] < 1.0 and np.all(estimator.eso_poles(pb.estimator, Ts).real < 0)
    for dy in (1e-4, -3e-5):
        x = eso_state(pb, y_hat=Y_B - dy)  # the prior missed the measured y by dy
        _, _, d = step(c, x, bench_meas())
        est = np.array([Y_B - dy, V_B, A_B]) + K[:3] * dy  # filter form: x += K (y - y_hat)
        np.testing.assert_allclose(d[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]], est - REF[:3], rtol=1e-12)
        # The super-twisting observer sees the corrected a_hat against its prior s_mem = a.
        assert d[DIAG["e"]] != 0.0


def test_eso_init(pb: Params, ctl_b: dict[str, cl.Controller]) -> None:
    # Spec section 7 with the estimator: from the first sample the position as measured, at rest.
    meas, ref = bench_meas(y=0.0), np.array([0.04, 0.0, 0.0, 0.0])
    for kind in ("proposed", "ism"):
        state, status = ctl_b[kind].init(1.0, meas, ref)
        state = np.asarray(state).ravel()
        assert int(status) == 0  # v, a NaN: not read
        np.testing.assert_array_equal(state[EST], [0.0, 0.0, 0.0, 0.0, 0.0])
        xs0 = np.array([-0.04, 0.0, 0.0])  # [y - y_ref, 0 - y_ref', 0 - y_ref'']
        np.testing.assert_allclose(state[DELTA], nominal.delta0_sampled(ctl_b[kind].chain, 1.0, xs0, 1e-3),
                                   rtol=1e-11)
        assert state[IDX["s_mem"]] == 0.0 and state[IDX["N_F"]] == 1000.0
    # A NaN position is read, so it is a fault.
    _, status = ctl_b["proposed"].init(1.0, bench_meas(y=np.nan), ref)
    assert int(status) & cl.STATUS_MEAS_NONFINITE and int(status) & cl.STATUS_FALLBACK


def test_eso_fallback_holds_then_restarts_from_the_measurement(pb: Params, ctl_b: dict[str, cl.Controller]) -> None:
    # A bad read field (y): 0 V and the estimator prior held as it was (coasting on a stale a and w
    # drifted 35 mm in a 0.2 s drop-out). The proposed law's next good sample restarts it from the
    # measured y at rest, as init does; [18] continues from the held prior.
    K = estimator.eso_gain(pb.estimator, pb.controller.Ts)
    for kind in ("proposed", "ism"):
        x = eso_state(pb)
        u, nxt, d = step(ctl_b[kind], x, bench_meas(y=np.inf))
        assert u == 0.0 and status_of(d) & cl.STATUS_FALLBACK and status_of(d) & cl.STATUS_MEAS_NONFINITE
        np.testing.assert_array_equal(nxt[EST], x[EST])
        _, _, d2 = step(ctl_b[kind], nxt, bench_meas(y=Y_B + 1e-3))
        got = d2[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]] + REF[:3]
        if kind == "proposed":
            assert nxt[IDX["mode"]] == 2.0
            np.testing.assert_allclose(got, [Y_B + 1e-3, 0.0, 0.0], rtol=1e-12, atol=1e-15)  # at rest, no innovation
        else:
            np.testing.assert_allclose(got, x[EST][:3] + K[:3] * 1e-3, rtol=1e-12)  # filter form from the held prior


@pytest.mark.parametrize("t_F_in,t_F_used,clamped", [(50.0, None, True), (-1.0, 0.05, True), (3.0, 3.0, False)])
def test_eso_init_clamps_t_f(pb: Params, ctl_b: dict[str, cl.Controller], t_F_in: float, t_F_used: float | None,
                             clamped: bool) -> None:
    # The default's own t_F range (controller.t_F_max is the default's, not the profiles' 10 s).
    t_F_used = pb.controller.t_F_max if t_F_used is None else t_F_used
    assert pb.controller.t_F_min == 0.05 and pb.controller.t_F_max < 50.0
    state, status = ctl_b["proposed"].init(t_F_in, bench_meas(y=0.0), np.array([0.04, 0.0, 0.0, 0.0]))
    state = np.asarray(state).ravel()
    assert state[IDX["N_F"]] == round(t_F_used / pb.controller.Ts)
    assert bool(int(status) & cl.STATUS_TF_CLAMP) == clamped and not int(status) & cl.FAULT_MASK
    np.testing.assert_allclose(state[DELTA], nominal.delta0_sampled(ctl_b["proposed"].chain, t_F_used,
                                                                     [-0.04, 0.0, 0.0], 1e-3), rtol=1e-10)
