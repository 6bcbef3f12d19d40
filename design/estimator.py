"""State estimators of the embedded step: what the law sees of y, y', y'' from the bench's sensors.

The bench measures the position y and the chamber pressures; the law needs
:math:`x_s = [\\sigma, \\dot\\sigma, \\ddot\\sigma]` and so y' and y''. Three choices, named
by ``[estimator] kind`` in the parameter file:

``measured``
    v and a come from sensors (an accelerometer); no estimator state.
``levant``
    The paper's route (spec section 8): Levant's robust exact differentiator of order 2
    on y, in the homogeneous discretisation of Levant and Livne (2018), which adds the
    Taylor terms of the chain so that the discrete differentiator keeps the continuous
    one's accuracy asymptotics (:math:`|z_i - y^{(i)}| = O(L \\tau^{3-i})` without noise):

    .. math::

        z_0^+ &= z_0 + T_s z_1 + \\tfrac{T_s^2}{2} z_2 - T_s \\lambda_2 L^{1/3} |e|^{2/3} \\operatorname{sign} e \\\\
        z_1^+ &= z_1 + T_s z_2 - T_s \\lambda_1 L^{2/3} |e|^{1/3} \\operatorname{sign} e \\\\
        z_2^+ &= z_2 - T_s \\lambda_0 L \\operatorname{sign} e, \\qquad e = z_0 - y

    with :math:`(\\lambda_2, \\lambda_1, \\lambda_0) = (2, 2.12, 1.1)` (spec section 8). It
    needs no model and uses no pressure; its accuracy under noise of size
    :math:`\\varepsilon` is :math:`O(L^{i/3} \\varepsilon^{(3-i)/3})` on :math:`y^{(i)}`.
``eso``
    A model-based extended-state observer in the normal-form coordinates: the chain
    :math:`[y, v, a, w, \\dot w]` with the known part of the jerk
    :math:`j = \\Psi(x, a) + \\Phi u` from the Lie engine (pressures measured, the
    piston force known) and the unknown part :math:`w = \\Lambda` (F_ext and model error)
    as an extended state with its rate:

    .. math::

        \\dot y = v, \\quad \\dot v = a, \\quad \\dot a = j + w, \\quad
        \\dot w = \\dot w, \\quad \\ddot w = \\eta

    The rate state matters: with w as a random walk, the ramp of
    :math:`\\Lambda = -\\dot F_{ext}/M` leaves a lag of ~3e-3 m/s^2 in the estimate of a,
    which the nominal feedback turns into tenths of a millimetre; with the rate it is ~1e-4.
    Noise model (the steady-state Kalman gain is designed for it): :math:`\\eta` white with
    intensity ``q_w`` [(m/s^5)^2/Hz], plus white jerk noise of intensity ``q_j``
    [(m/s^3)^2/Hz] for the pressure noise entering j; y measured with white noise of
    variance :math:`\\sigma_y^2 + q_y^2/12` (noise plus quantisation). Discretised exactly
    under the sample-and-hold of j (Van Loan).

Each estimator is split as the step runs it: ``correct`` at the sample (the measurement
enters, the law reads the result), ``propagate`` after the law (u is known).

References
----------
A. Levant, M. Livne, "Globally convergent differentiators with variable gains",
Int. J. Control 91(9), 2018 (discrete homogeneous differentiator).
J. Han, "From PID to active disturbance rejection control", IEEE TIE 56(3), 2009 (ESO).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from design.params import Estimator

SM_FLOOR = 0.5  # 1: floor of 1 - c^T B_d in the implicit known-jerk update

KINDS = ("measured", "levant", "eso")
LEVANT_LAMBDA = (2.0, 2.12, 1.1)  # lambda_2, lambda_1, lambda_0 of spec section 8 (order 2)
N_STATE = 5  # estimator block of the controller state: y_hat, v_hat, a_hat, w_hat, dw_hat (prior for the sample)


@dataclass(frozen=True)
class Estimate:
    """The estimator's output at a sample: y [m], v [m/s], a [m/s^2], w [m/s^3], dw [m/s^4] (0 if not estimated)."""

    y: ca.SX
    v: ca.SX
    a: ca.SX
    w: ca.SX
    dw: ca.SX

    def vector(self) -> ca.SX:
        """The estimate as one column, in the order of the estimator state.

        Returns
        -------
        casadi.SX
            [y, v, a, w, dw] (5 x 1) [m, m/s, m/s^2, m/s^3, m/s^4].
        """
        return ca.vertcat(self.y, self.v, self.a, self.w, self.dw)


def chain_matrices(Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact sample-and-hold discretisation of the chain [y, v, a, w, dw] with input j on a'.

    Parameters
    ----------
    Ts : float
        Sample period [s].

    Returns
    -------
    Ad : numpy.ndarray
        State transition matrix expm(A Ts) (5 x 5) of the integrator chain (entries Ts^k / k!).
    Bd : numpy.ndarray
        Input matrix (5 x 1) of the jerk j [m/s^3] held over the sample (zero-order hold).

    References
    ----------
    .. [1] C. F. Van Loan, "Computing integrals involving the matrix exponential",
       IEEE TAC 23(3), 1978 (the augmented-matrix exponential).
    """
    n = N_STATE
    Ac = np.diag(np.ones(n - 1), k=1)
    Bc = np.zeros((n, 1))
    Bc[2, 0] = 1.0
    Z = sla.expm(np.block([[Ac, Bc], [np.zeros((1, n + 1))]]) * Ts)
    return Z[:n, :n], Z[:n, n:]


def eso_gain(est: Estimator, Ts: float) -> np.ndarray:
    """Steady-state Kalman gain K (5,) of the ESO for its stated noise model (filter form: x += K e).

    Process noise covariance by Van Loan's method from the continuous intensities q_j (on a')
    and q_w (on w''); measurement noise variance sigma_y^2 + q_y^2 / 12. The Riccati equation
    is solved in the scaled coordinates x_i Ts^i / sqrt(R), where its entries are O(1): in SI
    units they span 30 decades and the solver loses its accuracy.

    Parameters
    ----------
    est : Estimator
        The estimator's settings (``[estimator]``): q_j [(m/s^3)^2/Hz], q_w [(m/s^5)^2/Hz],
        sigma_y [m] and q_y [m] are read.
    Ts : float
        Sample period [s].

    Returns
    -------
    numpy.ndarray
        The gain K (5,) on the innovation y - y_hat [m], one entry per state
        [1, 1/s, 1/s^2, 1/s^3, 1/s^4].

    Raises
    ------
    ValueError
        If the measurement noise variance sigma_y^2 + q_y^2 / 12 is not positive.

    References
    ----------
    .. [1] C. F. Van Loan, "Computing integrals involving the matrix exponential",
       IEEE TAC 23(3), 1978.
    .. [2] J. Han, "From PID to active disturbance rejection control", IEEE TIE 56(3), 2009 (ESO).
    """
    n = N_STATE
    Ad, _ = chain_matrices(Ts)
    Ac = np.diag(np.ones(n - 1), k=1)
    Qc = np.zeros((n, n))
    Qc[2, 2], Qc[4, 4] = est.q_j, est.q_w
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -Ac
    M[:n, n:] = Qc
    M[n:, n:] = Ac.T
    E = sla.expm(M * Ts)
    Qd = E[n:, n:].T @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    R = est.sigma_y**2 + est.q_y**2 / 12.0
    if not R > 0:
        raise ValueError(f"estimator.sigma_y = {est.sigma_y!r} m, estimator.q_y = {est.q_y!r} m: "
                         "the ESO needs a position noise model, sigma_y > 0 or q_y > 0")
    T = np.diag(Ts ** np.arange(n)) / np.sqrt(R)
    Ti = np.linalg.inv(T)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    As, Qs, Cs = T @ Ad @ Ti, T @ Qd @ T.T, C @ Ti / np.sqrt(R)  # innovation in units of sqrt(R)
    Ps = sla.solve_discrete_are(As.T, Cs.T, Qs, np.eye(1))  # a-priori covariance, scaled
    Ks = Ps @ Cs.T @ np.linalg.inv(Cs @ Ps @ Cs.T + np.eye(1))
    return (Ti @ Ks).ravel() / np.sqrt(R)


def eso_poles(est: Estimator, Ts: float) -> np.ndarray:
    """Poles of the ESO's error dynamics as continuous-time equivalents log(z)/Ts [1/s].

    Parameters
    ----------
    est : Estimator
        The estimator's settings (``[estimator]``), as for :func:`eso_gain`.
    Ts : float
        Sample period [s].

    Returns
    -------
    numpy.ndarray
        The 5 poles log(z_i) / Ts [1/s] (complex), z_i the eigenvalues of (I - K C) A_d.

    Raises
    ------
    ValueError
        If the position noise model is empty (from :func:`eso_gain`).
    """
    n = N_STATE
    Ad, _ = chain_matrices(Ts)
    K = eso_gain(est, Ts).reshape(n, 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    z = np.linalg.eigvals((np.eye(n) - K @ C) @ Ad)
    return np.log(z.astype(complex)) / Ts


def initial(kind: str, y: ca.SX) -> ca.SX:
    """Estimator block at init: position from the first sample, at rest, no disturbance.

    Parameters
    ----------
    kind : str
        "measured", "levant" or "eso" (the same block for each: the caller overrides v, a
        when they are measured).
    y : casadi.SX
        First measured position [m].

    Returns
    -------
    casadi.SX
        The prior [y, 0, 0, 0, 0] (5 x 1) [m, m/s, m/s^2, m/s^3, m/s^4].
    """
    return ca.vertcat(y, 0.0, 0.0, 0.0, 0.0)


def correct(kind: str, est: Estimator, Ts: float, xe: ca.SX, y: ca.SX, v_meas: ca.SX, a_meas: ca.SX,
            gain: ca.SX | None = None) -> Estimate:
    """The estimate at the sample from the prior ``xe`` and the measured y (and v, a if measured).

    Parameters
    ----------
    kind : str
        "measured", "levant" or "eso".
    est : Estimator
        The estimator's settings (``[estimator]``).
    Ts : float
        Sample period [s].
    xe : casadi.SX
        The prior [y, v, a, w, dw] [m, m/s, m/s^2, m/s^3, m/s^4].
    y, v_meas, a_meas : casadi.SX
        Measured position [m], velocity [m/s] and acceleration [m/s^2] (the last two read by
        "measured" only).
    gain : casadi.SX, optional
        The ESO's gain (5) [1, 1/s, 1/s^2, 1/s^3, 1/s^4] as a run-time parameter
        (``design.tunable``); default: :func:`eso_gain` of ``est``, baked in.

    Returns
    -------
    Estimate
        The estimate at the sample.

    Raises
    ------
    ValueError
        If ``kind`` is not one of :data:`KINDS`.
    """
    if kind == "measured":
        return Estimate(y=y, v=v_meas, a=a_meas, w=ca.SX(0), dw=ca.SX(0))
    if kind == "levant":
        # z is the differentiator's estimate at this sample from the samples before it; the
        # position itself is measured, so the law uses y and the derivatives z1, z2.
        return Estimate(y=y, v=xe[1], a=xe[2], w=ca.SX(0), dw=ca.SX(0))
    if kind == "eso":
        K = ca.SX(ca.DM(eso_gain(est, Ts))) if gain is None else gain
        innov = y - xe[0]
        c = [xe[i] + K[i] * innov for i in range(N_STATE)]
        return Estimate(y=c[0], v=c[1], a=c[2], w=c[3], dw=c[4])
    raise ValueError(f"estimator.kind = {kind!r}: allowed values are {list(KINDS)}")


def propagate(kind: str, est: Estimator, Ts: float, xe: ca.SX, y: ca.SX, e: Estimate, jerk: ca.SX,
              jerk_grad: ca.SX | None = None) -> ca.SX:
    """The prior for the next sample, given the known jerk ``jerk`` [m/s^3] at the estimate.

    ``jerk_grad`` (1 x 3) is its sensitivity to the estimated y, v, a. The ESO takes that part
    implicitly, at the prior it predicts: holding it explicitly over the sample integrates the
    pneumatic spring (-k S^2 / M (p_P/V_P + p_N/V_N) v, up to 3e5 1/s^2 near the end of the
    stroke) by forward Euler, and the estimator loop's spectral radius reached 1.04 there
    (it diverged with u saturated on an end stop). With c the sensitivity, padded to the chain,

    .. math:: x^-_{k+1} = A_d \\hat x_k + B_d (j_k - c^T \\hat x_k + c^T x^-_{k+1}),

    solved by Sherman-Morrison; 1 - c^T B_d >= 1 because the spring and the damping terms
    have c_v, c_a <= 0 (the y term, through the volumes, is O(1e-4) at 1 ms). On the falling
    branch of a Stribeck friction c_a > 0; the denominator is floored at :data:`SM_FLOOR`.

    Parameters
    ----------
    kind : str
        "measured", "levant" or "eso".
    est : Estimator
        The estimator's settings (``[estimator]``); "levant" reads L [m/s^3].
    Ts : float
        Sample period [s].
    xe : casadi.SX
        The prior of this sample [y, v, a, w, dw] [m, m/s, m/s^2, m/s^3, m/s^4].
    y : casadi.SX
        Measured position [m] (the differentiator's input; "levant" only).
    e : Estimate
        The estimate at this sample (:func:`correct`).
    jerk : casadi.SX
        Known part of the jerk j = Psi + Phi u at the estimate [m/s^3] ("eso" only).
    jerk_grad : casadi.SX, optional
        Sensitivity of ``jerk`` to the estimated y, v, a (1 x 3) [1/s^3, 1/s^2, 1/s];
        None: held explicitly over the sample ("eso" only).

    Returns
    -------
    casadi.SX
        The prior for the next sample [y, v, a, w, dw] (5 x 1) [m, m/s, m/s^2, m/s^3, m/s^4]
        (w, dw are 0 except for the ESO).

    Raises
    ------
    ValueError
        If ``kind`` is not one of :data:`KINDS`.

    References
    ----------
    .. [1] A. Levant, M. Livne, "Globally convergent differentiators with variable gains",
       Int. J. Control 91(9), 2018 ("levant").
    .. [2] docs/specification.md, section 8 (the order-2 differentiator and its
       gains lambda = (2, 2.12, 1.1)).
    """
    if kind == "measured":
        return ca.vertcat(e.y, e.v, e.a, 0.0, 0.0)
    if kind == "levant":
        l2, l1, l0 = LEVANT_LAMBDA
        L = est.L
        err = xe[0] - y
        se = ca.sign(err)
        ae = ca.fabs(err)
        # |e|^(1/3) once, squared for |e|^(2/3): finite and 0 at e = 0 (a positive exponent).
        r1 = ae ** (1.0 / 3.0)
        z0 = xe[0] + Ts * xe[1] + 0.5 * Ts * Ts * xe[2] - Ts * l2 * L ** (1.0 / 3.0) * r1 * r1 * se
        z1 = xe[1] + Ts * xe[2] - Ts * l1 * L ** (2.0 / 3.0) * r1 * se
        z2 = xe[2] - Ts * l0 * L * se
        return ca.vertcat(z0, z1, z2, 0.0, 0.0)
    if kind == "eso":
        Ad, Bd = chain_matrices(Ts)
        x = e.vector()
        if jerk_grad is None:
            return ca.mtimes(ca.DM(Ad), x) + ca.DM(Bd) * jerk
        c = ca.horzcat(ca.reshape(jerk_grad, 1, 3), ca.SX.zeros(1, N_STATE - 3))
        z = ca.mtimes(ca.DM(Ad), x) + ca.DM(Bd) * (jerk - ca.mtimes(c, x))
        # Stribeck friction has a falling branch (c_a > 0): keep the denominator away from 0 there.
        return z + ca.DM(Bd) * (ca.mtimes(c, z) / ca.fmax(1.0 - ca.mtimes(c, ca.DM(Bd)), SM_FLOOR))
    raise ValueError(f"estimator.kind = {kind!r}: allowed values are {list(KINDS)}")
