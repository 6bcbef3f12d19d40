"""One step of the discrete controllers (design/control_law.py) in the shipped default configuration.

``params.load()`` without a profile: v and a are not measured, so the step reads p_N, p_P and
y, estimates v and a with the ESO on y and the pressures (design/estimator.py), and uses the
"acceleration" decomposition with Q = diag(1e6, 1e4, 100). The law's mechanics with v and a measured
are tested in tests/test_control_law.py; states and diagnostics are built and read by field name
(tests/conftest.py).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from design import control_law as cl
from design import estimator, nominal, plan
from design import params as params_mod
from design.params import Params
from tests.closed_forms import closed_form_psi_accel, phi_cf
from tests.conftest import DELTA, DIAG, IDX, REF, make_state, status_of, step


@pytest.fixture(scope="module")
def p() -> Params:
    """The accelerometer profile (v and a measured), the contrast to the default's reads."""
    return params_mod.load(profile="accelerometer")


# --- the shipped default: the ESO inside the step ------------------------------------------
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


def graph_reads(c: cl.Controller) -> tuple[int, ...]:
    """Measurement fields that init's or the step's outputs depend on: CasADi's structural dependency."""
    m = ca.SX.sym("m", len(cl.MEAS_NAMES))
    x, r, t = ca.SX.sym("x", len(cl.STATE_NAMES)), ca.SX.sym("r", len(cl.REF_NAMES)), ca.SX.sym("t")
    out = ca.vertcat(*c.step(x, m, r), *c.init(t, m, r))
    return tuple(i for i in range(m.numel()) if ca.depends_on(out, m[i]))


def test_default_reads_only_pressures_and_position(pb: Params, p: Params, ctl_b: dict[str, cl.Controller]) -> None:
    # The bench has no velocity or acceleration sensor: with an estimator the step reads p_N, p_P, y.
    bench = tuple(cl.MEAS_NAMES.index(n) for n in ("p_N", "p_P", "y"))
    assert cl.measured_fields(pb) == bench
    assert graph_reads(ctl_b["proposed"]) == graph_reads(ctl_b["ism"]) == bench  # v and a reach no output
    assert cl.measured_fields(p) == tuple(range(len(cl.MEAS_NAMES)))  # the accelerometer profile reads all five
    assert graph_reads(cl.build(p, "proposed")) == tuple(range(len(cl.MEAS_NAMES)))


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
        np.testing.assert_allclose(state[DELTA], plan.delta0_sampled(ctl_b[kind].chain, 1.0, xs0, 1e-3),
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
    np.testing.assert_allclose(state[DELTA], plan.delta0_sampled(ctl_b["proposed"].chain, t_F_used,
                                                                     [-0.04, 0.0, 0.0], 1e-3), rtol=1e-10)
