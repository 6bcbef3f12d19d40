"""The recovery law (design/recovery.py) and the step's mode logic around it.

References: the cascade's closed form written out by hand, its Jacobian's eigenvalues,
an exact ZOH simulation of the sampled nominal loop (for the re-plan gain), and the
statuses/state fields the step documents in design/control_law.py.

Profiles: the mode-logic tests (saturation, exit box, contact freeze, fallback and observer
restart, re-plan) set the observer prior against a measured acceleration, so their controller is built
from ``params.load(profile="accelerometer")`` (v and a measured, eq. (3), Q = I). The same transitions
on the shipped default (``params.load()``: the ESO reads p_N, p_P, y only) are tested at the end, with
the estimator's prior set consistent with the measured y (no innovation, so the estimate is the prior).
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from design import control_law as cl
from design import nominal, plan, recovery
from design import params as params_mod
from design.params import Params

IDX = {name: i for i, name in enumerate(cl.STATE_NAMES)}
DIAG = {name: i for i, name in enumerate(cl.DIAG_NAMES)}
DELTA = slice(IDX["delta_1"], IDX["delta_3"] + 1)
REF = np.array([0.01, 0.02, 0.1, 0.3])  # y_ref [m] and its first three derivatives
P_NP = (3.0e5, 5.0e5)  # p_N, p_P [Pa]: inside the guard band and the fitted range


@pytest.fixture(scope="module")
def p() -> Params:
    """The mode logic around a measured acceleration (see the module docstring)."""
    return params_mod.load(profile="accelerometer")


@pytest.fixture(scope="module")
def ctl(p: Params) -> dict[str, cl.Controller]:
    return {kind: cl.build(p, kind) for kind in ("proposed", "ism")}


def law(p: Params, xs: np.ndarray) -> float:
    return float(ca.evalf(recovery.recovery_control(p.recovery, ca.DM(xs))))


# --- the cascade -------------------------------------------------------------------------------


def test_linear_region_is_the_cascade_closed_form(p: Params) -> None:
    r = p.recovery
    gain = np.array([r.k_a * r.k_v * r.k_p, r.k_a * r.k_v, r.k_a])  # expanding u_n by hand
    rng = np.random.default_rng(1)
    for _ in range(50):
        xs = rng.uniform(-1, 1, 3) * np.array([1e-3, 1e-3, 1e-2])  # well inside both limits
        np.testing.assert_allclose(law(p, xs), -gain @ xs, rtol=1e-12, atol=1e-12)


def test_command_limits(p: Params) -> None:
    r = p.recovery
    # Far away, moving at the velocity limit toward the reference: v_cmd is saturated and met.
    assert law(p, np.array([1.0, -r.v_lim, 0.0])) == pytest.approx(0.0, abs=1e-12)
    # Fast, at the reference: the acceleration command is saturated at -a_lim.
    np.testing.assert_allclose(law(p, np.array([0.0, 1.0, 0.5])), r.k_a * (-r.a_lim - 0.5), rtol=1e-12)
    np.testing.assert_allclose(law(p, np.array([0.0, -1.0, -0.5])), r.k_a * (r.a_lim + 0.5), rtol=1e-12)


def test_linear_poles_match_the_jacobian(p: Params) -> None:
    xs = ca.SX.sym("xs", 3)
    jac = ca.Function("gain", [xs], [ca.jacobian(recovery.recovery_control(p.recovery, xs), xs)])
    K = np.array(jac(np.zeros(3))).ravel()  # at the origin: both saturations inactive
    A = np.eye(3, k=1)
    A[2, :] = K  # sigma''' = u_n on the chain of three integrators
    eig = np.sort_complex(np.linalg.eigvals(A))
    np.testing.assert_allclose(eig, np.sort_complex(recovery.linear_poles(p.recovery)), rtol=1e-9)
    assert np.all(eig.real < 0)


@pytest.mark.parametrize("key, value, needle", [
    ("k_a", 2.0, "recovery.k_a = 2.0"), ("v_lim", 1.5, "recovery.v_lim = 1.5"),
    ("y_contact", 0.072, "recovery.y_contact = 0.072"), ("y_contact", 0.0745, "recovery.y_contact = 0.0745"),
    ("t_replan", 50.0, "recovery.t_replan = 50.0"), ("k_p", -1.0, "recovery.k_p = -1.0"),
])
def test_bad_recovery_parameters(p: Params, key: str, value: float, needle: str) -> None:
    import tomllib
    data = tomllib.loads(params_mod.DEFAULT_PATH.read_text())
    data["recovery"][key] = value
    with pytest.raises(ValueError, match=needle.replace(".", r"\.")):
        params_mod.from_dict(data)


@pytest.mark.parametrize("profile", [None, "accelerometer"], ids=["default", "accelerometer"])
def test_replan_gain_reaches_zero_at_the_horizon(profile: str | None) -> None:
    # Independent: simulate the sampled loop x+ = Ad x + Bd u_n, u_n = -B^T M x + delta_3, delta+ = E delta.
    p = params_mod.load(profile=profile)  # the default's Q = diag(1e6, 1e4, 100) and the accelerometer's Q = I
    c = nominal.chain(3, np.diag(p.controller.Q_diag))
    Ts, T = p.controller.Ts, p.recovery.t_replan
    Z = sla.expm(np.block([[c.A, c.B], [np.zeros((1, 4))]]) * Ts)
    Ad, Bd = Z[:3, :3], Z[:3, 3:]
    E = sla.expm(-c.Ac.T * Ts)
    x0 = np.array([1e-3, -5e-3, 0.05])
    x, delta = x0.copy(), plan.plan_gain(c, T, Ts) @ x0
    for _ in range(int(round(T / Ts))):
        u = -float((c.B.T @ c.M @ x)[0]) + delta[2]
        x, delta = Ad @ x + Bd[:, 0] * u, E @ delta
    np.testing.assert_allclose(x, 0.0, atol=1e-9 * np.abs(x0).max())


# --- mode logic of the step --------------------------------------------------------------------


def meas_at(xs: np.ndarray, ref: np.ndarray = REF) -> np.ndarray:
    return np.array([*P_NP, ref[1] + xs[1], ref[0] + xs[0], ref[2] + xs[2]])


def state(p: Params, mode: float, v1: float = 0.0, a: float = 0.0, k: float = 300.0,
          delta: tuple[float, float, float] = (0.1, 0.2, 0.3)) -> np.ndarray:
    """Observer prior = measured a (w = 0: on the sliding set), no extrapolation (z_prev = v1)."""
    x = np.zeros(len(cl.STATE_NAMES))
    x[IDX["k"]], x[DELTA] = k, delta
    x[IDX["s_mem"]], x[IDX["v1"]], x[IDX["z_prev"]] = a, v1, v1
    x[IDX["N_F"]] = round(p.controller.t_F / p.controller.Ts)
    x[IDX["y_ref_prev"]], x[IDX["mode"]] = REF[0] - p.controller.Ts * REF[1], mode
    return x


def run_step(c: cl.Controller, x: np.ndarray, meas: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, int]:
    u, nxt, diag = c.step(x, meas, REF)
    d = np.asarray(diag).ravel()
    return float(u), np.asarray(nxt).ravel(), d, int(d[DIAG["status"]])


def unsaturated_v1(c: cl.Controller, x: np.ndarray, meas: np.ndarray) -> float:
    """v1 that makes u_tilde - Psi = 0 (u = 0 V) for this sample; u_n does not depend on v1."""
    _, _, d, _ = run_step(c, x, meas)
    return float(d[DIAG["u_n"]] - d[DIAG["Psi"]])


def test_saturation_enters_recovery(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c = ctl["proposed"]
    xs = np.array([2e-3, 0.0, 0.0])
    meas = meas_at(xs)
    x = state(p, 0.0, v1=-1e6, a=meas[4])  # u_tilde far beyond what 10 V gives
    u, nxt, _, st = run_step(c, x, meas)
    assert st & cl.STATUS_SATURATED and abs(u) == p.domain.u_max
    assert nxt[IDX["mode"]] == 1.0
    # Next sample: the cascade has the loop and the plan's delta is held.
    x2 = state(p, 1.0, v1=0.0, a=meas[4])
    x2[IDX["v1"]] = x2[IDX["z_prev"]] = unsaturated_v1(c, x2, meas)
    _, nxt2, d2, st2 = run_step(c, x2, meas)
    assert st2 & cl.STATUS_RECOVERY and not st2 & cl.STATUS_REPLAN  # |sigma| = 2 mm: outside the exit box
    np.testing.assert_allclose(d2[DIAG["u_n"]], law(p, xs), rtol=1e-12)
    np.testing.assert_array_equal(nxt2[DELTA], x2[DELTA])
    assert nxt2[IDX["mode"]] == 1.0


def test_exit_box_replans(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c, r = ctl["proposed"], p.recovery
    xs = 0.5 * np.array([r.exit_sigma, -r.exit_dsigma, r.exit_ddsigma])
    meas = meas_at(xs)
    x = state(p, 1.0, a=meas[4], k=7000.0)
    x[IDX["v1"]] = x[IDX["z_prev"]] = unsaturated_v1(c, x, meas)
    _, nxt, d, st = run_step(c, x, meas)
    assert st & cl.STATUS_REPLAN and not st & cl.STATUS_RECOVERY and not st & cl.STATUS_SATURATED
    chain = nominal.chain(3, np.diag(p.controller.Q_diag))
    delta0 = plan.plan_gain(chain, r.t_replan, p.controller.Ts) @ xs
    # The plan starts at this sample: u_n is the nominal law with the fresh delta(0), and
    # the state carries k = 1, N_F = t_replan / Ts samples and delta after one sample.
    np.testing.assert_allclose(d[DIAG["u_n"]], -(chain.B.T @ chain.M) @ xs + delta0[2], rtol=1e-9)
    assert nxt[IDX["k"]] == 1.0
    assert nxt[IDX["N_F"]] == round(r.t_replan / p.controller.Ts) and nxt[IDX["mode"]] == 0.0
    np.testing.assert_allclose(nxt[DELTA], sla.expm(-chain.Ac.T * p.controller.Ts) @ delta0, rtol=1e-9)


def test_no_replan_while_the_observer_converges(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c, r = ctl["proposed"], p.recovery
    xs = 0.5 * np.array([r.exit_sigma, r.exit_dsigma, r.exit_ddsigma])
    meas = meas_at(xs)
    x = state(p, 1.0, a=meas[4] - 0.05)  # prior 0.05 m/s^2 off: outside the sliding set
    x[IDX["v1"]] = x[IDX["z_prev"]] = unsaturated_v1(c, x, meas)
    _, _, d, st = run_step(c, x, meas)
    assert abs(d[DIAG["e"]]) > p.controller.Ts**2 * p.controller.k2
    assert st & cl.STATUS_RECOVERY and not st & cl.STATUS_REPLAN


def test_end_stop_contact_freezes_the_observer(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c = ctl["proposed"]
    y = 0.5 * (p.recovery.y_contact + p.guard.y_abs)  # on the stop band, not a sensor fault
    meas = np.array([*P_NP, 0.0, y, 0.0])
    x = state(p, 0.0, v1=123.0, a=0.7)  # prior differs from a: a running observer would move v1
    _, nxt, d, st = run_step(c, x, meas)
    assert st & cl.STATUS_CONTACT and not st & cl.STATUS_FALLBACK
    assert d[DIAG["z"]] == 123.0 and d[DIAG["e"]] == 0.0  # the estimate is held, no correction
    assert nxt[IDX["v1"]] == 123.0 and nxt[IDX["mode"]] == 1.0
    # The prior is predicted from the measured acceleration with the applied virtual control.
    u_tilde_applied = d[DIAG["Phi"]] * float(c.step(x, meas, REF)[0]) + d[DIAG["Psi"]]
    np.testing.assert_allclose(nxt[IDX["s_mem"]], 0.0 + p.controller.Ts * (u_tilde_applied + REF[3] + 123.0),
                               rtol=1e-12)
    # Just inside y_contact a legal reference near the stroke limit is tracked as usual.
    y_in = p.recovery.y_contact - 1e-5
    _, _, _, st_in = run_step(c, x, np.array([*P_NP, 0.0, y_in, 0.0]))
    assert not st_in & cl.STATUS_CONTACT


def test_no_replan_in_contact(p: Params) -> None:
    # With an exit box wide enough to reach into the contact band: contact still blocks the re-plan.
    p2 = replace(p, recovery=replace(p.recovery, exit_sigma=5e-3))
    c = cl.build(p2, "proposed")
    y = p.recovery.y_contact + 2e-4
    ref = np.array([p.guard.y_ref_abs, REF[1], REF[2], REF[3]])
    x = state(p, 1.0, a=REF[2])
    x[IDX["y_ref_prev"]] = ref[0] - p.controller.Ts * REF[1]
    d = np.asarray(c.step(x, np.array([*P_NP, REF[1], y, REF[2]]), ref)[2]).ravel()
    st = int(d[DIAG["status"]])
    assert abs(d[DIAG["sigma"]]) < p2.recovery.exit_sigma
    assert st & cl.STATUS_CONTACT and st & cl.STATUS_RECOVERY and not st & cl.STATUS_REPLAN


def test_fallback_then_observer_restart(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c = ctl["proposed"]
    xs = np.array([3e-3, 0.0, 0.0])
    meas = meas_at(xs)
    bad = meas.copy()
    bad[0] = np.nan
    x = state(p, 0.0, v1=50.0, a=meas[4])
    u, nxt, _, st = run_step(c, x, bad)
    assert st & cl.STATUS_FALLBACK and u == 0.0 and nxt[IDX["mode"]] == 2.0
    # First good sample: the prior restarts from the measurement (e = 0 although the held
    # prior is off), the law is the cascade, and no re-plan happens on this sample.
    nxt[IDX["s_mem"]] = meas[4] - 0.3
    _, nxt2, d2, st2 = run_step(c, nxt, meas)
    assert d2[DIAG["e"]] == 0.0 and d2[DIAG["z"]] == nxt[IDX["v1"]]
    assert st2 & cl.STATUS_RECOVERY and not st2 & cl.STATUS_REPLAN and nxt2[IDX["mode"]] == 1.0
    np.testing.assert_allclose(d2[DIAG["u_n"]], law(p, xs), rtol=1e-12)


def test_reference_controller_has_no_recovery(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c = ctl["ism"]
    meas = meas_at(np.array([2e-3, 0.0, 0.0]))
    x = state(p, 0.0)
    x[IDX["s_mem"]] = 1e6  # s_ism far from 0: the switching term is at full K_ism
    for m in (meas, np.array([*P_NP, 0.0, 0.5 * (p.recovery.y_contact + p.guard.y_abs), 0.0])):
        _, nxt, _, st = run_step(c, x, m)
        assert nxt[IDX["mode"]] == 0.0 and not st & (cl.STATUS_RECOVERY | cl.STATUS_REPLAN | cl.STATUS_CONTACT)
    bad = meas.copy()
    bad[3] = np.inf
    _, nxt, _, st = run_step(c, x, bad)
    assert st & cl.STATUS_FALLBACK and nxt[IDX["mode"]] == 0.0


def zoh_plan(p: Params, T: float, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(delta(0), E) of a plan from x_s over N = T / Ts samples, solved here on the sampled loop: x_N = 0 for
    x+ = Ad x + Bd u_n, u_n = -B^T M x + delta_3, delta+ = E delta (ZOH of the chain, scipy expm)."""
    c = nominal.chain(3, np.diag(p.controller.Q_diag))
    Ts = p.controller.Ts
    Z = sla.expm(np.block([[c.A, c.B], [np.zeros((1, 4))]]) * Ts)
    Ad, Bd = Z[:3, :3], Z[:3, 3:]
    E = sla.expm(-c.Ac.T * Ts)
    loop = np.block([[Ad - Bd @ c.B.T @ c.M, Bd @ np.array([[0.0, 0.0, 1.0]])], [np.zeros((3, 3)), E]])
    LN = np.linalg.matrix_power(loop, int(round(T / Ts)))
    return np.linalg.solve(LN[:3, 3:], -LN[:3, :3] @ xs), E


def test_replan_horizon_changes_the_gain(p: Params) -> None:
    # The re-plan is baked from recovery.t_replan: leaving recovery, the step restarts the plan with the
    # delta(0) that brings x_s to 0 in exactly t_replan / Ts samples, for the file's horizon and another.
    p2 = replace(p, recovery=replace(p.recovery, t_replan=0.5))
    c1, c2 = cl.build(p, "proposed"), cl.build(p2, "proposed")
    r = p.recovery
    xs = 0.5 * np.array([r.exit_sigma, r.exit_dsigma, r.exit_ddsigma])
    meas = meas_at(xs)
    x = state(p, 1.0, a=meas[4])
    x[IDX["v1"]] = x[IDX["z_prev"]] = unsaturated_v1(c1, x, meas)
    Ts = p.controller.Ts
    for c, T in ((c1, r.t_replan), (c2, 0.5)):
        _, nxt, _, st = run_step(c, x, meas)
        assert st & cl.STATUS_REPLAN and nxt[IDX["k"]] == 1.0 and nxt[IDX["N_F"]] == round(T / Ts)
        delta0, E = zoh_plan(p, T, xs)
        # The returned delta has advanced one sample. 1e-10: the plan's accuracy target (measured 2e-14).
        np.testing.assert_allclose(nxt[DELTA], E @ delta0, rtol=1e-10, atol=0)


def test_bad_first_sample_starts_as_after_a_fallback(p: Params, ctl: dict[str, cl.Controller]) -> None:
    c = ctl["proposed"]
    meas = meas_at(np.array([2e-3, 0.0, 8.0]))  # a = 8 m/s^2: far from the stand-in prior 0
    bad = meas.copy()
    bad[1] = np.nan
    x0, st0 = c.init(p.controller.t_F, bad, REF)
    x0 = np.asarray(x0).ravel()
    assert int(st0) & cl.STATUS_FALLBACK and x0[IDX["mode"]] == 2.0
    _, nxt, d, st = run_step(c, x0, meas)
    assert d[DIAG["e"]] == 0.0 and st & cl.STATUS_RECOVERY and nxt[IDX["mode"]] == 1.0


# --- the same transitions on the shipped default: the ESO inside the step ------------------

EST = slice(IDX["y_hat"], IDX["dw_hat"] + 1)


@pytest.fixture(scope="module")
def pb() -> Params:
    q = params_mod.load()
    assert q.estimator.kind == "eso"
    return q


@pytest.fixture(scope="module")
def cb(pb: Params) -> cl.Controller:
    return cl.build(pb, "proposed")


def bench(meas: np.ndarray) -> np.ndarray:
    """The bench's reading of a measurement: v and a are not measured (NaN), only p_N, p_P, y are read."""
    m = meas.copy()
    m[2] = m[4] = np.nan
    return m


def state_b(p: Params, mode: float, truth: np.ndarray, **kw: float) -> np.ndarray:
    """As ``state``, with the estimator's prior at the true y, v, a (no innovation, no disturbance)."""
    x = state(p, mode, a=truth[4], **kw)
    x[EST] = [truth[3], truth[2], truth[4], 0.0, 0.0]
    return x


def test_default_saturation_enters_recovery(pb: Params, cb: cl.Controller) -> None:
    xs = np.array([2e-3, 0.0, 0.0])
    truth = meas_at(xs)
    u, nxt, _, st = run_step(cb, state_b(pb, 0.0, truth, v1=-1e6), bench(truth))
    assert st & cl.STATUS_SATURATED and abs(u) == pb.domain.u_max and not st & cl.FAULT_MASK
    assert nxt[IDX["mode"]] == 1.0
    x2 = state_b(pb, 1.0, truth)
    x2[IDX["v1"]] = x2[IDX["z_prev"]] = unsaturated_v1(cb, x2, bench(truth))
    _, nxt2, d2, st2 = run_step(cb, x2, bench(truth))
    assert st2 & cl.STATUS_RECOVERY and not st2 & cl.STATUS_REPLAN
    np.testing.assert_allclose(d2[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]], xs, atol=1e-15)
    np.testing.assert_allclose(d2[DIAG["u_n"]], law(pb, xs), rtol=1e-12, atol=1e-12)  # the cascade on the estimate
    np.testing.assert_array_equal(nxt2[DELTA], x2[DELTA])


def test_default_exit_box_replans(pb: Params, cb: cl.Controller) -> None:
    r = pb.recovery
    xs = 0.5 * np.array([r.exit_sigma, -r.exit_dsigma, r.exit_ddsigma])
    truth = meas_at(xs)
    x = state_b(pb, 1.0, truth, k=7000.0)
    x[IDX["v1"]] = x[IDX["z_prev"]] = unsaturated_v1(cb, x, bench(truth))
    _, nxt, d, st = run_step(cb, x, bench(truth))
    assert st & cl.STATUS_REPLAN and not st & cl.STATUS_RECOVERY and not st & cl.STATUS_SATURATED
    chain = nominal.chain(3, np.diag(pb.controller.Q_diag))  # the default's Q
    xs_est = d[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]]
    np.testing.assert_allclose(xs_est, xs, rtol=1e-9)
    delta0 = plan.plan_gain(chain, r.t_replan, pb.controller.Ts) @ xs_est
    np.testing.assert_allclose(d[DIAG["u_n"]], -(chain.B.T @ chain.M) @ xs_est + delta0[2], rtol=1e-9)
    assert nxt[IDX["k"]] == 1.0 and nxt[IDX["mode"]] == 0.0
    assert nxt[IDX["N_F"]] == round(r.t_replan / pb.controller.Ts)
    np.testing.assert_allclose(nxt[DELTA], sla.expm(-chain.Ac.T * pb.controller.Ts) @ delta0, rtol=1e-9)


def test_default_contact_freezes_the_observer(pb: Params, cb: cl.Controller) -> None:
    # Contact is judged on the measured y (not the estimate): on the stop band the super-twisting
    # estimate is held and the law is in recovery, also when the estimator's prior is far off.
    y = 0.5 * (pb.recovery.y_contact + pb.guard.y_abs)
    truth = np.array([*P_NP, 0.0, y, 0.0])
    for y_hat in (y, 0.0):
        x = state_b(pb, 0.0, truth, v1=123.0)
        x[IDX["y_hat"]], x[IDX["s_mem"]] = y_hat, 0.7
        _, nxt, d, st = run_step(cb, x, bench(truth))
        assert st & cl.STATUS_CONTACT and not st & cl.FAULT_MASK and not st & cl.STATUS_FALLBACK
        assert d[DIAG["z"]] == 123.0 and d[DIAG["e"]] == 0.0
        assert nxt[IDX["v1"]] == 123.0 and nxt[IDX["mode"]] == 1.0
    y_in = pb.recovery.y_contact - 1e-5
    _, _, _, st_in = run_step(cb, state_b(pb, 0.0, truth), bench(np.array([*P_NP, 0.0, y_in, 0.0])))
    assert not st_in & cl.STATUS_CONTACT


def test_default_fallback_then_observer_restart(pb: Params, cb: cl.Controller) -> None:
    xs = np.array([3e-3, 0.0, 0.0])
    truth = meas_at(xs)
    bad = bench(truth)
    bad[3] = np.nan  # the position is read: its loss is a fault (v, a are NaN always and are not)
    x = state_b(pb, 0.0, truth, v1=50.0)
    u, nxt, _, st = run_step(cb, x, bad)
    assert st & cl.STATUS_FALLBACK and st & cl.STATUS_MEAS_NONFINITE and u == 0.0 and nxt[IDX["mode"]] == 2.0
    # First good sample: the super-twisting prior restarts from the estimated a (e = 0 although
    # the held prior is off), the law is the cascade, and no re-plan happens on this sample.
    nxt[IDX["s_mem"]] += 0.3
    _, nxt2, d2, st2 = run_step(cb, nxt, bench(truth))
    assert not st2 & cl.STATUS_FALLBACK
    assert d2[DIAG["e"]] == 0.0 and d2[DIAG["z"]] == nxt[IDX["v1"]]
    assert st2 & cl.STATUS_RECOVERY and not st2 & cl.STATUS_REPLAN and nxt2[IDX["mode"]] == 1.0
    xs_est = d2[[DIAG["sigma"], DIAG["dsigma"], DIAG["ddsigma"]]]
    np.testing.assert_allclose(d2[DIAG["u_n"]], law(pb, xs_est), rtol=1e-12)
