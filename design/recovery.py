"""Saturation-aware recovery law: what the controller does while the plan cannot be followed.

The predefined-time law of eq. (14) is linear state feedback on the chain of three
integrators, with its poles near 1 rad/s (Q = I). Its virtual control is small, but
it removes an acceleration so slowly that the carriage reaches the valve's velocity
authority (about 0.7 m/s at 10 V) and u saturates; no linear feedback stabilises a
triple integrator globally under a bounded input, and the loop then swings between
the end stops. The recovery law is a cascade with nested saturations: the commanded
velocity and acceleration stay inside what the valve can deliver.

.. math::

    v_c = -\\operatorname{sat}_{v_{lim}}(k_p \\sigma), \\quad
    a_c = \\operatorname{sat}_{a_{lim}}\\big(k_v (v_c - \\dot\\sigma)\\big), \\quad
    u_n = k_a (a_c - \\ddot\\sigma)

Unsaturated, the loop is :math:`s^3 + k_a s^2 + k_a k_v s + k_a k_v k_p`, Hurwitz iff
:math:`k_a > k_p`. The observer's estimate is still subtracted (u_d), as in the plan.

Mode logic (in ``control_law``): recovery is entered when u saturates, when the
carriage is beyond ``y_contact`` (end-stop contact, where the model does not hold)
or after a fallback. It is left when x_s is inside the exit box, the observer has
settled and the carriage is off the stops; the predefined-time plan then restarts
from that state with horizon ``t_replan``, so x_s reaches 0 at a known time again
(a plan that saturates at once re-enters recovery).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from design.params import Recovery


def _sat(x: ca.SX, lim: float) -> ca.SX:
    return ca.fmin(ca.fmax(x, -lim), lim)


def recovery_control(rec: Recovery, xs: ca.SX) -> ca.SX:
    """u_n of the recovery cascade for x_s = [sigma, sigma', sigma''] [m, m/s, m/s^2], in m/s^3.

    Parameters
    ----------
    rec : Recovery
        Gains k_p, k_v, k_a [1/s] and limits v_lim [m/s], a_lim [m/s^2].
    xs : casadi.SX
        x_s = [sigma, sigma', sigma''], in m, m/s, m/s^2.

    Returns
    -------
    casadi.SX
        u_n, m/s^3.

    References
    ----------
    .. [1] docs/specification.md, sections 4-5, eq. (6) (the triple integrator
       x_s = [sigma, sigma', sigma'']).
    """
    v_cmd = -_sat(rec.k_p * xs[0], rec.v_lim)
    a_cmd = _sat(rec.k_v * (v_cmd - xs[1]), rec.a_lim)
    return rec.k_a * (a_cmd - xs[2])


def in_exit_box(rec: Recovery, xs: ca.SX) -> ca.SX:
    """1 where abs(sigma), abs(sigma'), abs(sigma'') are all below their exit bounds.

    Parameters
    ----------
    rec : Recovery
        Exit bounds exit_sigma [m], exit_dsigma [m/s], exit_ddsigma [m/s^2].
    xs : casadi.SX
        x_s = [sigma, sigma', sigma''], in m, m/s, m/s^2.

    Returns
    -------
    casadi.SX
        1 inside the exit box, 0 outside (dimensionless).
    """
    lims = (rec.exit_sigma, rec.exit_dsigma, rec.exit_ddsigma)
    ok = ca.fabs(xs[0]) < lims[0]
    for i in (1, 2):
        ok = ca.logic_and(ok, ca.fabs(xs[i]) < lims[i])
    return ok


def linear_poles(rec: Recovery) -> np.ndarray:
    """Poles of the unsaturated recovery loop [1/s].

    Parameters
    ----------
    rec : Recovery
        Gains k_p, k_v, k_a, 1/s.

    Returns
    -------
    numpy.ndarray
        Roots of :math:`s^3 + k_a s^2 + k_a k_v s + k_a k_v k_p`, 1/s (complex).
    """
    return np.roots([1.0, rec.k_a, rec.k_a * rec.k_v, rec.k_a * rec.k_v * rec.k_p])
