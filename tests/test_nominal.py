"""Nominal control with predefined convergence time (design/nominal.py), spec section 5, paper eq. (14)."""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import quad_vec, solve_ivp

from design import nominal, plan

ROOT = Path(__file__).resolve().parents[1]
SQ2 = math.sqrt(2.0)

# Closed-form CARE solution for the triple integrator, Q = I, R = 1 (derived by hand from the six scalar
# equations: m13 = 1, m33 = m23 = 1 + sqrt2, m11 = m23, m12 = m33, m22 = m23 m33 - 1 = 2 + 2 sqrt2).
M_CLOSED = np.array([[1 + SQ2, 1 + SQ2, 1.0], [1 + SQ2, 2 + 2 * SQ2, 1 + SQ2], [1.0, 1 + SQ2, 1 + SQ2]])
A3 = np.eye(3, k=1)
B3 = np.array([[0.0], [0.0], [1.0]])
AC_CLOSED = A3 - B3 @ B3.T @ M_CLOSED

# Spec section 5 table (paper values for t_F = 2 s).
TABLE = [
    (np.array([0.0, -0.04, 0.0]), np.array([0.9079, 0.8989, 0.2791])),   # y_ref = 0.04 sin t
    (np.array([-0.04, 0.0, 0.0]), np.array([0.9485, 0.9079, 0.2709])),   # y_ref = 0.04, y(0) = 0
]


@pytest.fixture(scope="module")
def c() -> nominal.Chain:
    return nominal.chain(3)


def test_riccati_q_identity(c: nominal.Chain) -> None:
    # Spec section 5: M = [[2.414, 2.414, 1], [2.414, 4.828, 2.414], [1, 2.414, 2.414]] for Q = I.
    np.testing.assert_allclose(c.M, [[2.414, 2.414, 1.0], [2.414, 4.828, 2.414], [1.0, 2.414, 2.414]], atol=5e-4)
    # Closed form 1 + sqrt2, 2 + 2 sqrt2 (derived above).
    np.testing.assert_allclose(c.M, M_CLOSED, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c.Ac, AC_CLOSED, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c.A, A3, rtol=0, atol=0)
    np.testing.assert_allclose(c.B, B3, rtol=0, atol=0)
    # Riccati residual (spec section 5 equation).
    res = c.M @ c.A + c.A.T @ c.M - c.M @ c.B @ c.B.T @ c.M + np.eye(3)
    np.testing.assert_allclose(res, 0, atol=1e-11)
    # Closed-loop poles: A_c stable (spec section 9: 'poles near 1 rad/s').
    eig = np.linalg.eigvals(c.Ac)
    assert np.all(eig.real < 0)
    assert 0.5 < np.min(np.abs(eig)) < 2.0


def test_riccati_other_weights() -> None:
    Q = np.diag([4.0, 1.0, 0.25])
    ch = nominal.chain(3, Q)
    res = ch.M @ ch.A + ch.A.T @ ch.M - ch.M @ ch.B @ ch.B.T @ ch.M + Q
    np.testing.assert_allclose(res, 0, atol=1e-10)  # CARE residual, spec section 5
    # Double integrator with Q = I: M = [[sqrt3, 1], [1, sqrt3]] (closed form).
    np.testing.assert_allclose(nominal.chain(2).M, [[math.sqrt(3), 1], [1, math.sqrt(3)]], rtol=1e-12)
    with pytest.raises(ValueError):
        nominal.chain(3, -np.eye(3))
    with pytest.raises(ValueError):
        nominal.chain(3, np.eye(2))
    with pytest.raises(ValueError):
        nominal.chain(0)


@pytest.mark.parametrize("xs0,expected", TABLE)
def test_delta0_paper_table(c: nominal.Chain, xs0: np.ndarray, expected: np.ndarray) -> None:
    # Spec section 5 table, 4 decimals.
    np.testing.assert_allclose(nominal.delta0(c, 2.0, xs0), expected, atol=5e-5, rtol=0)


@functools.cache
def gramian_quad(t_F: float) -> np.ndarray:
    """Independent W(t_F) = int_0^t_F expm(Ac (t_F - s)) B B^T expm(-Ac^T s) ds by adaptive quadrature."""
    # Matrix exponentials by eigendecomposition of the closed-form A_c (distinct eigenvalues).
    lam, V = np.linalg.eig(AC_CLOSED)
    Vi = np.linalg.inv(V)
    b = Vi @ B3  # expm(Ac t) B = V diag(e^{lam t}) V^-1 B

    def integrand(s: float) -> np.ndarray:
        left = V @ (np.exp(lam * (t_F - s))[:, None] * b)
        # B^T expm(-Ac^T s) = (expm(-Ac s) B)^T; expm(-Ac s) B = V diag(e^{-lam s}) V^-1 B.
        right = V @ (np.exp(-lam * s)[:, None] * b)
        return np.real(left @ right.T)
    W, _ = quad_vec(integrand, 0.0, t_F, epsabs=1e-13, epsrel=1e-11)
    return W


@pytest.mark.parametrize("t_F", [0.5, 2.0, 3.0])
def test_gramian_against_quadrature(c: nominal.Chain, t_F: float) -> None:
    # Spec section 5 definition of W, integrated independently with the closed-form A_c.
    W = gramian_quad(t_F)
    np.testing.assert_allclose(nominal.gramian(c, t_F), W, rtol=1e-9, atol=1e-12 * np.max(np.abs(W)))


@pytest.mark.parametrize("xs0", [TABLE[0][0], TABLE[1][0], np.array([0.01, 0.2, -0.5])])
def test_delta0_against_independent_formula(c: nominal.Chain, xs0: np.ndarray) -> None:
    # Spec section 5: delta(0) = -W^-1 expm(A_c t_F) x_s(0), with the quadrature Gramian.
    W = gramian_quad(2.0)
    want = -np.linalg.solve(W, sla.expm(AC_CLOSED * 2.0) @ xs0)
    np.testing.assert_allclose(nominal.delta0(c, 2.0, xs0), want, rtol=1e-8)


@pytest.mark.parametrize("t_F", [0.05, 0.5, 1.0, 2.0, 3.0, 10.0])
def test_delta0_sx_against_delta0(c: nominal.Chain, t_F: float) -> None:
    tf = ca.SX.sym("t_F")
    x = ca.SX.sym("x", 3)
    f = ca.Function("d0", [tf, x], [plan.delta0_sx(c, tf, x)])
    for xs0 in (TABLE[0][0], TABLE[1][0], np.array([0.01, 0.2, -0.5])):
        got = np.asarray(f(t_F, xs0)).ravel()
        # The embedded (Taylor + squaring, symbolic QR) delta(0) equals the scipy expm/solve one to 1e-11.
        np.testing.assert_allclose(got, nominal.delta0(c, t_F, xs0), rtol=1e-11, atol=0)


def test_delta_transition(c: nominal.Chain) -> None:
    Ts = 1e-3
    E = nominal.delta_transition(c, Ts)
    # Spec section 7: delta_{k+1} = expm(-A_c^T Ts) delta_k, with the closed-form A_c.
    np.testing.assert_allclose(E, sla.expm(-AC_CLOSED.T * Ts), rtol=1e-12, atol=1e-15)
    # 2000 steps of 1 ms = the continuous flow over 2 s (ODE solution, independent of expm).
    sol = solve_ivp(lambda t, d: -AC_CLOSED.T @ d, (0, 2.0), [1.0, -0.5, 0.25], rtol=1e-12, atol=1e-14)
    d = np.array([1.0, -0.5, 0.25])
    for _ in range(2000):
        d = E @ d
    np.testing.assert_allclose(d, sol.y[:, -1], rtol=1e-9)
    for bad in (0.0, -1e-3, math.nan, math.inf):
        with pytest.raises(ValueError, match="Ts"):
            nominal.delta_transition(c, bad)


@pytest.mark.parametrize("t_F", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("xs0", [TABLE[0][0], TABLE[1][0]])
def test_nominal_loop_reaches_zero_at_t_f(c: nominal.Chain, t_F: float, xs0: np.ndarray) -> None:
    d0 = nominal.delta0(c, t_F, xs0)
    K = (B3.T @ M_CLOSED).ravel()

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        xs, delta = z[:3], z[3:]
        u_n = -K @ xs + delta[2]  # eq. (14), t <= t_F
        return np.concatenate([A3 @ xs + B3.ravel() * u_n, -AC_CLOSED.T @ delta])

    sol = solve_ivp(rhs, (0.0, t_F), np.concatenate([xs0, d0]), method="DOP853", rtol=1e-10, atol=1e-13)
    assert sol.success
    # Spec section 5: delta(0) is chosen so that x_s(t_F) = 0.
    assert np.linalg.norm(sol.y[:3, -1]) < 1e-6
    # ... and it is not trivially small before t_F.
    assert np.linalg.norm(sol.y[:3, len(sol.t) // 2]) > 1e-3


def test_nominal_control_expression(c: nominal.Chain) -> None:
    xs = np.array([0.01, -0.02, 0.3])
    delta = np.array([0.1, 0.2, 0.3])
    on = float(ca.evalf(nominal.nominal_control(c, ca.DM(xs), ca.DM(delta), True)))
    off = float(ca.evalf(nominal.nominal_control(c, ca.DM(xs), ca.DM(delta), False)))
    # Eq. (14): u_n = -B^T M x_s + B^T delta (t <= t_F), -B^T M x_s after; B^T M = [1, 1+sqrt2, 1+sqrt2].
    np.testing.assert_allclose(on, -(xs @ [1, 1 + SQ2, 1 + SQ2]) + 0.3, rtol=1e-14)
    np.testing.assert_allclose(off, -(xs @ [1, 1 + SQ2, 1 + SQ2]), rtol=1e-14)


@pytest.mark.parametrize("t_F", [0.0, -1.0, math.nan, math.inf])
def test_bad_t_f(c: nominal.Chain, t_F: float) -> None:
    with pytest.raises(ValueError, match="t_F"):
        nominal.delta0(c, t_F, TABLE[0][0])
    with pytest.raises(ValueError, match="t_F"):
        nominal.gramian(c, t_F)


@pytest.mark.parametrize("xs0", [[0.0, 1.0], [0.0, 1.0, 2.0, 3.0], [0.0, math.nan, 0.0], [math.inf, 0, 0], []])
def test_bad_x0(c: nominal.Chain, xs0: list[float]) -> None:
    with pytest.raises(ValueError, match="x0"):
        nominal.delta0(c, 2.0, np.array(xs0, dtype=float))


# --- command line ------------------------------------------------------------------------------


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "harness.design_cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)


@pytest.mark.parametrize("xs0,expected", TABLE)
def test_cli_delta0_json(xs0: np.ndarray, expected: np.ndarray) -> None:
    # The paper's table is the paper's design (Q = I): its profile (the default is the bench design).
    out = run_cli("--profile", "paper", "delta0", "--tf", "2", "--x0", *[repr(float(v)) for v in xs0], "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"delta0", "tf", "x0"}
    assert data["tf"] == 2.0
    assert data["x0"] == [float(v) for v in xs0]
    np.testing.assert_allclose(data["delta0"], expected, atol=5e-5, rtol=0)  # spec section 5 table


@pytest.mark.parametrize("t_F", [0.5, 1.0, 2.0, 3.0])
def test_delta0_sampled_reaches_zero_on_the_zoh_loop(t_F: float) -> None:
    # Independent check: step the ZOH-discretised chain (scipy expm of [[A, B], [0, 0]]) with the
    # held nominal law for N = t_F / Ts samples; x_s(N Ts) must vanish.
    import scipy.linalg as sla

    Ts = 1e-3
    c = nominal.chain(3)
    Z = sla.expm(np.block([[c.A, c.B], [np.zeros((1, 4))]]) * Ts)
    Ad, Bd = Z[:3, :3], Z[:3, 3]
    x = np.array([0.0, -0.04, 0.0])
    d = plan.delta0_sampled(c, t_F, x, Ts)
    E = sla.expm(-c.Ac.T * Ts)
    for _ in range(int(round(t_F / Ts))):
        u = float(-(c.B.T @ c.M @ x)[0] + d[2])
        x = Ad @ x + Bd * u
        d = E @ d
    # Rounding over N steps with |delta| up to ~1e2 gives ~1e-11; the continuous delta(0) misses by
    # ~1e-4 here (0.16 mm at t_F = 1 s), so 1e-9 still tells the two designs apart by 5 decades.
    np.testing.assert_allclose(x, 0.0, atol=1e-9)
