"""The discrete 1 ms controllers as CasADi Functions: init and step.

Proposed controller (paper eqs. (4), (14), (15)):

.. math::

    u = \\frac{\\tilde u - \\Psi}{\\Phi}, \\quad \\tilde u = u_n + u_d, \\quad u_d = -z,
    \\quad \\operatorname{sign} u = \\operatorname{sign}(\\tilde u - \\Psi)

Reference controller [18] (Laghrouche, Plestan, Glumineau 2007): the same u_n and
:math:`u_d = -K \\operatorname{sign}(s_{ism})`,
:math:`s_{ism} = \\sigma'' - \\sigma''(0) - \\int_0^t u_n d\\tau`.

Both share one state layout and one init, so the C API is the same for both.

The proposed step has a second mode (``design.recovery``): after saturation, end-stop
contact or a fallback, a saturation-aware cascade replaces u_n until x_s is back in an
exit box, and the predefined-time plan then restarts from there. Reference [18] runs as
specified, without it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import casadi as ca
import numpy as np

from design import estimator, nominal, observer, recovery
from design.derived import actuator_terms
from design.params import Params

MEAS_NAMES = ("p_N", "p_P", "v", "y", "a")
MEAS_UNITS = ("Pa", "Pa", "m/s", "m", "m/s^2")
REF_NAMES = ("y_ref", "dy_ref", "ddy_ref", "dddy_ref")
REF_UNITS = ("m", "m/s", "m/s^2", "m/s^3")
STATE_NAMES = ("k", "delta_1", "delta_2", "delta_3", "s_mem", "v1", "u_prev", "N_F", "z_prev", "y_ref_prev",
               "mode", "y_hat", "v_hat", "a_hat", "w_hat", "dw_hat")
STATE_UNITS = ("samples", "m", "m/s", "m/s^2", "m/s^2", "m/s^3", "V", "samples", "m/s^3", "m", "1",
               "m", "m/s", "m/s^2", "m/s^3", "m/s^4")
# s_mem: observer prior of the acceleration a (proposed) or sigma''(0) (reference [18]);
# v1: observer integrator (proposed) or integral of u_n (reference [18], m/s^2);
# z_prev: the observer's estimate at the previous sample (unused by reference [18]);
# k, N_F: samples since the plan started and its horizon N_F = round(t_F / Ts) (a recovery restarts
# the plan); integer-valued, so exact in double and in float (below 2^24);
# mode: 0 = predefined-time plan, 1 = recovery law (design.recovery), 2 = recovery after a fallback,
# whose first good sample also restarts the observer (0 always for reference [18]);
# y_hat .. dw_hat: the estimator's prior for the next sample (design.estimator; w_hat, dw_hat only for the ESO,
# the block is unused when v and a are measured).
MODE_PLAN, MODE_RECOVERY, MODE_RESTART = 0.0, 1.0, 2.0  # values of the state's mode
DIAG_NAMES = ("sigma", "dsigma", "ddsigma", "e", "z", "u_n", "u_d", "Phi", "Psi", "u_tilde", "u_raw", "status")
DIAG_UNITS = ("m", "m/s", "m/s^2", "m/s^2", "m/s^3", "m/s^3", "m/s^3", "(m/s^3)/V", "m/s^3", "m/s^3", "V", "1")

# Status bits of the step (the C wrapper adds input-validation bits above these).
STATUS_SATURATED = 1 << 0   # |u_raw| > u_max: output clipped
STATUS_PHI_FLOOR = 1 << 1   # Phi below controller.phi_floor: divided by the floor
STATUS_NOMINAL_OFF = 1 << 2  # delta term not applied: t > t_F, or the recovery law has u_n (information)
STATUS_TIME_CLAMP = 1 << 3  # sample counter reached K_CLAMP and stopped
STATUS_TF_CLAMP = 1 << 4    # init: t_F outside [t_F_min, t_F_max], clamped
STATUS_MEAS_NONFINITE = 1 << 5  # a measurement is NaN or +/-Inf
STATUS_PRESSURE_BAND = 1 << 6   # p_N or p_P outside [guard.p_lo, guard.p_hi] (includes <= 0)
STATUS_STROKE = 1 << 7          # |y| > guard.y_abs: beyond the end stops (a chamber volume near or below 0)
STATUS_MEAS_RANGE = 1 << 8      # |v| or |a| beyond guard.v_abs / guard.a_abs
STATUS_REF_INVALID = 1 << 9     # a reference field is NaN/Inf or beyond guard's reference limits
STATUS_REF_JUMP = 1 << 10       # y_ref moved more than guard.ref_jump from its prediction (law continues)
STATUS_FALLBACK = 1 << 11       # output is the fallback 0 V; observer held (proposed: delta too), time advances
STATUS_RECOVERY = 1 << 12       # recovery law has u_n: after saturation, end-stop contact or a fallback
STATUS_REPLAN = 1 << 13         # recovery left: plan restarted from this sample, horizon recovery.t_replan
STATUS_CONTACT = 1 << 14        # |y| > recovery.y_contact (on an end stop): observer held, recovery entered
FAULT_MASK = (STATUS_MEAS_NONFINITE | STATUS_PRESSURE_BAND | STATUS_STROKE | STATUS_MEAS_RANGE
              | STATUS_REF_INVALID)

K_CLAMP = float(2**23)  # samples: the counter stops here, far beyond any N_F, below float's 2^24 exact integers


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


def _finite(v: ca.SX, limit: float = sys.float_info.max) -> ca.SX:
    # NaN fails every comparison, so this is false for NaN and +/-Inf; CasADi's
    # generated C keeps it (it folds x == x, not fabs(x) <= limit).
    return ca.fabs(v) <= limit


def _all(conds: list[ca.SX]) -> ca.SX:
    out = conds[0]
    for c in conds[1:]:
        out = ca.logic_and(out, c)
    return out


@dataclass(frozen=True)
class Guard:
    """Validated inputs: fault flags, and inputs replaced by safe values when bad."""

    meas_ok: ca.SX
    ref_ok: ca.SX
    bits: ca.SX
    meas: ca.SX
    ref: ca.SX


def measured_fields(params: Params) -> tuple[int, ...]:
    """Indices into MEAS_NAMES the configured step reads: v and a only when they are measured."""
    return (0, 1, 2, 3, 4) if params.estimator.kind == "measured" else (0, 1, 3)


def validate(params: Params, meas: ca.SX, ref: ca.SX) -> Guard:
    """Check every measurement and reference field before the law uses it.

    A bad field never reaches the arithmetic: the law runs on safe stand-ins
    (rest at the nominal pressure) and the caller's output is replaced by the
    fallback, so no NaN or Inf can enter the output or the state. Fields the
    configuration does not read (v and a with an estimator) are not checked: they
    are replaced by 0 and cannot reach the law.
    """
    g = params.guard
    used = measured_fields(params)
    nonfinite = ca.logic_not(_all([_finite(meas[i]) for i in used]))
    band = ca.logic_not(_all([ca.logic_and(meas[i] >= g.p_lo, meas[i] <= g.p_hi) for i in (0, 1)]))
    stroke = ca.logic_not(ca.fabs(meas[3]) <= g.y_abs)
    rng = (ca.logic_not(ca.logic_and(ca.fabs(meas[2]) <= g.v_abs, ca.fabs(meas[4]) <= g.a_abs)) if 4 in used
           else ca.SX(0))
    limits = (g.y_ref_abs, g.dy_ref_abs, g.ddy_ref_abs, g.dddy_ref_abs)
    ref_bad = ca.logic_not(_all([ca.fabs(ref[i]) <= limits[i] for i in range(len(REF_NAMES))]))
    meas_ok = ca.logic_not(ca.logic_or(ca.logic_or(nonfinite, band), ca.logic_or(stroke, rng)))
    ref_ok = ca.logic_not(ref_bad)
    p_safe = 0.5 * (g.p_lo + g.p_hi)
    safe_meas = ca.vertcat(p_safe, p_safe, 0.0, 0.0, 0.0)
    safe_ref = ca.SX.zeros(len(REF_NAMES))
    finite = ca.logic_not(nonfinite)
    bits = _bits((nonfinite, STATUS_MEAS_NONFINITE), (ca.logic_and(band, finite), STATUS_PRESSURE_BAND),
                 (ca.logic_and(stroke, finite), STATUS_STROKE),
                 (ca.logic_and(rng, finite), STATUS_MEAS_RANGE), (ref_bad, STATUS_REF_INVALID))
    ok = ca.logic_and(meas_ok, ref_ok)
    read = ca.vertcat(*[meas[i] if i in used else ca.SX(0) for i in range(len(MEAS_NAMES))])
    return Guard(meas_ok=meas_ok, ref_ok=ref_ok, bits=bits,
                 meas=ca.if_else(ok, read, safe_meas), ref=ca.if_else(ok, ref, safe_ref))


def model_point(params: Params, x: ca.SX) -> ca.SX:
    """The plant state where the step evaluates its model: x = [p_N, p_P, v, y] with the
    pressures clamped to [domain.p_min, domain.p_max] [Pa] and y to [-domain.y_max, domain.y_max] [m].

    The certificate (``design.certificate``) bounds Phi from below on that box, so the clamp
    carries the bound to every input the guard accepts. v is left as estimated: Phi does not
    depend on it and Psi's v terms are physics, not a fit.
    """
    dom = params.domain

    def clip(v: ca.SX, lo: float, hi: float) -> ca.SX:
        return ca.fmin(ca.fmax(v, lo), hi)

    return ca.vertcat(clip(x[0], dom.p_min, dom.p_max), clip(x[1], dom.p_min, dom.p_max), x[2],
                      clip(x[3], -dom.y_max, dom.y_max))


def _init(params: Params, c: nominal.Chain, kind: str) -> ca.Function:
    cp, ep = params.controller, params.estimator
    tF_in = ca.SX.sym("t_F")
    meas_in = ca.SX.sym("meas", len(MEAS_NAMES))
    ref_in = ca.SX.sym("ref", len(REF_NAMES))
    guard = validate(params, meas_in, ref_in)
    meas, ref = guard.meas, guard.ref
    tF_ok = _finite(tF_in)
    tF = ca.if_else(tF_ok, ca.fmin(ca.fmax(tF_in, cp.t_F_min), cp.t_F_max), cp.t_F)
    # The estimator starts from the first sample: the position as measured, at rest unless v, a are measured.
    xe0 = (ca.vertcat(meas[3], meas[2], meas[4], 0.0, 0.0) if ep.kind == "measured"
           else estimator.initial(ep.kind, meas[3]))
    xs0 = ca.vertcat(xe0[0] - ref[0], xe0[1] - ref[1], xe0[2] - ref[2])
    # delta(0) of the sampled loop: the continuous design misses x_s(t_F) = 0 by O(Ts) under ZOH.
    d0 = nominal.delta0_sx(c, tF, xs0, cp.Ts, cp.t_F_max)
    # Observer prior of a(0) (proposed: e(0) = 0), or sigma''(0) for s_ism (reference [18]).
    s0 = xe0[2] if kind == "proposed" else xs0[2]
    # A bad first sample gives a plan and a prior from the stand-ins: start as after a
    # fallback (mode 2), so the first good sample restarts the observer and recovery re-plans.
    mode0 = (ca.if_else(ca.logic_and(guard.meas_ok, guard.ref_ok), MODE_PLAN, MODE_RESTART) if kind == "proposed"
             else ca.SX(MODE_PLAN))
    state = ca.vertcat(0.0, d0, s0, 0.0, 0.0, nominal.horizon_samples(tF, cp.Ts), 0.0, ref[0], mode0, xe0)
    status = guard.bits + _bits(
        (ca.logic_not(ca.logic_and(tF_in >= cp.t_F_min, tF_in <= cp.t_F_max)), STATUS_TF_CLAMP),
        (ca.logic_not(ca.logic_and(guard.meas_ok, guard.ref_ok)), STATUS_FALLBACK))
    return ca.Function("init", [tF_in, meas_in, ref_in], [state, status], ["t_F", "meas", "ref"], ["state", "status"])


def _step(params: Params, c: nominal.Chain, E: np.ndarray, K_replan: np.ndarray, kind: str) -> ca.Function:
    cp, dom, rp, ep = params.controller, params.domain, params.recovery, params.estimator
    terms = actuator_terms(params, cp.decomposition)
    x_sym, su_sym = terms.model.x, terms.model.su
    Ts = cp.Ts
    state = ca.SX.sym("state", len(STATE_NAMES))
    meas_in = ca.SX.sym("meas", len(MEAS_NAMES))
    ref_in = ca.SX.sym("ref", len(REF_NAMES))
    guard = validate(params, meas_in, ref_in)
    meas, ref = guard.meas, guard.ref
    ok = ca.logic_and(guard.meas_ok, guard.ref_ok)
    mode = state[10]
    # After a fallback the estimator's prior is stale by the gap (it was held): restart it from
    # the measured position, as at init (the proposed law re-plans in recovery anyway).
    restart = mode > 0.5 * (MODE_RECOVERY + MODE_RESTART)
    xe_held = state[11:11 + estimator.N_STATE]
    xe = ca.if_else(restart, estimator.initial(ep.kind, meas[3]), xe_held) if ep.kind != "measured" else xe_held
    est = estimator.correct(ep.kind, ep, Ts, xe, meas[3], meas[2], meas[4])
    xs = ca.vertcat(est.y - ref[0], est.v - ref[1], est.a - ref[2])
    s = xs[2]  # s = G x_s = sigma''
    jump = ca.logic_and(ok, ca.fabs(ref[0] - state[9] - Ts * ref[1]) > params.guard.ref_jump)
    contact = ca.logic_and(ok, ca.fabs(meas[3]) > rp.y_contact) if kind == "proposed" else ca.SX(0)

    if kind == "proposed":
        # After a fallback the prior is stale by the length of the gap: restart it from the
        # estimate (e = 0, as at init) and skip one extrapolation, so the held v1 resumes
        # without a kick that the slow nominal loop would turn into centimetres.
        s_mem = ca.if_else(restart, est.a, state[4])
        v1 = state[5]
        # The observer runs on the acceleration a (s = a - y_ref''), so a jump
        # in the reference cannot masquerade as a disturbance.
        corr = observer.correct(est.a, s_mem, v1, cp.k1, cp.k2, Ts, cp.observer)
        # On an end stop the contact force is outside the model: an observer left running
        # would wind v1 up to ~1e4 m/s^3 and take seconds to unwind once free. Hold the
        # estimate at v1 (no correction) until the carriage is off the stop.
        e = ca.if_else(contact, 0.0, corr.e)
        z = ca.if_else(contact, v1, corr.z)
        z_prev = ca.if_else(restart, z, state[8])
        # z_k is the disturbance averaged over the last sample; u_d acts over the next
        # one. Extrapolating z linearly removes the one-sample lag Ts*Lambda', which a
        # slow nominal loop (Q = I: static gain 1 m per m/s^3) turns into millimetres.
        u_d = -(z + cp.z_extrapolation * (z - z_prev))
        # Leave recovery only with x_s in the exit box and a settled observer, |e| <= Ts^2 k2
        # (e is 0 on the implicit scheme's sliding set; the margin lets a noisy acceleration
        # through): a plan restarted while z still converges is knocked off by its transient.
        rec_in = mode > 0.5 * (MODE_PLAN + MODE_RECOVERY)
        settled = ca.logic_and(ca.logic_not(restart), ca.fabs(e) <= Ts * Ts * cp.k2)
        replan = ca.logic_and(ca.logic_and(ok, rec_in), ca.logic_and(
            ca.logic_and(recovery.in_exit_box(rp, xs), settled), ca.logic_not(contact)))
        recovering = ca.logic_and(rec_in, ca.logic_not(replan))
    else:
        s_mem, v1 = state[4], state[5]
        e = s - s_mem - v1  # s_ism
        z = cp.K_ism * ca.sign(e)  # sign(0) = 0: no kick at t = 0, where s_ism(0) = 0
        u_d = -z
        replan = recovering = ca.SX(0)
    k = ca.if_else(replan, 0.0, state[0])
    delta = ca.if_else(replan, ca.mtimes(ca.DM(K_replan), xs), state[1:4])
    N_F = ca.if_else(replan, float(nominal.horizon_samples(rp.t_replan, Ts)), state[7])
    active = k < N_F  # held over [k Ts, (k+1) Ts]: samples k < N_F shape x_s(t_F); integers, so exact
    u_n = ca.if_else(recovering, recovery.recovery_control(rp, xs), nominal.nominal_control(c, xs, delta, active))
    u_tilde = u_n + u_d

    # The polynomials were fitted and Phi certified on the operating domain only; the guard
    # admits more (0.3-9 bar, 75 mm), where Phi can change sign. Evaluate the model on the
    # domain, so Phi >= the certified bound holds for every sample the guard accepts.
    def psi_at(x_model: ca.SX, a: ca.SX) -> ca.SX:
        # Psi without -y_ref''' at a model point (and the acceleration, if the decomposition uses it).
        psi = terms.nf.Psi if cp.decomposition == "model" else ca.substitute(terms.nf.Psi, terms.a, a)
        return ca.substitute(psi, x_sym, x_model)

    def phi_at(x_model: ca.SX, sign_u: ca.SX) -> ca.SX:
        return ca.substitute(ca.substitute(terms.nf.Phi, su_sym, sign_u), x_sym, x_model)

    x_model = model_point(params, ca.vertcat(meas[0], meas[1], est.v, est.y))
    Psi = psi_at(x_model, est.a) - ref[3]
    su = ca.if_else(u_tilde - Psi >= 0, 1.0, -1.0)
    Phi = phi_at(x_model, su)
    Phi_div = ca.fmax(Phi, cp.phi_floor)
    u_raw = (u_tilde - Psi) / Phi_div
    u = ca.fmin(ca.fmax(u_raw, -dom.u_max), dom.u_max)
    u_tilde_applied = Phi * u + Psi  # what the model says the plant receives

    saturated = ca.fabs(u_raw) > dom.u_max
    if kind == "proposed":
        s_next, v1_next = observer.predict(corr, u_tilde_applied + ref[3], cp.k2, Ts, cp.observer)
        # In contact: predict from the estimated acceleration with the held estimate.
        s_next = ca.if_else(contact, est.a + Ts * (u_tilde_applied + ref[3] + v1), s_next)
        v1_next = ca.if_else(contact, v1, v1_next)
        mode_next = ca.if_else(ca.logic_or(recovering, ca.logic_or(saturated, contact)), MODE_RECOVERY, MODE_PLAN)
    else:
        s_next, v1_next = s_mem, v1 + Ts * u_n
        mode_next = ca.SX(MODE_PLAN)
    # The estimator's prior: the known jerk over the next sample is the model's, Psi + Phi u, with
    # its sensitivity to the estimated y, v, a (the ESO takes that part implicitly).
    lin = ca.SX.sym("lin", 3)  # y, v, a at which the known jerk is linearised
    x_lin = model_point(params, ca.vertcat(meas[0], meas[1], lin[1], lin[0]))
    jerk_lin = psi_at(x_lin, lin[2]) + phi_at(x_lin, su) * u
    jerk_grad = ca.substitute(ca.jacobian(jerk_lin, lin), lin, ca.vertcat(est.y, est.v, est.a))
    xe_next = estimator.propagate(ep.kind, ep, Ts, xe, meas[3], est, u_tilde_applied + ref[3], jerk_grad)
    # delta is unstable: freeze it after t_F, and while the recovery law has the loop.
    propagate = ca.logic_and(active, ca.logic_not(recovering))
    delta_next = ca.if_else(propagate, ca.mtimes(ca.DM(E), delta), delta)
    k_next = ca.fmin(k + 1.0, K_CLAMP)
    z_next = z if kind == "proposed" else ca.SX(0)
    good_next = ca.vertcat(k_next, delta_next, s_next, v1_next, u, N_F, z_next, ref[0], mode_next, xe_next)
    # Fallback: 0 V centres both spools (only leakage flows), which holds the carriage
    # instead of driving it on a stale voltage; observer and delta wait for good data.
    # The plan is broken by the wait, so the proposed law resumes in recovery; the
    # estimator's prior is held (coasting on a stale a and w drifted 35 mm in 0.2 s).
    fallback_mode = MODE_RESTART if kind == "proposed" else MODE_PLAN
    delta_held = state[1:4] if kind == "proposed" else delta_next  # [18]: as specified before recovery existed
    held = ca.vertcat(k_next, delta_held, state[4:6], 0.0, N_F, state[8:10], fallback_mode,
                      xe_held)
    state_next = ca.if_else(ok, good_next, held)
    u_out = ca.if_else(ok, u, 0.0)
    status = guard.bits + _bits(
        (ca.logic_and(ok, saturated), STATUS_SATURATED),
        (ca.logic_and(ok, Phi < cp.phi_floor), STATUS_PHI_FLOOR),
        (ca.logic_or(ca.logic_not(active), recovering), STATUS_NOMINAL_OFF),
        (k + 1.0 >= K_CLAMP, STATUS_TIME_CLAMP),
        (jump, STATUS_REF_JUMP),
        (ca.logic_not(ok), STATUS_FALLBACK),
        (ca.logic_and(ok, recovering), STATUS_RECOVERY),
        (replan, STATUS_REPLAN),
        (contact, STATUS_CONTACT),
    )
    diag = ca.if_else(ok, ca.vertcat(xs, e, z, u_n, u_d, Phi, Psi, u_tilde, u_raw), ca.SX.zeros(11))
    diag = ca.vertcat(diag, status)
    return ca.Function("step", [state, meas_in, ref_in], [u_out, state_next, diag],
                       ["state", "meas", "ref"], ["u", "state_next", "diag"])


def build(params: Params, kind: str = "proposed", strict: bool = False) -> Controller:
    """The controller ``kind`` ("proposed" or "ism", the reference [18]) for these parameters.

    Gains that violate eq. (13) for ``controller.rho`` give a GainConditionWarning,
    or a ValueError when ``strict``.
    """
    if kind not in ("proposed", "ism"):
        raise ValueError(f"kind = {kind!r}: allowed values are ['proposed', 'ism']")
    cp = params.controller
    if kind == "proposed":
        observer.enforce_gains(cp.k1, cp.k2, cp.rho, strict=strict)
    c = nominal.chain(3, np.diag(cp.Q_diag))
    E = nominal.delta_transition(c, cp.Ts)
    K_replan = nominal.plan_gain(c, params.recovery.t_replan, cp.Ts)
    return Controller(name=kind, init=_init(params, c, kind), step=_step(params, c, E, K_replan, kind), chain=c,
                      E_delta=E)
