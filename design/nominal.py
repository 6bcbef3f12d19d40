"""Nominal control with predefined convergence time, paper eq. (14).

On the chain of r integrators :math:`\\dot x_s = A x_s + B \\tilde u` [1]_:

.. math::

    u_n = -B^T M x_s + B^T \\delta(t) \\;(t \\le t_F), \\qquad u_n = -B^T M x_s \\;(t > t_F)

    0 = M A + A^T M - M B B^T M + Q, \\qquad \\dot\\delta = -A_c^T \\delta, \\quad A_c = A - B B^T M

    W(t_F) = \\int_0^{t_F} e^{A_c (t_F - s)} B B^T e^{-A_c^T s} ds, \\qquad
    \\delta(0) = -W(t_F)^{-1} e^{A_c t_F} x_s(0)

W is the upper-right block of :math:`\\exp(H t_F)`, :math:`H = [[A_c, B B^T], [0, -A_c^T]]`
(Van Loan [2]_): this continuous design reproduces the paper's table. The controller uses the
sampled design (:func:`design.plan.plan_gain`), which meets x_s = 0 exactly at sample N under
the zero-order hold and is written in delta(t_F), so that only stable matrices are raised to
powers.

The functions below share their arguments' meaning (their ``Parameters`` sections point here):

- ``c``: a :class:`Chain` from :func:`chain`, the integrator chain and its Riccati solution;
- ``t_F``: the predefined convergence time [s]; a function that checks it raises ValueError
  unless it is finite and positive;
- ``Ts``: the sample period [s] of the sampled design;
- ``xs0``: x_s(0) = [sigma, sigma', sigma''] (r,) [m, m/s, m/s^2].

delta(0), which several of them return, has r entries; B^T delta (its last) is in m/s^3.

References
----------
.. [1] The paper, eq. (14); docs/specification.md, section 5 (continuous
   design) and section 7 (sampled design).
.. [2] C. F. Van Loan, "Computing integrals involving the matrix exponential",
   IEEE TAC 23(3), 1978.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla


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
        """Length r of the chain (the relative degree, 3 for the actuator)."""
        return int(self.A.shape[0])


def chain(r: int, Q: np.ndarray | None = None) -> Chain:
    """Integrator chain of length r and the CARE solution for weight Q (R = 1).

    Parameters
    ----------
    r : int
        Length of the chain (the relative degree, 3 for the actuator, eq. (3)), r >= 1.
    Q : numpy.ndarray, optional
        Riccati state weight (r x r), symmetric positive definite; default the identity
        (the paper's Q = I).

    Returns
    -------
    Chain
        A, B of eq. (6) (r x r, r x 1), Q, the CARE solution M and A_c = A - B B^T M.

    Raises
    ------
    ValueError
        If r < 1, or Q is not a symmetric positive definite r x r matrix.

    References
    ----------
    .. [1] The paper, eq. (14); docs/specification.md, section 5.
    """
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


def check_tf(t_F: float) -> None:
    """Refuse a predefined convergence time that is not finite and positive.

    Parameters
    ----------
    t_F : float
        The predefined convergence time [s].

    Raises
    ------
    ValueError
        Naming t_F, its value and the allowed range t_F > 0.
    """
    if not np.isfinite(t_F) or t_F <= 0:
        raise ValueError(f"t_F = {t_F!r} s: allowed range is t_F > 0")


def van_loan(c: Chain) -> np.ndarray:
    """The 2r x 2r matrix H whose exponential holds e^{A_c t} and W(t).

    Parameters
    ----------
    c : Chain
        The chain (module docstring).

    Returns
    -------
    numpy.ndarray
        H = [[A_c, B B^T], [0, -A_c^T]] (2r x 2r), to be multiplied by a time t [s] (Van Loan [2]).
    """
    r = c.r
    H = np.zeros((2 * r, 2 * r))
    H[:r, :r] = c.Ac
    H[:r, r:] = c.B @ c.B.T
    H[r:, r:] = -c.Ac.T
    return H


def gramian(c: Chain, t_F: float) -> np.ndarray:
    """W(t_F) of the module docstring.

    Parameters
    ----------
    c, t_F : Chain, float
        Chain and convergence time, as defined in the module docstring.

    Returns
    -------
    numpy.ndarray
        The Gramian W(t_F) (r x r), the upper-right block of expm(H t_F) (:func:`van_loan`).

    Raises
    ------
    ValueError
        For a bad t_F.
    """
    check_tf(t_F)
    E = sla.expm(van_loan(c) * t_F)
    return E[: c.r, c.r :]


def delta0(c: Chain, t_F: float, xs0: np.ndarray) -> np.ndarray:
    """delta(0) that steers x_s(0) to x_s(t_F) = 0 under the nominal law.

    Continuous design: delta(0) = -W(t_F)^{-1} expm(A_c t_F) x_s(0).

    Parameters
    ----------
    c, t_F, xs0
        The chain, the convergence time and the initial sliding state (see the module docstring).

    Returns
    -------
    numpy.ndarray
        delta(0) of the continuous design (section 5 of the spec).

    Raises
    ------
    ValueError
        If t_F is not finite and positive, or xs0 is not r finite numbers.
    """
    check_tf(t_F)
    xs0 = np.asarray(xs0, dtype=float).reshape(-1)
    if xs0.shape != (c.r,) or not np.all(np.isfinite(xs0)):
        raise ValueError(f"x0 = {xs0.tolist()}: expected {c.r} finite numbers")
    E = sla.expm(van_loan(c) * t_F)
    W, Phi = E[: c.r, c.r :], E[: c.r, : c.r]
    return -np.linalg.solve(W, Phi @ xs0)


def delta_transition(c: Chain, Ts: float) -> np.ndarray:
    """Exact discrete update delta_{k+1} = expm(-A_c^T Ts) delta_k.

    Parameters
    ----------
    c, Ts : Chain, float
        See the module docstring for both.

    Returns
    -------
    numpy.ndarray
        expm(-A_c^T Ts) (r x r), dimensionless (unstable: delta grows).

    Raises
    ------
    ValueError
        If Ts is not finite and positive.
    """
    if not np.isfinite(Ts) or Ts <= 0:
        raise ValueError(f"Ts = {Ts!r} s: allowed range is Ts > 0")
    return sla.expm(-c.Ac.T * Ts)


def nominal_control(c: Chain | ca.SX, xs: np.ndarray | ca.SX, delta: np.ndarray | ca.SX,
                    active: bool | ca.SX) -> ca.SX:
    """u_n = -B^T M x_s + B^T delta while active (t <= t_F), else -B^T M x_s (eq. (14)).

    Parameters
    ----------
    c : Chain or casadi.SX
        The chain, or its feedback gain B^T M (1 x 3 or 3 x 1) [1/s^3, 1/s^2, 1/s] as a
        run-time parameter (``design.tunable``). B = e_3: B^T delta is delta's last entry.
    xs : numpy.ndarray or casadi.SX
        x_s = [sigma, sigma', sigma''] [m, m/s, m/s^2].
    delta : numpy.ndarray or casadi.SX
        The plan's delta at this sample (its last entry in m/s^3).
    active : bool or casadi.SX
        Whether the plan still acts (sample k < N_F).

    Returns
    -------
    casadi.SX
        u_n [m/s^3].
    """
    K_fb = ca.DM(c.B.T @ c.M) if isinstance(c, Chain) else ca.reshape(c, 1, 3)
    fb = -ca.mtimes(K_fb, xs)
    return fb + ca.if_else(active, ca.mtimes(ca.DM([[0.0, 0.0, 1.0]]), delta), 0)
