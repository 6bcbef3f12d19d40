"""The symbolic closed-loop model of the fast simulator: sensors, delay line, RK4 plant step, loop state.

One sample of the closed loop (sensors, controller step, fixed-step integration of the truth plant
over the 1 ms hold, the in-loop accumulators of harness.metrics and of the simulator-failure checks,
:mod:`harness.fastsim.simfail`) is a CasADi SX Function. ``mapaccum`` chains it over a decimation
block and again over the run, and the controller's ``init`` is composed in front (:func:`build`). The
sines of the reference and of the force are advanced by exact rotations inside the loop.

Sensors: the two kinds of ``harness.simulate.Sensors``, sample for sample. ``"ideal"``: exact p_N,
p_P, v, y and dv/dt at the sample. ``"bench"``: y plus the noise input, quantised to ``y_quant``
(round to nearest); p_N + noise - ``p_offset`` and p_P + noise + ``p_offset``; v and a are NaN (no
sensor: the configured step must not read them, see ``control_law.measured_fields``). Either kind is
delayed by ``delay`` samples (0 .. ``Config.max_delay``): the controller at sample k reads the sensor
sample of k - delay, the first one (k = 0) until then.

Integrator: classical RK4 with ``Config.substeps`` steps per sample (input held, F_ext at the stage
times); see the package docstring for the measured error per sub-step count. No implicit scheme is
needed off the end stops: the pressure dynamics are mild (pneumatic spring ~150 rad/s, h lambda ~ 0.07
at h = 0.5 ms), and the ISO square root at p -> p_s only makes an explicit step overshoot the supply
pressure by ~(h k)^2 ~ 1 Pa. The stiff part is the end stops (fast eigenvalue
(c + sqrt(c^2 - 4 k M)) / 2M: -5.3e3 1/s at M = 3.4 kg, -6.8e3 1/s at 2.72 kg): h = 0.5 ms leaves
RK4's stability interval (h abs(lambda) <= 2.785) below M = 3.27 kg, and such a run blew up on the stop.
So a sample that may touch a stop (abs(y) + abs(v) Ts + CONTACT_MARGIN >= y_stop) is integrated with
``contact_substeps`` = 16 steps instead (h = 62.5 us, stable well below M ~ 1 kg; 8 steps left 7.4 um
at the first contact sample of the test's 6 kN push with the tuned controller, 16 steps 0.27 um)
through a CasADi switch, which evaluates only the branch taken: a run that stays off the stops costs
what it did.

Friction: the truth's static seal friction (design.plant.friction_force, spread keys F_c, F_s, v_s, v_w
besides b_v) is a velocity feedback as steep as b_v + F_s / v_w at v = 0 (70 N / 2 mm/s on 3.4 kg:
a real mode at -1.0e4 1/s). The switch therefore has the levels ``substep_levels(cfg)`` (substeps
times powers of 2 up to ``Config.max_substeps``, and contact_substeps), and each sample takes the
smallest that also keeps h x ``simfail.friction_rate`` <= ``simfail.FRICTION_H_RATE``; the rate is a
bound over every velocity, so the count is fixed per run (frictionless runs keep their 1 and 16). A
run that would need more than max_substeps is a simulator failure (``SIM_FAIL_FRICTION``). A LuGre truth
(``sigma0`` > 0, design.plant.lugre_truth_rhs) takes the LuGre integrators of the same levels (the bristle
deflection is the state's last entry, passed through unchanged by the static ones), chosen per sample by
``simfail.lugre_rate`` at 2 abs(v) + ``simfail.LUGRE_V_MARGIN``.

Decimation: a block of ``Config.decimation`` samples keeps the record of its first sample only, so the
other samples run a variant without the record outputs (3 % of a run); the records are bit for bit those
of the full step.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from design import control_law
from design.params import Params
from design.plant import lugre_truth_rhs, truth_rhs
from harness import metrics

from .layout import (
    ACC_NAMES,
    PHASOR_NAMES,
    TRUTH_SPREAD_NAMES,
    Z_NAME,
    Config,
    c_param_names,
    delay_names,
    input_names,
    n_force,
    state_names,
    substep_levels,
)
from .simfail import SIM_FAIL_ACC0, friction_substeps, sim_fail_bits, update_sim_fail

# A sample starting within |v| Ts + this of a stop may reach it: covers 0.5 a Ts^2 for |a| <= 2000 m/s^2
# (S p_s / M + F_ext / M ~ 1.3e3 m/s^2 at the campaign's lightest 2.72 kg).
CONTACT_MARGIN = 1e-3  # m


def _sense(params: Params, cfg: Config, P: dict[str, ca.SX], x: ca.SX, noise: ca.SX, F: ca.SX,
           spread: dict[str, ca.SX], z: ca.SX | float = 0.0) -> ca.SX:
    """The sensor sample at the sample (force F there, LuGre bristles at z), before the delay: MEAS_NAMES as
    ``harness.simulate.Sensors.measure`` forms it."""
    if cfg.sensors == "ideal":
        a = truth_rhs(params, x, 0.0, F, cfg.valve, spread=spread)[2]  # dv/dt does not depend on u
        a_lugre = _lugre_rhs(params, cfg, ca.vertcat(x, z), 0.0, F, P)[2]
        a = ca.if_else(P["sigma0"] > 0, a_lugre, a)
        return ca.vertcat(x[0], x[1], x[2], x[3], a)
    q = P["y_quant"]
    y = x[3] + noise[0]
    q_safe = ca.if_else(q > 0, q, 1.0)  # why: both if_else branches are evaluated; avoid y/0
    # floor(r + 0.5) is np.round except on exact ties (r = n + 1/2), which noise makes measure zero
    y = ca.if_else(q > 0, q_safe * ca.floor(y / q_safe + 0.5), y)
    off = P["p_offset"]
    nan = ca.SX(float("nan"))  # no velocity or acceleration sensor
    return ca.vertcat(x[0] + noise[1] - off, x[1] + noise[2] + off, nan, y, nan)


def _sensed_fields(cfg: Config) -> tuple[int, ...]:
    """Indices into MEAS_NAMES the sensors produce: all for ideal ones; bench: p_N, p_P, y (v, a are NaN)."""
    if cfg.sensors == "ideal":
        return tuple(range(len(control_law.MEAS_NAMES)))
    return tuple(control_law.MEAS_NAMES.index(n) for n in ("p_N", "p_P", "y"))


def _delay(cfg: Config, P: dict[str, ca.SX], m: ca.SX, line: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The measurement the controller reads and the delay line after the sample: (meas, line_next).

    ``line`` holds the sensor samples of k - 1 .. k - max_delay (all the first sample before k = 1),
    so ``meas`` is the sample of k - delay, or the first one while k < delay (Sensors.measure).
    """
    nm = len(control_law.MEAS_NAMES)
    if cfg.max_delay == 0:
        return m, line
    fields = _sensed_fields(cfg)  # bench v and a stay NaN whatever the delay (kept out of the state)
    d = P["delay"]
    out = [m[i] for i in range(nm)]
    for i in fields:
        for j in range(1, cfg.max_delay + 1):
            out[i] = ca.if_else(d == j, line[(j - 1) * nm + i], out[i])
    stored = ca.vertcat(*[m[i] if i in fields else ca.SX(0) for i in range(nm)])
    return ca.vertcat(*out), ca.vertcat(stored, line[:(cfg.max_delay - 1) * nm])


def _rk4(params: Params, valve: str, n_sub: int, x: ca.SX, u: ca.SX, F: list[ca.SX],
         spread: dict[str, ca.SX], k1_first: ca.SX | None = None, h: float | None = None) -> ca.SX:
    """Truth plant with u held: ``n_sub`` classical RK4 steps of ``h`` (default Ts / n_sub, one sample).

    ``F[j]`` is F_ext at t_k + j h / 2 (the stage times), j = 0 .. 2 n_sub; ``k1_first``: the rhs at
    (x, F[0]) if already computed.
    """
    h = params.controller.Ts / n_sub if h is None else h

    def f(xx: ca.SX, Fj: ca.SX) -> ca.SX:
        return truth_rhs(params, xx, u, Fj, valve, spread=spread)

    for i in range(n_sub):
        k1 = k1_first if (i == 0 and k1_first is not None) else f(x, F[2 * i])
        k2 = f(x + 0.5 * h * k1, F[2 * i + 1])
        k3 = f(x + 0.5 * h * k2, F[2 * i + 1])
        k4 = f(x + h * k3, F[2 * i + 2])
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _integrator(params: Params, cfg: Config, n_sub: int, cpn: tuple[str, ...]) -> ca.Function:
    """``(x, k1, u, sin_F, cos_F, p) -> x_next``: ``n_sub`` RK4 steps, F_ext at the stages from the phasor at t_k.

    ``k1``: the rhs at the sample (computed with the measurement, which shares most of it). The counts
    the frictionless runs take (``substeps``, ``contact_substeps``) are unrolled SX, as before the friction
    levels existed; the others (:func:`_integrator_loop`) call one sub-step's function n_sub times, so that
    the levels up to ``max_substeps`` cost the compile time and code size of one step each.
    """
    if n_sub not in (cfg.substeps, cfg.contact_substeps):
        return _integrator_loop(params, cfg, n_sub, cpn)
    x, k1, u = ca.SX.sym("x", 4), ca.SX.sym("k1", 4), ca.SX.sym("u")
    sF, cF = ca.SX.sym("sin_F"), ca.SX.sym("cos_F")
    p = ca.SX.sym("p", len(cpn))
    P = {n: p[i] for i, n in enumerate(cpn)}
    F = _stage_forces(cfg, n_sub, P, sF, cF)
    x_next = _rk4(params, cfg.valve, n_sub, x, u, F, {n: P[n] for n in TRUTH_SPREAD_NAMES}, k1_first=k1)
    # cse: the RK4 stages share subexpressions (e.g. the force at t + h/2) that SX does not merge itself.
    return ca.Function(f"fastsim_rk4_{n_sub}", [x, k1, u, sF, cF, p], [x_next], {"cse": True})


def _stage_forces(cfg: Config, n_sub: int, P: dict[str, ca.SX], sF: ca.SX, cF: ca.SX) -> list[ca.SX]:
    """F_ext [N] at the 2 n_sub + 1 stage times t_k + j h / 2 of ``n_sub`` steps, from the phasor at t_k."""
    stride = cfg.max_substeps // n_sub  # why: the force parameters are on the finest stage grid
    return [P["F_amp"] * sF] + [P["F_amp"] * (sF * P[f"F_tau_c{j}"] + cF * P[f"F_tau_s{j}"])
                                for j in range(stride, n_force(cfg), stride)]


def _integrator_loop(params: Params, cfg: Config, n_sub: int, cpn: tuple[str, ...]) -> ca.Function:
    """:func:`_integrator`'s signature for ``n_sub`` steps: the first from ``k1``, then n_sub - 1 calls of one
    step's function (the same arithmetic per step as the unrolled form)."""
    h = params.controller.Ts / n_sub
    # One RK4 step of h with its three stage forces [N]; the spread from p.
    xs, us, Fs = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("F", 3)
    ps = ca.SX.sym("p", len(cpn))
    spread = {n: ps[i] for i, n in enumerate(cpn) if n in TRUTH_SPREAD_NAMES}
    one = ca.Function(f"fastsim_rk4_step_{n_sub}", [xs, us, Fs, ps],
                      [_rk4(params, cfg.valve, 1, xs, us, [Fs[0], Fs[1], Fs[2]], spread, h=h)], {"cse": True})
    x, k1, u = ca.SX.sym("x", 4), ca.SX.sym("k1", 4), ca.SX.sym("u")
    sF, cF = ca.SX.sym("sin_F"), ca.SX.sym("cos_F")
    p = ca.SX.sym("p", len(cpn))
    P = {n: p[i] for i, n in enumerate(cpn)}
    F = _stage_forces(cfg, n_sub, P, sF, cF)
    first = ca.Function(f"fastsim_rk4_first_{n_sub}", [x, k1, u, sF, cF, p],
                        [_rk4(params, cfg.valve, 1, x, u, F[0:3], {n: P[n] for n in TRUTH_SPREAD_NAMES}, k1_first=k1,
                              h=h),
                         ca.horzcat(*[ca.vertcat(*F[2 * i:2 * i + 3]) for i in range(1, n_sub)])], {"cse": True})
    xm, k1m, um, sFm, cFm, pm = (ca.MX.sym(n, sz) for n, sz in (("x", 4), ("k1", 4), ("u", 1), ("sin_F", 1),
                                                                ("cos_F", 1), ("p", len(cpn))))
    xk, Fcols = first(xm, k1m, um, sFm, cFm, pm)
    for i in range(n_sub - 1):  # why MX calls: each is a call of `one` in C (p by pointer), not a copy of its body
        xk = one(xk, um, Fcols[:, i], pm)
    return ca.Function(f"fastsim_rk4_{n_sub}", [xm, k1m, um, sFm, cFm, pm], [xk])


def _lugre_rhs(params: Params, cfg: Config, x5: ca.SX, u: ca.SX | float, F: ca.SX, P: dict[str, ca.SX]) -> ca.SX:
    """The LuGre truth's dx/dt (design.plant.lugre_truth_rhs, x5 = [p_N, p_P, v, y, z]) with the run's spread."""
    return lugre_truth_rhs(params, x5, u, F, cfg.valve, {n: P[n] for n in TRUTH_SPREAD_NAMES},
                           sigma0=P["sigma0"], sigma1=P["sigma1"])


def _with_z(f: ca.Function, n_sub: int, n_p: int) -> ca.Function:
    """A static-friction integrator ``(x, k1, u, sin_F, cos_F, p) -> x_next`` with the bristle state passed
    through: ``(x, z, k1, u, sin_F, cos_F, p) -> (x_next, z)`` (z stays 0 with the static map)."""
    x, z, k1, u, sF, cF, p = (ca.MX.sym(n, sz) for n, sz in (("x", 4), ("z", 1), ("k1", 4), ("u", 1), ("sin_F", 1),
                                                              ("cos_F", 1), ("p", n_p)))
    return ca.Function(f"fastsim_static_{n_sub}", [x, z, k1, u, sF, cF, p], [f(x, k1, u, sF, cF, p), z])


def _lugre_integrator(params: Params, cfg: Config, n_sub: int, cpn: tuple[str, ...]) -> ca.Function:
    """``(x, z, k1, u, sin_F, cos_F, p) -> (x_next, z_next)``: ``n_sub`` RK4 steps of the LuGre truth (the
    static k1 is not its first stage and is ignored), as n_sub calls of one step's function."""
    h = params.controller.Ts / n_sub
    xs, us, Fs, ps = ca.SX.sym("x", 5), ca.SX.sym("u"), ca.SX.sym("F", 3), ca.SX.sym("p", len(cpn))
    Ps = {n: ps[i] for i, n in enumerate(cpn)}

    def f(xx: ca.SX, Fj: ca.SX) -> ca.SX:
        return _lugre_rhs(params, cfg, xx, us, Fj, Ps)

    k1 = f(xs, Fs[0])
    k2 = f(xs + 0.5 * h * k1, Fs[1])
    k3 = f(xs + 0.5 * h * k2, Fs[1])
    k4 = f(xs + h * k3, Fs[2])
    one = ca.Function(f"fastsim_lugre_step_{n_sub}", [xs, us, Fs, ps], [xs + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)],
                      {"cse": True})
    sF, cF, p = ca.SX.sym("sin_F"), ca.SX.sym("cos_F"), ca.SX.sym("p", len(cpn))
    F = _stage_forces(cfg, n_sub, {n: p[i] for i, n in enumerate(cpn)}, sF, cF)
    forces = ca.Function(f"fastsim_lugre_forces_{n_sub}", [sF, cF, p],
                         [ca.horzcat(*[ca.vertcat(*F[2 * i:2 * i + 3]) for i in range(n_sub)])], {"cse": True})
    xm, zm, k1m, um, sFm, cFm, pm = (ca.MX.sym(n, sz) for n, sz in (("x", 4), ("z", 1), ("k1", 4), ("u", 1),
                                                                     ("sin_F", 1), ("cos_F", 1), ("p", len(cpn))))
    Fcols = forces(sFm, cFm, pm)
    xk = ca.vertcat(xm, zm)
    for i in range(n_sub):
        xk = one(xk, um, Fcols[:, i], pm)
    return ca.Function(f"fastsim_lugre_{n_sub}", [xm, zm, k1m, um, sFm, cFm, pm], [xk[0:4], xk[4]])


def _near_stop(params: Params, x: ca.SX) -> ca.SX:
    """True if the sample starting at ``x`` may reach an end stop (see :data:`CONTACT_MARGIN`)."""
    Ts = params.controller.Ts
    return ca.fabs(x[3]) + ca.fabs(x[2]) * Ts + CONTACT_MARGIN >= params.plant.y_stop



def _substep_level(params: Params, cfg: Config, P: dict[str, ca.SX], near: ca.SX,
                   v: ca.SX | float = 0.0) -> tuple[ca.SX, ca.SX]:
    """The sample's integrator: (index into the static integrators ``substep_levels(cfg)``, then the
    LuGre ones, the same counts; its sub-step h [s]).

    The smallest count that is at least ``contact_substeps`` near a stop (``substeps`` elsewhere) and at
    least :func:`~harness.fastsim.simfail.friction_substeps` (the run's friction slope, or a LuGre
    truth's bristle modes at velocity ``v`` [m/s]); the largest level if none is, which the failure
    check then reports (``SIM_FAIL_FRICTION``).
    """
    levels = substep_levels(cfg)
    need = ca.fmax(ca.if_else(near, float(cfg.contact_substeps), float(cfg.substeps)),
                   friction_substeps(params, P, v))
    index, n = ca.SX(0), ca.SX(float(levels[0]))
    for j, L in enumerate(levels[1:], start=1):
        up = levels[j - 1] < need  # why the level below: the count of levels too small is the index
        index = index + ca.if_else(up, 1.0, 0.0)
        n = ca.if_else(up, float(L), n)
    index = index + ca.if_else(P["sigma0"] > 0, float(len(levels)), 0.0)
    return index, params.controller.Ts / n


@dataclass
class Functions:
    """The symbolic pieces: per-sample ``step``, the whole-run ``run``, their sizes, and the controller's
    run-time parameters: the default ``par`` (the parameter file's values) and the (name, size) layout."""

    step: ca.Function
    run: ca.Function
    n_state: int
    n_rec: int
    par: np.ndarray
    tunables: tuple[tuple[str, int], ...]


def build(params: Params, cfg: Config) -> Functions:
    """Build the per-sample Function and the whole-run Function ``run(p, par, W) -> (X_final, REC)``.

    ``p``: :func:`c_param_names`; ``par``: the controller's run-time parameters (``design.tunable``, the
    layout of ``Functions.tunables``); ``W``: len(input_names(cfg)) x n_samples (the sensor noise);
    ``X_final``: :func:`state_names`; ``REC``: :func:`rec_names` x
    (n_samples / decimation), the first sample of each decimation block.
    """
    if cfg.sensors == "bench" and params.estimator.kind == "measured":
        raise ValueError("Config.sensors = 'bench' has no velocity or acceleration sensor: estimator.kind = "
                         "'measured' needs sensors 'ideal'; choose estimator 'levant' or 'eso'")
    ctrl = control_law.build(params, cfg.kind)  # rebuilt every time: the controller may change
    Ts = params.controller.Ts
    nc = len(control_law.STATE_NAMES)
    nm, nr = len(control_law.MEAS_NAMES), len(control_law.REF_NAMES)
    names = state_names(cfg.max_delay)
    nx = len(names)
    nd = len(delay_names(cfg.max_delay))
    nw = len(input_names(cfg))
    ia = {n: names.index(n) for n in ACC_NAMES}

    cpn = c_param_names(cfg)
    p = ca.SX.sym("p", len(cpn))
    P = {n: p[i] for i, n in enumerate(cpn)}
    spread = {n: P[n] for n in TRUTH_SPREAD_NAMES}  # what truth_rhs takes (the LuGre sigmas are not its)
    X = ca.SX.sym("X", nx)
    w = ca.SX.sym("w", nw)
    x, c, line, k = X[0:4], X[4:4 + nc], X[4 + nc:4 + nc + nd], X[4 + nc + nd]
    iz = names.index(Z_NAME)
    z = X[iz]
    sR, cR, sF, cF = (X[names.index(n)] for n in PHASOR_NAMES)
    A = {n: X[ia[n]] for n in ACC_NAMES}
    t = k * Ts
    noise = w
    a_r, om_r = P["ref_amp"], P["ref_omega"]
    ref = ca.vertcat(P["ref_offset"] + a_r * sR, a_r * om_r * cR, -a_r * om_r**2 * sR, -a_r * om_r**3 * cR)
    assert ref.numel() == nr
    F0 = P["F_amp"] * sF
    phasors_next = [sR * P["ref_rot_c"] + cR * P["ref_rot_s"], cR * P["ref_rot_c"] - sR * P["ref_rot_s"],
                    sF * P["F_rot_c"] + cF * P["F_rot_s"], cF * P["F_rot_c"] - sF * P["F_rot_s"]]

    meas, line_next = _delay(cfg, P, _sense(params, cfg, P, x, noise, F0, spread, z), line)
    assert meas.numel() == nm
    # The controller's run-time parameters (design.tunable) are an input, as in the C library: a run retunes
    # the friction, supply or gains of its controller without a new library.
    par = ca.SX.sym("par", ctrl.par.size)
    u, c_next, diag = ctrl.step_p(c, meas, ref, par)
    # The first RK4 stage is evaluated here: with ideal sensors it shares dv/dt with the measurement.
    k1 = truth_rhs(params, x, u, F0, cfg.valve, spread=spread)
    near = _near_stop(params, x)  # why also without the switch: the stability check includes the stop
    level, h = _substep_level(params, cfg, P, near, x[2])
    fail_bits = sim_fail_bits(params, P, x, h, near)

    # The metrics of harness.metrics (the definition harness.simulate.metrics folds over a recorded run),
    # accumulated at every sample from the state the sample starts at; then the failure record.
    status = diag[control_law.DIAG_NAMES.index("status")]
    acc = {**metrics.accumulate(A, k=k, x=x, u=u, y_ref=ref[0], status=status, xs=diag[0:3], t_F=P["t_F"], Ts=Ts,
                                n_samples=cfg.n_samples),
           **update_sim_fail(A, fail_bits, k, x)}
    rest_next = ca.vertcat(c_next, line_next, k + 1, *phasors_next, *[acc[n] for n in ACC_NAMES])
    rec = ca.vertcat(t, x, u, meas, ref, diag, z)
    # Everything but the plant integration is one SX function (cse: one evaluation of shared terms).
    pre = ca.Function("fastsim_pre", [X, p, par, w], [u, k1, level, rest_next, rec], {"cse": True})
    # The same without the record: a block keeps only its first sample's, so the others skip computing it.
    pre_norec = ca.Function("fastsim_pre_norec", [X, p, par, w], [u, k1, level, rest_next], {"cse": True})

    # The plant step: the sub-step count of the sample's level (more near a stop, or with steep friction).
    # A CasADi switch (not if_else on SX, which evaluates every branch) so that a sample pays for its own only.
    # The static map's levels first, then the LuGre truth's (_substep_level's index).
    integrators = ([_with_z(_integrator(params, cfg, n, cpn), n, len(cpn)) for n in substep_levels(cfg)]
                   + [_lugre_integrator(params, cfg, n, cpn) for n in substep_levels(cfg)])
    integrate = ca.Function.conditional("fastsim_integrate", integrators[:-1], integrators[-1])
    Xm, pmx, wm = ca.MX.sym("X", nx), ca.MX.sym("p", p.numel()), ca.MX.sym("w", nw)
    parm = ca.MX.sym("par", par.numel())
    phasor = [Xm[names.index(n)] for n in ("sin_F", "cos_F")]

    def advance(u_m: ca.MX, k1_m: ca.MX, level_m: ca.MX, rest: ca.MX) -> ca.MX:
        x_next, z_next = integrate(level_m, Xm[0:4], Xm[iz], k1_m, u_m, *phasor, pmx)
        return ca.vertcat(x_next, rest, z_next)  # z last (state_names)

    u_m, k1_m, level_m, rest_m, rec_m = pre(Xm, pmx, parm, wm)
    step = ca.Function("fastsim_step", [Xm, pmx, parm, wm], [advance(u_m, k1_m, level_m, rest_m), rec_m],
                       ["X", "p", "par", "w"], ["X_next", "rec"])
    u_n, k1_n, level_n, rest_n = pre_norec(Xm, pmx, parm, wm)
    step_norec = ca.Function("fastsim_step_norec", [Xm, pmx, parm, wm], [advance(u_n, k1_n, level_n, rest_n)],
                             ["X", "p", "par", "w"], ["X_next"])

    # Decimation block: D samples, keep the final state and the first sample's record.
    D = cfg.decimation
    Xb, pb, wb = ca.MX.sym("X", nx), ca.MX.sym("p", p.numel()), ca.MX.sym("w", nw, D)
    parb = ca.MX.sym("par", par.numel())
    X1, rec0 = step(Xb, pb, parb, wb[:, 0])
    if D > 1:
        Xs = step_norec.mapaccum("fastsim_block_map", D - 1)(X1, pb, parb, wb[:, 1:])
        X_end = Xs[:, D - 2]
    else:
        X_end = X1
    block = ca.Function("fastsim_block", [Xb, pb, parb, wb], [X_end, rec0])
    outer = block.mapaccum("fastsim_outer", cfg.n_samples // D)

    # The final state (after the last sample) is checked as well; no step is taken from it.
    Xf = ca.SX.sym("X", nx)
    Af = {n: Xf[ia[n]] for n in ACC_NAMES}
    upd = update_sim_fail(Af, sim_fail_bits(params, P, Xf[0:4]), Xf[names.index("k")], Xf[0:4])
    Xf_out = ca.SX(Xf)
    for n, v in upd.items():
        Xf_out[ia[n]] = v
    finish = ca.Function("fastsim_finish", [Xf, p], [Xf_out])

    # Whole run: first measurement -> controller init -> chained samples -> final check.
    pm = ca.MX.sym("p", p.numel())
    parr = ca.MX.sym("par", par.numel())
    W = ca.MX.sym("W", nw, cfg.n_samples)
    x0s, w0 = ca.SX.sym("x0", 4), ca.SX.sym("w0", nw)
    m0 = _sense(params, cfg, P, x0s, w0, ca.SX(0), spread)  # the sensor sample at k = 0 (any delay reads it)
    # The delay line starts full of it; bench v, a slots are 0 (never read, see _delay).
    fields0 = ca.vertcat(*[m0[i] if i in _sensed_fields(cfg) else ca.SX(0) for i in range(m0.numel())])
    first = ca.Function("fastsim_first", [x0s, p, w0], [m0, ca.repmat(fields0, cfg.max_delay, 1)])
    x0 = ca.vertcat(pm[cpn.index("p0_N")], pm[cpn.index("p0_P")], 0, 0)
    meas0, line0 = first(x0, pm, W[:, 0])
    a0, om0 = pm[cpn.index("ref_amp")], pm[cpn.index("ref_omega")]
    ref0 = ca.vertcat(pm[cpn.index("ref_offset")], a0 * om0, 0, -a0 * om0**3)  # the reference at t = 0
    c0 = ctrl.init_p(pm[cpn.index("t_F")], meas0, ref0, parr)[0]
    acc0 = {**metrics.initial(), **SIM_FAIL_ACC0}
    X0 = ca.vertcat(x0, c0, line0, 0, 0, 1, 0, 1, *[acc0[n] for n in ACC_NAMES], 0)  # bristles at rest
    Xall, REC = outer(X0, pm, parr, W)
    run = ca.Function("fastsim_run", [pm, parr, W], [finish(Xall[:, -1], pm), REC], ["p", "par", "W"],
                      ["X_final", "rec"])
    return Functions(step=step, run=run, n_state=nx, n_rec=int(rec.numel()), par=np.array(ctrl.par, dtype=float),
                     tunables=tuple((t.name, t.size) for t in ctrl.tunables))

