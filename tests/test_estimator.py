"""The state estimators of the step (design/estimator.py), in Python and in C."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from design import control_law as cl
from design import estimator, params
from harness import simulate as sim
from harness.sil import CController, SymbolicController

P = params.load()
TS = P.controller.Ts
EST = slice(cl.STATE_NAMES.index("y_hat"), cl.STATE_NAMES.index("y_hat") + estimator.N_STATE)


def test_chain_matrices_are_the_exact_hold_discretisation() -> None:
    # Closed form of the chain y' = v, v' = a, a' = j + w, w' = dw, dw' = 0 over Ts with j held.
    Ad, Bd = estimator.chain_matrices(TS)
    T = TS
    want = np.array([[1, T, T**2 / 2, T**3 / 6, T**4 / 24], [0, 1, T, T**2 / 2, T**3 / 6], [0, 0, 1, T, T**2 / 2],
                     [0, 0, 0, 1, T], [0, 0, 0, 0, 1]])
    np.testing.assert_allclose(Ad, want, rtol=1e-14, atol=0)
    np.testing.assert_allclose(Bd.ravel(), [T**3 / 6, T**2 / 2, T, 0, 0], rtol=1e-14, atol=0)


def test_eso_gain_is_the_steady_state_kalman_gain() -> None:
    # Independent: iterate the Riccati recursion in SI units from a large prior until it settles,
    # with Qd by numerical quadrature of e^{A s} Qc e^{A^T s} (not Van Loan).
    e = P.estimator
    Ad, _ = estimator.chain_matrices(TS)
    Ac = np.diag(np.ones(4), k=1)
    Qc = np.zeros((5, 5))
    Qc[2, 2], Qc[4, 4] = e.q_j, e.q_w
    s = np.linspace(0.0, TS, 401)
    vals = np.array([sla.expm(Ac * si) @ Qc @ sla.expm(Ac * si).T for si in s])
    Qd = np.trapezoid(vals, s, axis=0)
    R = e.sigma_y**2 + e.q_y**2 / 12
    C = np.eye(5)[:1]
    Pm = np.diag([1e-6, 1e-2, 1e2, 1e6, 1e10])
    for _ in range(20000):
        K = Pm @ C.T / (C @ Pm @ C.T + R)
        Pp = (np.eye(5) - K @ C) @ Pm
        Pm = Ad @ Pp @ Ad.T + Qd
    np.testing.assert_allclose(estimator.eso_gain(e, TS), K.ravel(), rtol=1e-6)  # quadrature error ~1e-8


def test_eso_poles_are_stable_and_the_rate_state_removes_the_ramp_lag() -> None:
    poles = estimator.eso_poles(P.estimator, TS)
    assert np.all(poles.real < 0)
    # A ramp in w (Lambda = -F_ext'/M drifts) is followed without steady error by a type-2 model:
    # run the linear error dynamics on y = t^4 (so w' = 24 constant) and check a's estimate.
    Ad, _ = estimator.chain_matrices(TS)
    K = estimator.eso_gain(P.estimator, TS)
    x = np.zeros(5)
    n = 3000
    for k in range(n):
        t = k * TS
        x = x + K * (1e-3 * t**4 - x[0])  # c t^4 with c = 1e-3 stays in the stroke: rounding ~1e-10 of a
        if k < n - 1:
            x = Ad @ x
    t = (n - 1) * TS
    np.testing.assert_allclose(x[2], 12e-3 * t**2, rtol=1e-9)  # a = y'' = 12 c t^2, exact for this model
    np.testing.assert_allclose(x[3], 24e-3 * t, rtol=1e-9)  # w = y''' = 24 c t


def test_eso_needs_a_noise_model() -> None:
    bad = replace(P.estimator, sigma_y=0.0, q_y=0.0)
    with pytest.raises(ValueError, match="sigma_y"):
        estimator.eso_gain(bad, TS)


def test_levant_discrete_differentiator_accuracy_on_a_parabola() -> None:
    # Levant and Livne (2018): without noise the discrete differentiator with the Taylor terms keeps the
    # continuous accuracy |z_i - y^(i)| <= mu_i L Ts^(3 - i), mu_i of order 1..10
    # (the sign() correction chatters by Ts lambda_0 L in z_2 once converged).
    e = replace(P.estimator, kind="levant", L=10.0)
    xe, ysym = ca.SX.sym("xe", 5), ca.SX.sym("y")
    est = estimator.correct("levant", e, TS, xe, ysym, ca.SX(0), ca.SX(0))
    f = ca.Function("f", [xe, ysym], [estimator.propagate("levant", e, TS, xe, ysym, est, ca.SX(0))])
    z = np.zeros(5)
    for k in range(4000):
        t = k * TS
        z = np.asarray(f(z, 0.01 + 0.2 * t + 0.3 * t**2)).ravel()
    t = 4000 * TS
    err = np.abs(z[:3] - np.array([0.01 + 0.2 * t + 0.3 * t**2, 0.2 + 0.6 * t, 0.6]))
    assert np.all(err <= 10 * e.L * TS ** np.array([3.0, 2.0, 1.0])), err


def _bench_sequence(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Inputs of a short closed loop on the bench sensors, recorded from the symbolic controller."""
    r = sim.simulate(P, SymbolicController("proposed", params=P), t_F=1.0, duration=n * TS, reference=sim.SINE,
                     force=sim.PAPER_FORCE, sensors=sim.Sensors.bench(P, seed=4))
    return list(zip(r.meas, r.ref, strict=True))


def test_estimator_c_and_casadi_agree_bit_for_bit() -> None:
    # The ESO's correction and prediction are +, * only: the C kernel and CasADi's VM execute the
    # same IEEE operations in the same order, so the estimator block must be identical, not close.
    seq = _bench_sequence(600)
    c, s = CController("proposed"), SymbolicController("proposed", params=P)
    c.init(1.0, *seq[0])
    s.init(1.0, *seq[0])
    for k, (meas, ref) in enumerate(seq):
        uc, _ = c.step(meas, ref)
        us, _ = s.step(meas, ref)
        np.testing.assert_array_equal(c.x[EST], s.x[EST], err_msg=f"estimator state after sample {k}")
        assert uc == us, k


def test_estimate_tracks_the_true_state_on_the_bench_sensors() -> None:
    # With 1 um / 0.5 um position and 500 Pa pressure noise, the ESO's v and a follow the plant's.
    r = sim.simulate(P, SymbolicController("proposed", params=P), t_F=1.0, duration=2.0, reference=sim.SINE,
                     force=sim.PAPER_FORCE, sensors=sim.Sensors.bench(P, seed=5))
    after = r.t > 0.5  # past the start-up transient (poles of design.estimator.eso_poles, ~1e2 1/s)
    v_hat = r.d("dsigma") + r.ref[:, 1]
    a_hat = r.d("ddsigma") + r.ref[:, 2]
    a_true = np.gradient(r.x[:, 2], TS)
    assert np.max(np.abs(v_hat - r.x[:, 2])[after]) < 1e-3  # m/s; the plan moves at up to 0.04 m/s
    assert np.max(np.abs(a_hat - a_true)[after]) < 0.05  # m/s^2: small against Psi's b_v/M a scale
