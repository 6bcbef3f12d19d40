"""Nominal control with predefined convergence time, paper eq. (14).

On the chain of r integrators :math:`\\dot x_s = A x_s + B \\tilde u`:

.. math::

    u_n = -B^T M x_s + B^T \\delta(t) \\;(t \\le t_F), \\qquad u_n = -B^T M x_s \\;(t > t_F)

    0 = M A + A^T M - M B B^T M + Q, \\qquad \\dot\\delta = -A_c^T \\delta, \\quad A_c = A - B B^T M

    W(t_F) = \\int_0^{t_F} e^{A_c (t_F - s)} B B^T e^{-A_c^T s} ds, \\qquad
    \\delta(0) = -W(t_F)^{-1} e^{A_c t_F} x_s(0)

W is the upper-right block of :math:`\\exp(H t_F)`, :math:`H = [[A_c, B B^T], [0, -A_c^T]]`
(Van Loan), which is how both the numeric and the symbolic (embedded) versions compute it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

# Fixed scaling-and-squaring for the symbolic matrix exponential: with
# ||H t_F|| / 2^SQUARINGS < 0.3 for t_F <= 10 s, a degree-TAYLOR series is
# accurate to double precision, and the same ops run every call (no branches).
SQUARINGS = 10
TAYLOR = 12


@dataclass(frozen=True)
class Chain:
    """Chain of r integrators with its Riccati solution.

    Attributes: ``A, B`` (r x r, r x 1), ``M`` (Riccati solution), ``Ac = A - B B^T M``.
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    M: np.ndarray
    Ac: np.ndarray

    @property
    def r(self) -> int:
        return int(self.A.shape[0])


def chain(r: int, Q: np.ndarray | None = None) -> Chain:
    """Integrator chain of length r and the CARE solution for weight Q (R = 1)."""
    if r < 1:
        raise ValueError(f"r = {r}: allowed range is r >= 1")
    A = np.eye(r, k=1)
    B = np.zeros((r, 1))
    B[-1, 0] = 1.0
    Q = np.eye(r) if Q is None else np.asarray(Q, dtype=float)
    if Q.shape != (r, r) or not np.allclose(Q, Q.T) or np.min(np.linalg.eigvalsh(Q)) <= 0:
        raise ValueError(f"Q = {Q.tolist()}: must be a symmetric positive definite {r}x{r} matrix")
    M = sla.solve_continuous_are(A, B, Q, np.eye(1))
    M = 0.5 * (M + M.T)
    return Chain(A=A, B=B, Q=Q, M=M, Ac=A - B @ B.T @ M)


def _check_tf(t_F: float) -> None:
    if not np.isfinite(t_F) or t_F <= 0:
        raise ValueError(f"t_F = {t_F!r} s: allowed range is t_F > 0")


def van_loan(c: Chain) -> np.ndarray:
    """The 2r x 2r matrix H whose exponential holds e^{A_c t} and W(t)."""
    r = c.r
    H = np.zeros((2 * r, 2 * r))
    H[:r, :r] = c.Ac
    H[:r, r:] = c.B @ c.B.T
    H[r:, r:] = -c.Ac.T
    return H


def gramian(c: Chain, t_F: float) -> np.ndarray:
    """W(t_F) of the module docstring."""
    _check_tf(t_F)
    E = sla.expm(van_loan(c) * t_F)
    return E[: c.r, c.r :]


def delta0(c: Chain, t_F: float, xs0: np.ndarray) -> np.ndarray:
    """delta(0) that steers x_s(0) to x_s(t_F) = 0 under the nominal law."""
    _check_tf(t_F)
    xs0 = np.asarray(xs0, dtype=float).reshape(-1)
    if xs0.shape != (c.r,) or not np.all(np.isfinite(xs0)):
        raise ValueError(f"x0 = {xs0.tolist()}: expected {c.r} finite numbers")
    E = sla.expm(van_loan(c) * t_F)
    W, Phi = E[: c.r, c.r :], E[: c.r, : c.r]
    return -np.linalg.solve(W, Phi @ xs0)


def delta_transition(c: Chain, Ts: float) -> np.ndarray:
    """Exact discrete update delta_{k+1} = expm(-A_c^T Ts) delta_k."""
    if not np.isfinite(Ts) or Ts <= 0:
        raise ValueError(f"Ts = {Ts!r} s: allowed range is Ts > 0")
    return sla.expm(-c.Ac.T * Ts)


def sampled_generator(c: Chain, Ts: float) -> np.ndarray:
    """Generator H_d of the sampled nominal loop: one sample of [x_s; delta] is expm(H_d Ts).

    The loop holds u_n over each sample (ZOH): x_{k+1} = (A_d - B_d B^T M) x_k + B_d B^T delta_k,
    delta_{k+1} = expm(-A_c^T Ts) delta_k. Its N-step map is expm(H_d N Ts), which the
    embedded init evaluates for a run-time t_F exactly as it would the continuous one.
    """
    r = c.r
    Z = sla.expm(np.block([[c.A, c.B], [np.zeros((1, r + 1))]]) * Ts)
    Ad, Bd = Z[:r, :r], Z[:r, r:]
    F = np.zeros((2 * r, 2 * r))
    F[:r, :r] = Ad - Bd @ c.B.T @ c.M
    F[:r, r:] = Bd @ c.B.T
    F[r:, r:] = delta_transition(c, Ts)
    Hd = sla.logm(F)
    if np.max(np.abs(Hd.imag)) > 1e-12:
        raise ValueError(f"Ts = {Ts!r} s: the sampled nominal loop has no real logarithm")
    return np.real(Hd) / Ts


def plan_gain(c: Chain, t_F: float, Ts: float) -> np.ndarray:
    """The r x r matrix K with delta(0) = K x_s(0) for the sampled loop and horizon t_F."""
    _check_tf(t_F)
    N = horizon_samples(t_F, Ts)
    G = sla.expm(sampled_generator(c, Ts) * (N * Ts))
    return -np.linalg.solve(G[: c.r, c.r :], G[: c.r, : c.r])


def delta0_sampled(c: Chain, t_F: float, xs0: np.ndarray, Ts: float) -> np.ndarray:
    """delta(0) that steers the sampled (ZOH, Ts) loop to x_s = 0 at sample N = round(t_F / Ts)."""
    xs0 = np.asarray(xs0, dtype=float).reshape(-1)
    return plan_gain(c, t_F, Ts) @ xs0


def _expm_sx(H: np.ndarray, t: ca.SX) -> ca.SX:
    """exp(H t) by Taylor series of degree TAYLOR after SQUARINGS halvings (fixed ops, no branches)."""
    n = H.shape[0]
    X = ca.SX(H) * (t / 2.0**SQUARINGS)
    E = ca.SX.eye(n)
    term = ca.SX.eye(n)
    for k in range(1, TAYLOR + 1):
        term = ca.mtimes(term, X) / k
        E = E + term
    for _ in range(SQUARINGS):
        E = ca.mtimes(E, E)
    return E


def horizon_samples(t_F: float | ca.SX, Ts: float) -> float | ca.SX:
    """Samples of the plan N = max(1, round(t_F / Ts)): the sampled loop reaches x_s = 0 at sample N."""
    if isinstance(t_F, ca.SX):
        return ca.fmax(1.0, ca.floor(t_F / Ts + 0.5))
    return float(max(1, int(np.floor(t_F / Ts + 0.5))))


def delta0_sx(c: Chain, t_F: ca.SX, xs0: ca.SX, Ts: float | None = None) -> ca.SX:
    """delta(0) as a CasADi expression in t_F and x_s(0), for the embedded init.

    Continuous design (Van Loan) when ``Ts`` is None, else the sampled design of
    :func:`delta0_sampled`; a 3x3 solve by CasADi's symbolic QR, heap-free in C.
    """
    r = c.r
    if Ts is None:
        E = _expm_sx(van_loan(c), t_F)
    else:
        N = horizon_samples(t_F, Ts)
        E = _expm_sx(sampled_generator(c, Ts), N * Ts)
    W, Phi = E[:r, r:], E[:r, :r]
    return -ca.solve(W, ca.mtimes(Phi, xs0))


def nominal_control(c: Chain, xs: np.ndarray | ca.SX, delta: np.ndarray | ca.SX, active: bool | ca.SX) -> ca.SX:
    """u_n = -B^T M x_s + B^T delta while active (t <= t_F), else -B^T M x_s."""
    fb = -ca.mtimes(ca.DM(c.B.T @ c.M), xs)
    return fb + ca.if_else(active, ca.mtimes(ca.DM(c.B.T), delta), 0)
