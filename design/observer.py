"""Super-twisting disturbance observer, paper eqs. (8)-(13), (15).

With s = G x_s = sigma'' (G = B^T, G B = 1, G A x_s = 0 on the triple integrator):

.. math::

    \\dot{\\hat s} = \\tilde u + z, \\quad e = s - \\hat s, \\quad
    z = k_1 |e|^{1/2} \\operatorname{sign} e + v_1, \\quad \\dot v_1 = k_2 \\operatorname{sign} e

Gain condition, eq. (13), in the reading this project uses:
:math:`k_2 > \\rho,\\; k_1 > 1.4 \\sqrt{k_2 + \\rho}` with :math:`\\rho = \\max|G B \\dot\\Lambda|`
(the OCR's parenthesisation is garbled). This reading is the dimensionally
consistent one: k1^2, k2 and rho are all in m/s^4, whereas "1.4 sqrt(k2) + rho"
adds m^(1/2)/s^2 to m/s^4.

Discretisation at Ts: ``implicit`` is the implicit Euler of the correction
(Brogliato, Polyakov, Efimov), solved in closed form; it has no numerical
chattering for any gains. ``explicit`` is forward Euler, kept to show what the
paper's gains do with it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class GainCheck:
    """Outcome of the gain condition (13) for gains k1, k2 and bound rho.

    Attributes
    ----------
    k1 : float
        Gain k1, (m/s^3)/(m/s^2)^(1/2) (so that k1^2 is in m/s^4).
    k2 : float
        Gain k2, m/s^4.
    rho : float
        Bound on abs(G B Lambda'), m/s^4.
    k2_ok, k1_ok : bool
        k2 > rho; k1 > 1.4 sqrt(k2 + rho).
    k1_required : float
        1.4 sqrt(k2 + rho), in the unit of k1.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """

    k1: float
    k2: float
    rho: float
    k2_ok: bool
    k1_ok: bool
    k1_required: float

    @property
    def ok(self) -> bool:
        """Both parts of eq. (13) hold."""
        return self.k1_ok and self.k2_ok

    def message(self) -> str:
        """One line naming the gains, rho [m/s^4] and which part of eq. (13) holds or fails.

        Returns
        -------
        str
            E.g. "super-twisting gains k1 = 700, k2 = 1000 against rho = 1100 m/s^4: k2 > rho FAILS; ...",
            with k1 in (m/s^3)/(m/s^2)^(1/2) and k2 in m/s^4.

        References
        ----------
        .. [1] The paper, eq. (13); docs/specification.md, section 6.
        """
        return (f"super-twisting gains k1 = {self.k1:g}, k2 = {self.k2:g} against rho = {self.rho:g} m/s^4: "
                f"k2 > rho {'holds' if self.k2_ok else 'FAILS'}; k1 > 1.4 sqrt(k2 + rho) = {self.k1_required:.4g} "
                f"{'holds' if self.k1_ok else 'FAILS'}")


def check_gains(k1: float, k2: float, rho: float) -> GainCheck:
    """Check eq. (13), reading ``k2 > rho, k1 > 1.4 sqrt(k2 + rho)``.

    Parameters
    ----------
    k1 : float
        Gain k1, (m/s^3)/(m/s^2)^(1/2), >= 0.
    k2 : float
        Gain k2, m/s^4, >= 0.
    rho : float
        Bound on abs(G B Lambda'), m/s^4, >= 0.

    Returns
    -------
    GainCheck
        Which part of eq. (13) holds, with the required k1 in (m/s^3)/(m/s^2)^(1/2).

    Raises
    ------
    ValueError
        For a negative or non-finite argument.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """
    for name, v in (("k1", k1), ("k2", k2), ("rho", rho)):
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} = {v!r}: allowed range is [0, inf)")
    req = 1.4 * math.sqrt(k2 + rho)
    return GainCheck(k1=k1, k2=k2, rho=rho, k2_ok=k2 > rho, k1_ok=k1 > req, k1_required=req)


class GainConditionWarning(UserWarning):
    """The configured gains violate eq. (13) for the configured rho.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """


def enforce_gains(k1: float, k2: float, rho: float, strict: bool = False) -> GainCheck:
    """Warn (or raise ValueError in strict mode) when eq. (13) fails.

    Parameters
    ----------
    k1, k2, rho : float
        As for :func:`check_gains`: (m/s^3)/(m/s^2)^(1/2), m/s^4, m/s^4.
    strict : bool
        Raise instead of warning.

    Returns
    -------
    GainCheck

    Raises
    ------
    ValueError
        In strict mode when eq. (13) fails, and as :func:`check_gains`.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """
    chk = check_gains(k1, k2, rho)
    if not chk.ok:
        if strict:
            raise ValueError(chk.message())
        warnings.warn(chk.message(), GainConditionWarning, stacklevel=2)
    return chk


def design_gains(rho: float, margin: float = 1.5) -> tuple[float, float]:
    """Gains from a bound rho by Levant's rule with L = margin * rho.

    k1 = 1.5 sqrt(L), k2 = 1.1 L. With margin >= 1 this meets k2 > rho;
    raise margin when k1 must also meet eq. (13): 2.25 L > 1.96 (1.1 L + rho) needs L > 20.85 rho.

    Parameters
    ----------
    rho : float
        Bound on abs(G B Lambda'), m/s^4, > 0.
    margin : float
        L / rho, >= 1 (dimensionless).

    Returns
    -------
    k1, k2 : float
        1.5 sqrt(L) in (m/s^3)/(m/s^2)^(1/2) and 1.1 L in m/s^4.

    Raises
    ------
    ValueError
        For rho <= 0 or margin < 1 (or non-finite).

    References
    ----------
    .. [1] A. Levant, "Sliding order and sliding accuracy in sliding mode control",
       Int. J. Control 58(6):1247-1263, 1993 (super-twisting gains k1 = 1.5 sqrt(L), k2 = 1.1 L).
    .. [2] docs/specification.md, section 6, eq. (13).
    """
    if not math.isfinite(rho) or rho <= 0:
        raise ValueError(f"rho = {rho!r} m/s^4: allowed range is (0, inf)")
    if not math.isfinite(margin) or margin < 1:
        raise ValueError(f"margin = {margin!r}: allowed range is [1, inf)")
    L = margin * rho
    return 1.5 * math.sqrt(L), 1.1 * L


def measure_rho(t: np.ndarray, Lambda: np.ndarray) -> float:
    """rho = max abs(dLambda/dt) along a sampled run [m/s^4] (central differences).

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, s, 1-D, at least 3.
    Lambda : numpy.ndarray
        Lambda at those times, m/s^3, same shape.

    Returns
    -------
    float
        max abs(dLambda/dt), m/s^4.

    Raises
    ------
    ValueError
        For arrays that are not 1-D, of different shapes or shorter than 3.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """
    t = np.asarray(t, dtype=float)
    Lambda = np.asarray(Lambda, dtype=float)
    if t.ndim != 1 or t.shape != Lambda.shape or t.size < 3:
        raise ValueError(f"t, Lambda: expected two 1-D arrays of equal length >= 3, got {t.shape}, {Lambda.shape}")
    return float(np.max(np.abs(np.gradient(Lambda, t))))


@dataclass(frozen=True)
class Correction:
    """One observer correction: residual e, estimate z, integrator v1 after it.

    Attributes
    ----------
    e : casadi.SX
        Residual s - s_hat, m/s^2.
    z : casadi.SX
        Disturbance estimate, m/s^3.
    v1 : casadi.SX
        Integrator of eq. (11) after the correction, m/s^3.
    s_hat : casadi.SX
        Corrected estimate of s = sigma'', m/s^2.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """

    e: ca.SX
    z: ca.SX
    v1: ca.SX
    s_hat: ca.SX


def correct(s: ca.SX, s_prior: ca.SX, v1: ca.SX, k1: float, k2: float, Ts: float, scheme: str) -> Correction:
    """Correct the prior estimate of s with the measurement s.

    ``s_prior`` is the estimate propagated to this sample. ``implicit`` solves

    .. math:: e + T_s k_1 |e|^{1/2}\\operatorname{sign} e + T_s^2 k_2 \\zeta = s - s_{prior},
              \\quad \\zeta \\in \\operatorname{Sign}(e)

    in closed form; ``explicit`` evaluates the correction at the prior.

    Parameters
    ----------
    s : casadi.SX
        Measured s = sigma'', m/s^2.
    s_prior : casadi.SX
        Prior estimate of s at this sample, m/s^2.
    v1 : casadi.SX
        Integrator before the correction, m/s^3.
    k1 : float
        Gain k1, (m/s^3)/(m/s^2)^(1/2).
    k2 : float
        Gain k2, m/s^4.
    Ts : float
        Sample period, s.
    scheme : str
        ``"implicit"`` or ``"explicit"``.

    Returns
    -------
    Correction

    Raises
    ------
    ValueError
        For an unknown ``scheme``.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (9)-(11).
    .. [2] B. Brogliato, A. Polyakov and D. Efimov, "The implicit discretization of the
       super-twisting sliding-mode control algorithm", IEEE Trans. Autom. Control 65(8):3707-3713, 2020.
    """
    if scheme == "explicit":
        e = s - s_prior
        z = k1 * ca.sqrt(ca.fabs(e)) * ca.sign(e) + v1
        # v1 and s_hat advance in predict(): forward Euler uses the values at this sample.
        return Correction(e=e, z=z, v1=v1, s_hat=s_prior)
    if scheme != "implicit":
        raise ValueError(f"observer = {scheme!r}: allowed values are ['implicit', 'explicit']")
    w = s - s_prior
    thr = Ts * Ts * k2
    a = Ts * k1
    root = 0.5 * (-a + ca.sqrt(a * a + 4.0 * ca.fmax(ca.fabs(w) - thr, 0.0)))  # |e|^(1/2) outside the set
    inside = ca.fabs(w) <= thr
    sgn = ca.if_else(w >= 0, 1.0, -1.0)
    zeta = ca.if_else(inside, w / thr, sgn)
    e = ca.if_else(inside, 0.0, sgn * root * root)
    v1n = v1 + Ts * k2 * zeta
    z = v1n + ca.if_else(inside, 0.0, k1 * sgn * root)
    return Correction(e=e, z=z, v1=v1n, s_hat=s - e)


def predict(c: Correction, u_tilde_applied: ca.SX, k2: float, Ts: float, scheme: str) -> tuple[ca.SX, ca.SX]:
    """Prior of s for the next sample and the integrator to carry: (s_prior, v1).

    Parameters
    ----------
    c : Correction
        This sample's correction.
    u_tilde_applied : casadi.SX
        Virtual control actually applied, m/s^3.
    k2, Ts, scheme
        As for :func:`correct`: gain k2 [m/s^4], sample period [s], ``"implicit"`` or ``"explicit"``.

    Returns
    -------
    s_prior : casadi.SX
        Prior of s at the next sample, m/s^2.
    v1 : casadi.SX
        Integrator to carry, m/s^3.

    References
    ----------
    .. [1] docs/specification.md, section 6, eqs. (8)-(13), (15).
    """
    if scheme == "explicit":
        return c.s_hat + Ts * (u_tilde_applied + c.z), c.v1 + Ts * k2 * ca.sign(c.e)
    return c.s_hat + Ts * (u_tilde_applied + c.v1), c.v1
