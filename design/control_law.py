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

import dataclasses
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from design import estimator, guard, nominal, observer, plan, recovery, tunable
from design.derived import actuator_terms
from design.guard import Guard, measured_fields, model_point, validate  # noqa: F401  (re-exported)
from design.params import Params
from design.plant import FRICTION_NAMES
from design.signals import *  # noqa: F403  (the step's signal names, units and status bits, re-exported)
from design.signals import (
    K_CLAMP,
    MEAS_NAMES,
    MODE_PLAN,
    MODE_RECOVERY,
    MODE_RESTART,
    REF_NAMES,
    STATE_NAMES,
    STATUS_CONTACT,
    STATUS_FALLBACK,
    STATUS_NOMINAL_OFF,
    STATUS_PHI_FLOOR,
    STATUS_RECOVERY,
    STATUS_REF_JUMP,
    STATUS_REPLAN,
    STATUS_SATURATED,
    STATUS_TF_CLAMP,
    STATUS_TIME_CLAMP,
)


@dataclass(frozen=True)
class Controller:
    """The init and step Functions of one controller.

    ``init(t_F, meas, ref) -> (state, status)`` and ``step(state, meas, ref) -> (u, state_next, diag)``
    with the tunable parameters at their values in the parameter file; ``init_p``, ``step_p`` take
    them as a last input ``par`` (``design.tunable``, values in ``par``), as the generated C does.
    ``plan_p`` is the step on the normal path, where ``verdict_p(state, meas, ref, par)`` is 1: good
    inputs, the plan mode, no end-stop contact. There it equals ``step_p`` (tests/test_control_law.py)
    without the guard's stand-ins, the fallback, the recovery law and the contact handling.
    """

    name: str
    init: ca.Function
    step: ca.Function
    chain: nominal.Chain
    E_delta: np.ndarray
    tunables: tuple[tunable.Tunable, ...]
    orders: tuple[tunable.Order, ...]
    par: np.ndarray
    init_p: ca.Function
    step_p: ca.Function
    plan_p: ca.Function
    verdict_p: ca.Function


def _tuned(params: Params, P: dict[str, ca.SX]) -> tuple[Any, Any, Any]:
    """(guard, recovery, estimator) settings with their tunable fields replaced by the ``par`` symbols."""
    g = dataclasses.replace(params.guard, **{f.name: P["guard_" + f.name] for f in dataclasses.fields(params.guard)
                                             if "guard_" + f.name in P})
    rp = dataclasses.replace(params.recovery, **{k[4:]: v for k, v in P.items() if k.startswith("rec_")})
    ep = dataclasses.replace(params.estimator, L=P["L"]) if "L" in P else params.estimator
    return g, rp, ep


def _init(params: Params, kind: str) -> ca.Function:
    cp = params.controller
    par, P = tunable.symbols(params, kind)
    g, _, ep = _tuned(params, P)
    tF_in = ca.SX.sym("t_F")
    meas_in = ca.SX.sym("meas", len(MEAS_NAMES))
    ref_in = ca.SX.sym("ref", len(REF_NAMES))
    gd = guard.validate(params, meas_in, ref_in, g)
    meas, ref = gd.meas, gd.ref
    tF_ok = guard.finite(tF_in)
    tF = ca.if_else(tF_ok, ca.fmin(ca.fmax(tF_in, cp.t_F_min), cp.t_F_max), cp.t_F)
    # The estimator starts from the first sample: the position as measured, at rest unless v, a are measured.
    xe0 = (ca.vertcat(meas[3], meas[2], meas[4], 0.0, 0.0) if ep.kind == "measured"
           else estimator.initial(ep.kind, meas[3]))
    xs0 = ca.vertcat(xe0[0] - ref[0], xe0[1] - ref[1], xe0[2] - ref[2])
    # delta(0) of the sampled loop: the continuous design misses x_s(t_F) = 0 by O(Ts) under ZOH.
    d0 = plan.plan_sx(P["A_cl"], P["GS"], P["S"], plan.horizon_samples(tF, cp.Ts),
                         plan.horizon_bits(cp.t_F_max, cp.Ts), xs0)
    # Observer prior of a(0) (proposed: e(0) = 0), or sigma''(0) for s_ism (reference [18]).
    s0 = xe0[2] if kind == "proposed" else xs0[2]
    # A bad first sample gives a plan and a prior from the stand-ins: start as after a
    # fallback (mode 2), so the first good sample restarts the observer and recovery re-plans.
    mode0 = (ca.if_else(ca.logic_and(gd.meas_ok, gd.ref_ok), MODE_PLAN, MODE_RESTART) if kind == "proposed"
             else ca.SX(MODE_PLAN))
    state = ca.vertcat(0.0, d0, s0, 0.0, 0.0, plan.horizon_samples(tF, cp.Ts), 0.0, ref[0], mode0, xe0)
    status = gd.bits + guard.bits(
        (ca.logic_not(ca.logic_and(tF_in >= cp.t_F_min, tF_in <= cp.t_F_max)), STATUS_TF_CLAMP),
        (ca.logic_not(ca.logic_and(gd.meas_ok, gd.ref_ok)), STATUS_FALLBACK))
    return ca.Function("init", [tF_in, meas_in, ref_in, par], ca.cse([state, status]), ["t_F", "meas", "ref", "par"],
                       ["state", "status"])


def _contact(kind: str, ok: ca.SX, y: ca.SX, rp: Any) -> ca.SX:
    # On an end stop (|y| > y_contact) the contact force is outside the model; [18] runs as specified.
    return guard.land(ok, ca.fabs(y) > rp.y_contact) if kind == "proposed" else ca.SX(0)


def _verdict(params: Params, kind: str) -> ca.Function:
    """1 where the step takes its normal path: inputs good, the plan mode, no end-stop contact."""
    par, P = tunable.symbols(params, kind)
    g, rp, _ = _tuned(params, P)
    state = ca.SX.sym("state", len(STATE_NAMES))
    meas_in = ca.SX.sym("meas", len(MEAS_NAMES))
    ref_in = ca.SX.sym("ref", len(REF_NAMES))
    gd = guard.validate(params, meas_in, ref_in, g)
    ok = ca.logic_and(gd.meas_ok, gd.ref_ok)
    plan = state[10] < 0.5 * (MODE_PLAN + MODE_RECOVERY)
    normal = ca.logic_and(ca.logic_and(ok, plan), ca.logic_not(_contact(kind, ok, meas_in[3], rp)))
    return ca.Function("verdict", [state, meas_in, ref_in, par], [normal], ["state", "meas", "ref", "par"],
                       ["normal"])


def _step(params: Params, kind: str, path: str) -> ca.Function:
    """The step on every path (``path = "full"``) or on the normal path only (``"plan"``).

    On the plan path the guard's verdict, the mode and the contact flag are the constants the
    verdict implies, and :func:`_and`, :func:`_or`, :func:`_not` and ``if_else`` fold them away.
    """
    cp, dom = params.controller, params.domain
    par, P = tunable.symbols(params, kind)
    g, rp, ep = _tuned(params, P)
    # The friction parameters are run-time tunables: the Lie engine works on their symbols.
    terms = actuator_terms(params, cp.decomposition, friction={n: P[n] for n in FRICTION_NAMES}, p_s=P["p_s"])
    x_sym, su_sym = terms.model.x, terms.model.su
    Ts = cp.Ts
    state = ca.SX.sym("state", len(STATE_NAMES))
    meas_in = ca.SX.sym("meas", len(MEAS_NAMES))
    ref_in = ca.SX.sym("ref", len(REF_NAMES))
    if path == "full":
        gd = guard.validate(params, meas_in, ref_in, g)
        mode = state[10]
    elif path == "plan":
        gd = guard.Guard(meas_ok=ca.SX(1), ref_ok=ca.SX(1), bits=ca.SX(0), meas=guard.read(params, meas_in),
                         ref=ref_in)
        mode = ca.SX(MODE_PLAN)
    else:
        raise ValueError(f"path = {path!r}: allowed values are ['full', 'plan']")
    ref = gd.ref
    # Calibrated pressures: the guard checks the raw readings, the model uses the corrected ones.
    meas = ca.vertcat(gd.meas[0] - P["p_N_offset"], gd.meas[1] - P["p_P_offset"], gd.meas[2:])
    ok = guard.land(gd.meas_ok, gd.ref_ok)
    # After a fallback the estimator's prior is stale by the gap (it was held): restart it from
    # the measured position, as at init (the proposed law re-plans in recovery anyway).
    restart = mode > 0.5 * (MODE_RECOVERY + MODE_RESTART)
    xe_held = state[11:11 + estimator.N_STATE]
    xe = ca.if_else(restart, estimator.initial(ep.kind, meas[3]), xe_held) if ep.kind != "measured" else xe_held
    est = estimator.correct(ep.kind, ep, Ts, xe, meas[3], meas[2], meas[4], P.get("L_eso"))
    xs = ca.vertcat(est.y - ref[0], est.v - ref[1], est.a - ref[2])
    s = xs[2]  # s = G x_s = sigma''
    jump = guard.land(ok, ca.fabs(ref[0] - state[9] - Ts * ref[1]) > g.ref_jump)
    contact = _contact(kind, ok, meas[3], rp) if path == "full" else ca.SX(0)

    if kind == "proposed":
        k1, k2 = P["k1"], P["k2"]
        # After a fallback the prior is stale by the length of the gap: restart it from the
        # estimate (e = 0, as at init) and skip one extrapolation, so the held v1 resumes
        # without a kick that the slow nominal loop would turn into centimetres.
        s_mem = ca.if_else(restart, est.a, state[4])
        v1 = state[5]
        # The observer runs on the acceleration a (s = a - y_ref''), so a jump
        # in the reference cannot masquerade as a disturbance.
        corr = observer.correct(est.a, s_mem, v1, k1, k2, Ts, cp.observer)
        # On an end stop the contact force is outside the model: an observer left running
        # would wind v1 up to ~1e4 m/s^3 and take seconds to unwind once free. Hold the
        # estimate at v1 (no correction) until the carriage is off the stop.
        e = ca.if_else(contact, 0.0, corr.e)
        z = ca.if_else(contact, v1, corr.z)
        z_prev = ca.if_else(restart, z, state[8])
        # z_k is the disturbance averaged over the last sample; u_d acts over the next
        # one. Extrapolating z linearly removes the one-sample lag Ts*Lambda', which a
        # slow nominal loop (Q = I: static gain 1 m per m/s^3) turns into millimetres.
        u_d = -(z + P["z_extrapolation"] * (z - z_prev))
        # Leave recovery only with x_s in the exit box and a settled observer, |e| <= Ts^2 k2
        # (e is 0 on the implicit scheme's sliding set; the margin lets a noisy acceleration
        # through): a plan restarted while z still converges is knocked off by its transient.
        rec_in = mode > 0.5 * (MODE_PLAN + MODE_RECOVERY)
        settled = guard.land(guard.lnot(restart), ca.fabs(e) <= Ts * Ts * k2)
        replan = guard.land(guard.land(ok, rec_in),
                            guard.land(guard.land(recovery.in_exit_box(rp, xs), settled), guard.lnot(contact)))
        recovering = guard.land(rec_in, guard.lnot(replan))
    else:
        s_mem, v1 = state[4], state[5]
        e = s - s_mem - v1  # s_ism
        z = P["K_ism"] * ca.sign(e)  # sign(0) = 0: no kick at t = 0, where s_ism(0) = 0
        u_d = -z
        replan = recovering = ca.SX(0)
    k = ca.if_else(replan, 0.0, state[0])
    delta = ca.if_else(replan, ca.mtimes(P["K_replan"], xs), state[1:4]) if kind == "proposed" else state[1:4]
    N_F = ca.if_else(replan, P["N_replan"], state[7]) if kind == "proposed" else state[7]
    active = k < N_F  # held over [k Ts, (k+1) Ts]: samples k < N_F shape x_s(t_F); integers, so exact
    u_plan = nominal.nominal_control(P["K_fb"], xs, delta, active)
    u_n = ca.if_else(recovering, recovery.recovery_control(rp, xs), u_plan) if kind == "proposed" else u_plan
    u_tilde = u_n + u_d

    # The polynomials were fitted and Phi certified on the operating domain only; the guard
    # admits more (0.3-9 bar, 75 mm), where Phi can change sign. Evaluate the model on the
    # domain, so Phi >= the certified bound holds for every sample the guard accepts.
    def psi_at(x_model: ca.SX, a: ca.SX) -> ca.SX:
        # Psi without the -y_ref''' term, at a model point (and the acceleration, if the decomposition uses it).
        psi = terms.nf.Psi if cp.decomposition == "model" else ca.substitute(terms.nf.Psi, terms.a, a)
        return ca.substitute(psi, x_sym, x_model)

    def phi_at(x_model: ca.SX, sign_u: ca.SX) -> ca.SX:
        return ca.substitute(ca.substitute(terms.nf.Phi, su_sym, sign_u), x_sym, x_model)

    x_model = guard.model_point(params, ca.vertcat(meas[0], meas[1], est.v, est.y), P["p_s"])
    Psi = psi_at(x_model, est.a) - ref[3]
    su = ca.if_else(u_tilde - Psi >= 0, 1.0, -1.0)
    Phi = phi_at(x_model, su)
    phi_floor = P["phi_floor"]
    Phi_div = ca.fmax(Phi, phi_floor)
    u_raw = (u_tilde - Psi) / Phi_div
    u = ca.fmin(ca.fmax(u_raw, -dom.u_max), dom.u_max)
    u_tilde_applied = Phi * u + Psi  # what the model says the plant receives

    saturated = ca.fabs(u_raw) > dom.u_max
    if kind == "proposed":
        s_next, v1_next = observer.predict(corr, u_tilde_applied + ref[3], k2, Ts, cp.observer)
        # In contact: predict from the estimated acceleration with the held estimate.
        s_next = ca.if_else(contact, est.a + Ts * (u_tilde_applied + ref[3] + v1), s_next)
        v1_next = ca.if_else(contact, v1, v1_next)
        mode_next = ca.if_else(guard.lor(recovering, guard.lor(saturated, contact)), MODE_RECOVERY, MODE_PLAN)
    else:
        s_next, v1_next = s_mem, v1 + Ts * u_n
        mode_next = ca.SX(MODE_PLAN)
    # The estimator's prior: the known jerk over the next sample is the model's, Psi + Phi u, with
    # its sensitivity to the estimated y, v, a (the ESO takes that part implicitly).
    lin = ca.SX.sym("lin", 3)  # y, v, a at which the known jerk is linearised
    x_lin = guard.model_point(params, ca.vertcat(meas[0], meas[1], lin[1], lin[0]), P["p_s"])
    jerk_lin = psi_at(x_lin, lin[2]) + phi_at(x_lin, su) * u
    jerk_grad = ca.substitute(ca.jacobian(jerk_lin, lin), lin, ca.vertcat(est.y, est.v, est.a))
    xe_next = estimator.propagate(ep.kind, ep, Ts, xe, meas[3], est, u_tilde_applied + ref[3], jerk_grad)
    # delta is unstable: freeze it after t_F, and while the recovery law has the loop.
    propagate = guard.land(active, guard.lnot(recovering))
    delta_next = ca.if_else(propagate, ca.mtimes(P["E_delta"], delta), delta)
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
    status = gd.bits + guard.bits(
        (guard.land(ok, saturated), STATUS_SATURATED),
        (guard.land(ok, Phi < phi_floor), STATUS_PHI_FLOOR),
        (guard.lor(guard.lnot(active), recovering), STATUS_NOMINAL_OFF),
        (k + 1.0 >= K_CLAMP, STATUS_TIME_CLAMP),
        (jump, STATUS_REF_JUMP),
        (guard.lnot(ok), STATUS_FALLBACK),
        (guard.land(ok, recovering), STATUS_RECOVERY),
        (replan, STATUS_REPLAN),
        (contact, STATUS_CONTACT),
    )
    diag = ca.if_else(ok, ca.vertcat(xs, e, z, u_n, u_d, Phi, Psi, u_tilde, u_raw), ca.SX.zeros(11))
    diag = ca.vertcat(diag, status)
    # cse: Psi and Phi appear at the model point and in the jerk's linearisation; one copy each.
    return ca.Function(f"step_{path}", [state, meas_in, ref_in, par], ca.cse([u_out, state_next, diag]),
                       ["state", "meas", "ref", "par"], ["u", "state_next", "diag"])


def _baked(f: ca.Function, par: np.ndarray, name: str) -> ca.Function:
    """``f`` with its last input ``par`` replaced by constants: CasADi folds them into the graph."""
    x = f.sx_in()[:-1]
    return ca.Function(name, x, ca.cse(f.call([*x, ca.DM(par)])), f.name_in()[:-1], f.name_out())


def build(params: Params, kind: str = "proposed", strict: bool = False) -> Controller:
    """The controller ``kind`` ("proposed" or "ism", the reference [18]) for these parameters.

    Parameters
    ----------
    params : Params
        Loaded parameters (design/actuator.toml).
    kind : str
        "proposed" (paper eqs. (4), (14), (15)) or "ism" (reference [18]).
    strict : bool
        Raise instead of warn when the gains violate eq. (13) for ``controller.rho``.

    Returns
    -------
    Controller
        init and step as CasADi SX Functions, baked and with run-time parameters.

    Raises
    ------
    ValueError
        Unknown kind; eq. (13) violated with ``strict``; a tunable value out of its range.
    """
    if kind not in ("proposed", "ism"):
        raise ValueError(f"kind = {kind!r}: allowed values are ['proposed', 'ism']")
    cp = params.controller
    if kind == "proposed":
        observer.enforce_gains(cp.k1, cp.k2, cp.rho, strict=strict)
    c = nominal.chain(3, np.diag(cp.Q_diag))
    par = tunable.vector(params, kind)
    init_p, step_p = _init(params, kind), _step(params, kind, "full")
    return Controller(name=kind, init=_baked(init_p, par, "init"), step=_baked(step_p, par, "step"), chain=c,
                      E_delta=nominal.delta_transition(c, cp.Ts), tunables=tunable.table(params, kind),
                      orders=tunable.orders(params, kind), par=par, init_p=init_p, step_p=step_p,
                      plan_p=_step(params, kind, "plan"), verdict_p=_verdict(params, kind))
