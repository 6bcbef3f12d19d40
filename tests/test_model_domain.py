"""The step evaluates its model only where it was fitted and certified."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from design import control_law as cl
from design import nominal, params, plan
from harness.sil import CController
from tests.closed_forms import closed_form_phi

P = params.load()
CP, DOM, G = P.controller, P.domain, P.guard
IDX = {n: i for i, n in enumerate(cl.STATE_NAMES)}
DIAG = {n: i for i, n in enumerate(cl.DIAG_NAMES)}
N_POINTS = 100_000  # >= 1e5 points of the whole guard box
V1_SIGN = 1e9  # m/s^3: |v1| far above |u_n - Psi| (up to ~2e6 at 5 m/s near a stop), so -v1 fixes sign(u_tilde - Psi)


def guard_box(rng: np.random.Generator, n: int) -> np.ndarray:
    """(5, n) measurements uniform over everything the guard accepts (design/actuator.toml [guard])."""
    return np.vstack([rng.uniform(G.p_lo, G.p_hi, n), rng.uniform(G.p_lo, G.p_hi, n), rng.uniform(-G.v_abs, G.v_abs, n),
                      rng.uniform(-G.y_abs, G.y_abs, n), rng.uniform(-G.a_abs, G.a_abs, n)])


def states(n: int, v1: float, y: np.ndarray | float = 0.0) -> np.ndarray:
    """States with the observer's v1 = ``v1`` and the estimator's prior at the measured position y
    (so the estimate the model is evaluated at is the measurement, whatever the estimator)."""
    x = np.zeros((len(cl.STATE_NAMES), n))
    x[IDX["y_hat"]] = y
    x[IDX["v1"]] = x[IDX["z_prev"]] = v1
    x[IDX["N_F"]] = round(CP.t_F / CP.Ts)
    return x


def clamped(meas: np.ndarray) -> np.ndarray:
    """The certified point of each sample, computed here independently of design.control_law."""
    X = meas[:4].copy()
    X[0:2] = np.clip(X[0:2], DOM.p_min, DOM.p_max)
    X[3] = np.clip(X[3], -DOM.y_max, DOM.y_max)
    return X


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_phi_above_floor_over_the_whole_guard_box_casadi(sign: float) -> None:
    rng = np.random.default_rng(11 if sign > 0 else 12)
    meas = guard_box(rng, N_POINTS)
    ref = np.zeros((len(cl.REF_NAMES), N_POINTS))
    ctl = cl.build(P, "proposed")
    _, _, diag = ctl.step.map(N_POINTS)(states(N_POINTS, -sign * V1_SIGN, meas[3]), meas, ref)
    diag = np.asarray(diag)
    status = diag[DIAG["status"]].astype(np.int64)
    assert not np.any(status & cl.FAULT_MASK)  # every point is one the guard accepts
    phi = diag[DIAG["Phi"]]
    su = np.where(diag[DIAG["u_tilde"]] - diag[DIAG["Psi"]] >= 0, 1.0, -1.0)
    assert np.all(su == sign)  # the state made the intended sign
    # Phi never falls below the floor the law divides by (the certificate proves >= phi_min there).
    assert phi.min() >= CP.phi_floor, phi.min()
    assert not np.any(status & cl.STATUS_PHI_FLOOR)
    # ... because it is the spec's closed form (section 3) at the clamped, certified point.
    np.testing.assert_allclose(phi, closed_form_phi(P, clamped(meas), sign), rtol=1e-12)
    # Without the clamp the same box reaches Phi < 0 (review: -7.2e4): the test has teeth.
    assert closed_form_phi(P, meas[:4], sign).min() < 0.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_phi_above_floor_over_the_whole_guard_box_c(sign: float) -> None:
    rng = np.random.default_rng(21 if sign > 0 else 22)
    meas = guard_box(rng, N_POINTS)
    ref = np.zeros(len(cl.REF_NAMES))
    c = CController("proposed")
    assert c.init(CP.t_F, meas[:, 0], ref) == 0  # the state must be initialised before it is overwritten
    x0 = states(1, -sign * V1_SIGN)[:, 0]
    phi = np.empty(N_POINTS)
    bits = 0
    for k in range(N_POINTS):
        x0[IDX["y_hat"]] = meas[3, k]
        c.x = x0
        _, d = c.step(meas[:, k], ref)
        phi[k] = d[DIAG["Phi"]]
        bits |= int(d[DIAG["status"]])
    assert not bits & (cl.FAULT_MASK | cl.STATUS_PHI_FLOOR)
    assert phi.min() >= CP.phi_floor, phi.min()
    np.testing.assert_allclose(phi, closed_form_phi(P, clamped(meas), sign), rtol=1e-12)  # spec section 3


def test_loader_requires_the_domain_inside_the_positive_psi_range() -> None:
    bad = replace(P, fit=replace(P.fit, psi_positive_bar=(1.5, 7.0)))
    with pytest.raises(ValueError, match=r"psi_positive_bar = \[1.5, 7\] bar"):
        params._cross_checks(bad)


def _plan_reference(c: nominal.Chain, Ns: list[int]) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(A_cl^N, S^N, G_N) at each N by the definition G_N = sum_{m=1}^N A_cl^{m-1} G S^m, summed term by
    term in long double (64-bit mantissa): independent of the binary powering under test."""
    Acl, G, S = (m.astype(np.longdouble) for m in plan.sampled_loop(c, CP.Ts))
    A, Sm, GN = np.eye(3, dtype=np.longdouble), S.copy(), np.zeros((3, 3), dtype=np.longdouble)
    out, want = {}, set(Ns)
    for m in range(1, max(Ns) + 1):
        GN = GN + A @ G @ Sm
        A, Sm = A @ Acl, Sm @ S
        if m in want:
            out[m] = (A.astype(float), (Sm @ np.linalg.inv(S.astype(float))).astype(float), GN.astype(float))
    return out


@pytest.mark.parametrize("profile", [None, "accelerometer"])
def test_embedded_delta0_verified_over_the_whole_t_f_range(profile: str | None) -> None:
    # <= 1e-10 relative (the plan's accuracy target) wherever t_F may be set, for the shipped design (poles near 10 1/s)
    # and for Q = I (near 1 1/s). Reference: the definition, in long double (above).
    p = params.load(profile=profile)
    cp = p.controller
    c = nominal.chain(3, np.diag(cp.Q_diag))
    tf, x = ca.SX.sym("t_F"), ca.SX.sym("x", 3)
    f = ca.Function("d0", [tf, x], [plan.delta0_sx(c, tf, x, cp.Ts, cp.t_F_max)])
    t_grid = np.concatenate([np.linspace(cp.t_F_min, cp.t_F_max, 40), [0.0123, 2.0, 3.0]])
    Ns = [int(plan.horizon_samples(t, cp.Ts)) for t in t_grid]
    ref = _plan_reference(c, Ns)
    worst_sx = worst_np = 0.0
    for t_F, N in zip(t_grid, Ns, strict=True):
        AN, SN, GN = ref[N]
        for x0 in np.eye(3):
            want = -SN @ np.linalg.solve(GN, AN @ x0)
            scale = np.max(np.abs(want))
            worst_sx = max(worst_sx, float(np.max(np.abs(np.asarray(f(t_F, x0)).ravel() - want)) / scale))
            worst_np = max(worst_np, float(np.max(np.abs(plan.delta0_sampled(c, t_F, x0, cp.Ts) - want)) / scale))
    assert worst_sx <= 1e-10, worst_sx  # the embedded init (C is the same graph: SIL lockstep)
    assert worst_np <= 1e-10, worst_np  # the design-time value (recovery re-plan gain, tests)


@pytest.mark.parametrize("field,value", [("t_F_max", 30.0), ("t_F_min", 0.001)])
def test_t_f_limits_cannot_leave_the_verified_range(field: str, value: float) -> None:
    doc = params.tomllib.loads(params.DEFAULT_PATH.read_text())
    doc["controller"][field] = value
    with pytest.raises(ValueError, match=rf"controller.{field} = {value!r}"):
        params.from_dict(doc)


def test_sample_counter_is_exact_in_float() -> None:
    # The sample counter k is a real of the build. Below 2^24 every integer is exact in float (IEEE 754
    # binary32: a 24-bit significand), so from 3 below its stop k must advance by exactly 1 per step,
    # then hold, in the double and in the float library alike.
    from codegen import single

    meas, ref = np.array([3.0e5, 5.0e5, 0.0, 0.01, 0.0]), np.array([0.01, 0.0, 0.0, 0.0])
    for c in (single.controller("proposed"), CController("proposed")):
        assert c.init(CP.t_F, meas, ref) == 0
        x = c.x
        k0 = x[IDX["k"]] = cl.K_CLAMP - 3.0
        c.x = x
        ks, clamp = [], []
        for _ in range(5):
            _, d = c.step(meas, ref)
            ks.append(c.x[IDX["k"]])
            clamp.append(bool(int(d[DIAG["status"]]) & cl.STATUS_TIME_CLAMP))
        assert ks == [k0 + 1, k0 + 2, k0 + 3, k0 + 3, k0 + 3], (c.api.real, ks)
        assert clamp == [False, False, True, True, True], (c.api.real, clamp)  # set from the step reaching the stop
        assert k0 + 3 < 2.0**24
    assert round(CP.t_F_max / CP.Ts) < cl.K_CLAMP  # the t_F switch k < N_F still works at the stop
