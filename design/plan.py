"""The sampled predefined-time plan: delta(0) for a run-time horizon, as the embedded init computes it.

The nominal loop of ``design.nominal`` ([1]_, [2]_) sampled under the zero-order hold at Ts, and the plan that
steers it to x_s = 0 exactly at sample N = round(t_F / Ts), written in delta(t_F) so that only
stable matrices are raised to powers (binary powering: fixed ops, no branches but if_else). The
arguments ``c``, ``t_F``, ``Ts`` and ``xs0`` mean what the module docstring of ``design.nominal``
says.

References
----------
.. [1] The paper, eq. (14); docs/specification.md, section 7 (sampled design).
.. [2] C. F. Van Loan, "Computing integrals involving the matrix exponential",
   IEEE TAC 23(3), 1978.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg as sla

from design.nominal import Chain, check_tf, van_loan

# Fixed scaling-and-squaring for the symbolic matrix exponential of the continuous design
# (Q = I): with ||H t_F|| / 2^SQUARINGS < 0.3 for t_F <= 10 s, a degree-TAYLOR series is
# accurate to double precision, and the same ops run every call (no branches).
SQUARINGS = 10
TAYLOR = 12


def sampled_loop(c: Chain, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sampled nominal loop (ZOH, Ts): (A_cl, G, S).

    x_{k+1} = A_cl x_k + G delta_k with A_cl = A_d - B_d B^T M, G = B_d B^T, and
    delta_{k+1} = S^{-1} delta_k, S = expm(A_c^T Ts) (stable; delta itself grows).

    Parameters
    ----------
    c, Ts
        Chain and sample period (module docstring); the hold is a ZOH over Ts.

    Returns
    -------
    A_cl : numpy.ndarray
        Sampled closed-loop matrix A_d - B_d B^T M (r x r).
    G : numpy.ndarray
        Input matrix of delta, B_d B^T (r x r).
    S : numpy.ndarray
        expm(A_c^T Ts) (r x r).
    """
    r = c.r
    Z = sla.expm(np.block([[c.A, c.B], [np.zeros((1, r + 1))]]) * Ts)
    Ad, Bd = Z[:r, :r], Z[:r, r:]
    return Ad - Bd @ c.B.T @ c.M, Bd @ c.B.T, sla.expm(c.Ac.T * Ts)


def plan_gain(c: Chain, t_F: float, Ts: float) -> np.ndarray:
    """The r x r matrix K with delta(0) = K x_s(0) for the sampled loop and horizon t_F.

    With N = round(t_F / Ts) and the plan written in delta_N = delta(t_F) (so delta(0) = S^N delta_N):

    .. math::

        x_N = A_{cl}^N x_0 + G_N \\delta_N, \\quad G_N = \\sum_{m=1}^{N} A_{cl}^{m-1} G S^m,
        \\quad \\delta(0) = -S^N G_N^{-1} A_{cl}^N x_0

    Every power is of a stable matrix, so this is well conditioned for any horizon; written
    in delta(0) directly (the Gramian of the unstable delta) it loses e^{2 abs(lambda) t_F}, which
    for poles near 10 1/s and t_F = 3 s is the whole double mantissa. The terms are built by
    binary powering (:func:`plan_terms`), as the embedded init does.

    Parameters
    ----------
    c, t_F, Ts : Chain, float, float
        The module docstring defines them; N = :func:`horizon_samples` (t_F, Ts).

    Returns
    -------
    numpy.ndarray
        K (r x r), delta(0) = K x_s(0).

    Raises
    ------
    ValueError
        From the check of t_F.
    """
    check_tf(t_F)
    Acl, G, S = sampled_loop(c, Ts)
    AN, SN, GN = plan_terms(Acl, G, S, int(horizon_samples(t_F, Ts)))
    return -SN @ np.linalg.solve(GN, AN)


def plan_terms(Acl: np.ndarray, G: np.ndarray, S: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_cl^N, S^N, G_N) by binary powering: G_{n1 + n2} = G_{n1} + A_cl^{n1} G_{n2} S^{n1}.

    Parameters
    ----------
    Acl, G, S : numpy.ndarray
        The sampled loop of :func:`sampled_loop` (r x r each).
    N : int
        Horizon [samples], N >= 0.

    Returns
    -------
    AN : numpy.ndarray
        A_cl^N (r x r).
    SN : numpy.ndarray
        S^N (r x r).
    GN : numpy.ndarray
        G_N = sum_{m=1}^{N} A_cl^{m-1} G S^m (r x r).
    """
    r = Acl.shape[0]
    A_pow, S_pow, G_pow = Acl, S, G @ S
    A_acc, S_acc, G_acc = np.eye(r), np.eye(r), np.zeros((r, r))
    while N:
        if N & 1:
            G_acc = G_acc + A_acc @ G_pow @ S_acc
            A_acc, S_acc = A_acc @ A_pow, S_acc @ S_pow
        N >>= 1
        if N:
            G_pow = G_pow + A_pow @ G_pow @ S_pow
            A_pow, S_pow = A_pow @ A_pow, S_pow @ S_pow
    return A_acc, S_acc, G_acc


def delta0_sampled(c: Chain, t_F: float, xs0: np.ndarray, Ts: float) -> np.ndarray:
    """delta(0) that steers the sampled (ZOH, Ts) loop to x_s = 0 at sample N = round(t_F / Ts).

    Parameters
    ----------
    c, t_F, xs0, Ts
        Meaning and units in the module docstring (as for :func:`plan_gain`, plus ``xs0``).

    Returns
    -------
    numpy.ndarray
        delta(0) = :func:`plan_gain` x_s(0) (units in the module docstring).

    Raises
    ------
    ValueError
        If t_F is out of range (see :func:`plan_gain`).
    """
    xs0 = np.asarray(xs0, dtype=float).reshape(-1)
    return plan_gain(c, t_F, Ts) @ xs0


def horizon_bits(t_F_max: float, Ts: float) -> int:
    """Bits of the largest horizon N the embedded init must represent.

    Parameters
    ----------
    t_F_max : float
        Largest predefined convergence time the init accepts [s].
    Ts : float
        Sample period [s].

    Returns
    -------
    int
        Bit length of N = :func:`horizon_samples` (t_F_max, Ts), at least 1.
    """
    return max(1, int(horizon_samples(t_F_max, Ts)).bit_length())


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
    """Samples of the plan N = max(1, round(t_F / Ts)): the sampled loop reaches x_s = 0 at sample N.

    Parameters
    ----------
    t_F : float or casadi.SX
        Predefined convergence time [s].
    Ts : float
        Sample period [s].

    Returns
    -------
    float or casadi.SX
        N [samples], integer-valued (a CasADi expression when t_F is one).
    """
    if isinstance(t_F, ca.SX):
        return ca.fmax(1.0, ca.floor(t_F / Ts + 0.5))
    return float(max(1, int(np.floor(t_F / Ts + 0.5))))


def delta0_sx(c: Chain, t_F: ca.SX, xs0: ca.SX, Ts: float | None = None, t_F_max: float = 10.0) -> ca.SX:
    """delta(0) as a CasADi expression in t_F and x_s(0), for the embedded init.

    Continuous design (Van Loan) when ``Ts`` is None, else the sampled design of
    :func:`plan_gain`, evaluated for a run-time N by binary powering: A_cl^N, S^N and
    G_N are built from their values at N = 2^i, one bit of N per stage (fixed ops, no
    branches but if_else, ``horizon_bits(t_F_max, Ts)`` stages), with
    G_{n1 + n2} = G_{n1} + A_cl^{n1} G_{n2} S^{n1}. A 3x3 solve by CasADi's symbolic QR,
    heap-free in C.

    Parameters
    ----------
    c : Chain
        As in the module docstring.
    t_F, xs0 : casadi.SX
        Symbolic convergence time [s] and x_s(0) (module docstring).
    Ts : float, optional
        Sample period [s]; None for the continuous design.
    t_F_max : float, optional
        Largest t_F the expression must cover [s] (sizes the binary powering); default 10 s.

    Returns
    -------
    casadi.SX
        delta(0) (r x 1), of the design chosen by ``Ts`` (units in the module docstring).
    """
    r = c.r
    if Ts is None:
        E = _expm_sx(van_loan(c), t_F)
        W, Phi = E[:r, r:], E[:r, :r]
        return -ca.solve(W, ca.mtimes(Phi, xs0))
    Acl, G, S = sampled_loop(c, Ts)
    return plan_sx(ca.SX(ca.DM(Acl)), ca.SX(ca.DM(G @ S)), ca.SX(ca.DM(S)), horizon_samples(t_F, Ts),
                   horizon_bits(t_F_max, Ts), xs0)


def plan_sx(Acl: ca.SX, GS: ca.SX, S: ca.SX, N: ca.SX, n_bits: int, xs0: ca.SX) -> ca.SX:
    """delta(0) = -S^N G_N^{-1} A_cl^N x_s(0) of :func:`plan_gain` for a run-time horizon N.

    Parameters
    ----------
    Acl, GS, S : casadi.SX
        The sampled loop of :func:`sampled_loop` (3 x 3, dimensionless): A_cl, G S and S; symbols
        when the matrices are run-time parameters (``design.tunable``), constants otherwise.
    N : casadi.SX
        Horizon [samples], an integer value below 2^n_bits.
    n_bits : int
        Stages of the binary powering, ``horizon_bits(t_F_max, Ts)``.
    xs0 : casadi.SX
        x_s(0) = [sigma, sigma', sigma''] [m, m/s, m/s^2].

    Returns
    -------
    casadi.SX
        delta(0) [m/s^3 and its integrals: m/s, m/s^2, m/s^3 per row of the chain].
    """
    r = Acl.shape[0]
    A_pow, S_pow, G_pow = Acl, S, GS  # n = 1
    A_acc, S_acc, G_acc = ca.SX.eye(r), ca.SX.eye(r), ca.SX.zeros(r, r)  # n = 0
    rest = N
    for i in range(n_bits):
        bit = rest - 2.0 * ca.floor(rest / 2.0)  # N's bit i, 0 or 1 (exact: N < 2^53)
        take = bit > 0.5
        G_acc = ca.if_else(take, G_acc + ca.mtimes([A_acc, G_pow, S_acc]), G_acc)
        A_acc = ca.if_else(take, ca.mtimes(A_acc, A_pow), A_acc)
        S_acc = ca.if_else(take, ca.mtimes(S_acc, S_pow), S_acc)
        rest = ca.floor(rest / 2.0)
        if i + 1 < n_bits:
            G_pow = G_pow + ca.mtimes([A_pow, G_pow, S_pow])
            A_pow, S_pow = ca.mtimes(A_pow, A_pow), ca.mtimes(S_pow, S_pow)
    return -ca.mtimes(S_acc, ca.solve(G_acc, ca.mtimes(A_acc, xs0)))
