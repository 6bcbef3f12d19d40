"""The discrete 1 ms controllers as CasADi Functions: init and step.

Proposed controller (paper eqs. (4), (14), (15)):

.. math::

    u = \\frac{\\tilde u - \\Psi}{\\Phi}, \\quad \\tilde u = u_n + u_d, \\quad u_d = -z,
    \\quad \\operatorname{sign} u = \\operatorname{sign}(\\tilde u - \\Psi)

Reference controller [18] (Laghrouche, Plestan, Glumineau 2007): the same u_n and
:math:`u_d = -K \\operatorname{sign}(s_{ism})`,
:math:`s_{ism} = \\sigma'' - \\sigma''(0) - \\int_0^t u_n d\\tau`.

Both share one state layout and one init, so the C API is the same for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from design import nominal, observer
from design.derived import actuator_terms
from design.params import Params

MEAS_NAMES = ("p_N", "p_P", "v", "y", "a")
MEAS_UNITS = ("Pa", "Pa", "m/s", "m", "m/s^2")
REF_NAMES = ("y_ref", "dy_ref", "ddy_ref", "dddy_ref")
REF_UNITS = ("m", "m/s", "m/s^2", "m/s^3")
STATE_NAMES = ("t", "delta_1", "delta_2", "delta_3", "s_mem", "v1", "u_prev", "t_F", "z_prev")
STATE_UNITS = ("s", "m", "m/s", "m/s^2", "m/s^2", "m/s^3", "V", "s", "m/s^3")
# s_mem: observer prior of sigma'' (proposed) or sigma''(0) (reference [18]);
# v1: observer integrator (proposed) or integral of u_n (reference [18], m/s^2);
# z_prev: the observer's estimate at the previous sample (unused by reference [18]).
DIAG_NAMES = ("sigma", "dsigma", "ddsigma", "e", "z", "u_n", "u_d", "Phi", "Psi", "u_tilde", "u_raw", "status")
DIAG_UNITS = ("m", "m/s", "m/s^2", "m/s^2", "m/s^3", "m/s^3", "m/s^3", "(m/s^3)/V", "m/s^3", "m/s^3", "V", "1")

# Status bits of the step (the C wrapper adds input-validation bits above these).
STATUS_SATURATED = 1 << 0   # |u_raw| > u_max: output clipped
STATUS_PHI_FLOOR = 1 << 1   # Phi below controller.phi_floor: divided by the floor
STATUS_NOMINAL_OFF = 1 << 2  # t > t_F: delta term switched off (information, not a fault)
STATUS_TIME_CLAMP = 1 << 3  # time counter reached T_CLAMP and stopped
STATUS_TF_CLAMP = 1 << 4    # init: t_F outside [t_F_min, t_F_max], clamped

T_CLAMP = 1.0e6  # s: the time counter stops here, far beyond any t_F, before it loses precision


@dataclass(frozen=True)
class Controller:
    """The init and step Functions of one controller, and the constants baked in.

    ``init(t_F, meas, ref) -> state``;
    ``step(state, meas, ref) -> (u, state_next, diag)``.
    """

    name: str
    init: ca.Function
    step: ca.Function
    chain: nominal.Chain
    E_delta: np.ndarray


def _bits(*flags: tuple[ca.SX, int]) -> ca.SX:
    total = ca.SX(0)
    for cond, bit in flags:
        total = total + ca.if_else(cond, float(bit), 0.0)
    return total


def _init(params: Params, c: nominal.Chain) -> ca.Function:
    cp = params.controller
    tF_in = ca.SX.sym("t_F")
    meas = ca.SX.sym("meas", len(MEAS_NAMES))
    ref = ca.SX.sym("ref", len(REF_NAMES))
    tF = ca.fmin(ca.fmax(tF_in, cp.t_F_min), cp.t_F_max)
    xs0 = ca.vertcat(meas[3] - ref[0], meas[2] - ref[1], meas[4] - ref[2])
    d0 = nominal.delta0_sx(c, tF, xs0)
    state = ca.vertcat(0.0, d0, xs0[2], 0.0, 0.0, tF, 0.0)
    status = _bits((ca.logic_or(tF_in < cp.t_F_min, tF_in > cp.t_F_max), STATUS_TF_CLAMP))
    return ca.Function("init", [tF_in, meas, ref], [state, status], ["t_F", "meas", "ref"], ["state", "status"])


def _step(params: Params, c: nominal.Chain, E: np.ndarray, kind: str) -> ca.Function:
    cp, dom = params.controller, params.domain
    terms = actuator_terms(params)
    x_sym, su_sym = terms.model.x, terms.model.su
    Ts = cp.Ts
    state = ca.SX.sym("state", len(STATE_NAMES))
    meas = ca.SX.sym("meas", len(MEAS_NAMES))
    ref = ca.SX.sym("ref", len(REF_NAMES))
    t, delta, s_mem, v1, tF = state[0], state[1:4], state[4], state[5], state[7]
    x = meas[0:4]
    xs = ca.vertcat(meas[3] - ref[0], meas[2] - ref[1], meas[4] - ref[2])
    s = xs[2]  # s = G x_s = sigma''

    active = t < tF + 0.5 * Ts  # sample k is in [0, t_F] when k Ts <= t_F
    u_n = nominal.nominal_control(c, xs, delta, active)

    if kind == "proposed":
        corr = observer.correct(s, s_mem, v1, cp.k1, cp.k2, Ts, cp.observer)
        e, z = corr.e, corr.z
        # z_k is the disturbance averaged over the last sample; u_d acts over the next
        # one. Extrapolating z linearly removes the one-sample lag Ts*Lambda', which the
        # slow nominal loop (static gain 1 m per m/s^3) would turn into metres of error.
        u_d = -(z + cp.z_extrapolation * (z - state[8]))
    else:
        e = s - s_mem - v1  # s_ism
        z = cp.K_ism * ca.sign(e)  # sign(0) = 0: no kick at t = 0, where s_ism(0) = 0
        u_d = -z
    u_tilde = u_n + u_d

    Psi = ca.substitute(terms.nf.Psi, x_sym, x) - ref[3]
    su = ca.if_else(u_tilde - Psi >= 0, 1.0, -1.0)
    Phi = ca.substitute(ca.substitute(terms.nf.Phi, su_sym, su), x_sym, x)
    Phi_div = ca.fmax(Phi, cp.phi_floor)
    u_raw = (u_tilde - Psi) / Phi_div
    u = ca.fmin(ca.fmax(u_raw, -dom.u_max), dom.u_max)
    u_tilde_applied = Phi * u + Psi  # what the model says the plant receives

    if kind == "proposed":
        s_next, v1_next = observer.predict(corr, u_tilde_applied, cp.k2, Ts, cp.observer)
    else:
        s_next, v1_next = s_mem, v1 + Ts * u_n
    delta_next = ca.if_else(active, ca.mtimes(ca.DM(E), delta), delta)  # delta is unstable: freeze after t_F
    t_next = ca.fmin(t + Ts, T_CLAMP)
    z_next = z if kind == "proposed" else ca.SX(0)
    state_next = ca.vertcat(t_next, delta_next, s_next, v1_next, u, tF, z_next)
    status = _bits(
        (ca.fabs(u_raw) > dom.u_max, STATUS_SATURATED),
        (Phi < cp.phi_floor, STATUS_PHI_FLOOR),
        (ca.logic_not(active), STATUS_NOMINAL_OFF),
        (t + Ts >= T_CLAMP, STATUS_TIME_CLAMP),
    )
    diag = ca.vertcat(xs, e, z, u_n, u_d, Phi, Psi, u_tilde, u_raw, status)
    return ca.Function("step", [state, meas, ref], [u, state_next, diag],
                       ["state", "meas", "ref"], ["u", "state_next", "diag"])


def build(params: Params, kind: str = "proposed") -> Controller:
    """The controller ``kind`` ("proposed" or "ism", the reference [18]) for these parameters."""
    if kind not in ("proposed", "ism"):
        raise ValueError(f"kind = {kind!r}: allowed values are ['proposed', 'ism']")
    cp = params.controller
    c = nominal.chain(3, np.diag(cp.Q_diag))
    E = nominal.delta_transition(c, cp.Ts)
    return Controller(name=kind, init=_init(params, c), step=_step(params, c, E, kind), chain=c, E_delta=E)
