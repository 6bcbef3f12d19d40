"""Simulator-failure checks of the fast simulator: a broken integration is never kept as data.

Every sample checks the plant state it starts from, and the step it is about to take, against
:data:`SIM_FAIL_CRITERIA` (non-finite; a pressure < 0 or > FAIL_P_FACTOR p_s; a chamber volume
V0 +/- S y <= 0, where the model is singular; abs(y) beyond y_stop + FAIL_Y_PENETRATION, which the stops'
spring-damper makes physically impossible; abs(v) > FAIL_V_FACTOR v_max; a sub-step outside RK4's
stability interval for the linearised mechanics, pneumatic spring plus the stop when near it, with the
seal friction's steepest slope as damping; a sub-step too long for the friction's fastest mode,
:data:`FRICTION_H_RATE` (the static map's slope, or a LuGre truth's bristle modes at the sample's
speed, :func:`lugre_rate`), which only a run needing more than ``Config.max_substeps`` takes), and
the final state is checked too. The stability check covers the mechanical modes only (the valve
flow's own stiffness, h lambda ~ 0.07 at Table I, has an unbounded derivative at p -> p_s for the ISO
valve, so a Jacobian-based check would flag sound steps): a flow-driven blow-up is caught by its
consequences (pressure range, non-finite). The accumulators (:data:`SIM_FAIL_ACC_NAMES`) count the
failing samples (``n_sim_fail``), the first one (``k_sim_fail``, -1 if none) and which criteria it
failed (``sim_fail_bits``); ``FastRun.metrics`` then reports every other metric as NaN. Example: a
truth plant whose chamber bottom V0 / S lies inside the stroke (the campaign's former V0 spread,
0.9 V0, allowed 66 mm < y_stop = 74 mm; it now keeps V0 / S >= y_stop + 1 mm) driven there: the
pneumatic spring's 1 / V stiffness grows without bound as V -> 0, CVODES stops with mxstep at
V ~ 0.5 % V0 and RK4 steps across V = 0 into a negative volume; the run fails "RK4 step unstable" one
sample before that.
"""

from __future__ import annotations

import math
import sys

import casadi as ca

from design.params import Params

# Simulator-failure criteria (bit, name), checked on the plant state at every sample (see the module
# docstring). The limits are far outside anything a valid run reaches (1000-run campaigns, seed 0:
# p within [1.0e5, 8.3e5] Pa, |v| <= 0.09 m/s, |y| <= 74.3 mm resting on a stop) and far inside what
# a blown-up integration passes through, so the first failing sample dates the failure.
SIM_FAIL_NONFINITE = 1 << 0   # p_N, p_P, v or y is NaN or +/-Inf
SIM_FAIL_PRESSURE = 1 << 1    # p < 0 (the truth valves' outflow vanishes at 0) or p > FAIL_P_FACTOR p_s
SIM_FAIL_VOLUME = 1 << 2      # V0 + S y <= 0 or V0 - S y <= 0: the model (1/V) is singular there
SIM_FAIL_STROKE = 1 << 3      # |y| > y_stop + FAIL_Y_PENETRATION
SIM_FAIL_VELOCITY = 1 << 4    # |v| > FAIL_V_FACTOR v_max
SIM_FAIL_STIFF = 1 << 5       # h |lambda| > RK4_STABILITY for the step about to be taken
SIM_FAIL_FRICTION = 1 << 6    # h x friction rate > FRICTION_H_RATE: Config.max_substeps cannot resolve the friction
SIM_FAIL_CRITERIA = ((SIM_FAIL_NONFINITE, "non-finite state"), (SIM_FAIL_PRESSURE, "pressure out of range"),
                     (SIM_FAIL_VOLUME, "chamber volume <= 0"), (SIM_FAIL_STROKE, "far beyond the end stop"),
                     (SIM_FAIL_VELOCITY, "absurd velocity"), (SIM_FAIL_STIFF, "RK4 step unstable"),
                     (SIM_FAIL_FRICTION, "friction too steep for max_substeps"))
# 20 p_s = 140 bar: compressing a chamber fed at <= 7 bar never gets there in a valid run (max 8.3 bar).
FAIL_P_FACTOR = 20.0
# The stop needs k_stop * 5 mm = 50 kN to be pushed 5 mm in; the actuator makes ~3.2 kN (S p_s), and
# 1 m/s of a 47 kg carriage stores 24 J, i.e. 2.2 mm of stop spring.
FAIL_Y_PENETRATION = 5e-3  # m
# The valve's flow limits |v| to ~0.7 m/s at 10 V; 10 v_max needs 14 times that flow.
FAIL_V_FACTOR = 10.0
# Classical RK4's stability interval on the negative real axis (-2.785, 0]; the region reaches 2.83 on
# the imaginary axis, so |h lambda| <= 2.785 is inside it for the damped and the oscillating modes.
RK4_STABILITY = 2.785
# The seal friction's slope (design.plant.friction_force) is a velocity feedback of up to
# b_v + max(F_c, F_s) / v_w [N/(m/s)] at v = 0: 70 N over v_w = 2 mm/s on 3.4 kg is a real mode of
# -1.0e4 1/s, h |lambda| = 10 at one step per sample (friction_rate: without b_v, which the stiffness
# check covers as before). The integrator takes as many sub-steps as keep
# h x friction_rate <= FRICTION_H_RATE, inside RK4's stability interval (2.785) with the pneumatic spring
# added; a run that would need more than Config.max_substeps fails SIM_FAIL_FRICTION. Measured against
# CVODES (proposed, 4 s; figures in harness.fastsim's docstring): 2.5, 1.0 and 0.5 give the same max
# |dy| to 3 digits (5.6e-9 m to 2.0e-8 m, 25 times inside the 0.5 um margin), so 2 costs half of 1.
FRICTION_H_RATE = 2.0
# LuGre truth (sigma0 > 0): its bristle modes depend on the speed (design.plant.lugre_friction: z relaxes at
# sigma0 |v| / g), so the count is chosen per sample for 2 |v| + LUGRE_V_MARGIN, which covers the speed
# the sample can reach (|dv| <= a Ts ~ 5 mm/s at the campaign's accelerations) and is checked at the next.
LUGRE_V_MARGIN = 0.02  # m/s
# max over u of 2 u / (1 + u^2)^2 (at u = 1 / sqrt 3): the steepest slope of the rational Stribeck term, per
# (F_s - F_c) / v_s.
STRIBECK_SLOPE = 3.0 * math.sqrt(3.0) / 8.0
# The failure accumulators of the loop state (after the metric accumulators of harness.metrics).
SIM_FAIL_ACC_NAMES = ("n_nonfinite", "n_sim_fail", "k_sim_fail", "sim_fail_bits")
SIM_FAIL_ACC0 = {"n_nonfinite": 0.0, "n_sim_fail": 0.0, "k_sim_fail": -1.0, "sim_fail_bits": 0.0}


def _finite(x: ca.SX) -> ca.SX:
    """True if the four plant states are finite."""
    # fabs(x) <= DBL_MAX is false for NaN and +/-Inf (CasADi folds x == x, not this).
    finite = ca.SX(1)
    for i in range(4):
        finite = ca.logic_and(finite, ca.fabs(x[i]) <= sys.float_info.max)
    return finite


def friction_slope(P: dict[str, ca.SX]) -> ca.SX:
    r"""A bound on abs(dF_f/dv) [N/(m/s)] of the truth's static friction over every velocity.

    With :math:`F_f = b_v v + s(v)\, v / \sqrt{v^2 + v_w^2}`, :math:`s` the Stribeck curve between F_c
    and F_s (design.plant.friction_force): the smooth sign's slope is at most 1 / v_w (at v = 0) and
    :math:`|s'| \le` :data:`STRIBECK_SLOPE` :math:`|F_s - F_c| / v_s`, so

    .. math:: |F_f'(v)| \le |b_v| + \max(|F_c|, |F_s|) / v_w + 0.65\, |F_s - F_c| / v_s

    (b_v + F_s / v_w at v = 0 when F_s >= F_c). With F_c = F_s = 0 it is b_v.

    Parameters
    ----------
    P : dict
        The generated code's parameters by name: ``b_v`` [N/(m/s)], ``F_c``, ``F_s`` [N], ``v_s``, ``v_w`` [m/s].

    Returns
    -------
    casadi.SX
        The bound [N/(m/s)].
    """
    F_c, F_s = ca.fabs(P["F_c"]), ca.fabs(P["F_s"])
    return (ca.fabs(P["b_v"]) + ca.fmax(F_c, F_s) / P["v_w"]
            + STRIBECK_SLOPE * ca.fabs(P["F_s"] - P["F_c"]) / P["v_s"])


def friction_rate(P: dict[str, ca.SX]) -> ca.SX:
    """The seal friction's fastest mode [1/s]: :func:`friction_slope` without the viscous b_v, over M.

    The viscous part is left to the stiffness check, as before the seal friction existed (b_v / M = 15
    1/s at Table I): a carriage too light for RK4 stays a simulator failure rather than a run that
    silently takes 32 sub-steps.

    Parameters
    ----------
    P : dict
        As :func:`friction_slope`, and the moving mass ``M`` [kg].

    Returns
    -------
    casadi.SX
        (max(abs(F_c), abs(F_s)) / v_w + STRIBECK_SLOPE abs(F_s - F_c) / v_s) / M [1/s].
    """
    return (friction_slope(P) - ca.fabs(P["b_v"])) / P["M"]


def lugre_rate(P: dict[str, ca.SX], speed: ca.SX) -> ca.SX:
    r"""A bound on the fastest mode [1/s] of the LuGre truth's carriage and bristles at speed ``speed``.

    Linearised in (v, w = omega z), omega = sqrt(sigma0 / M), with a = sigma0 abs(v) / g_min the bristles'
    relaxation rate and :math:`|\partial \dot z / \partial v| \le 2` (abs(z) <= g / sigma0): the
    infinity norm of the Jacobian,

    .. math:: \max\big(2\omega + a,\ (2\sigma_1 + |b_v|) / M + \omega + \sigma_1 a / (M \omega)\big)

    bounds every eigenvalue. The pneumatic spring and the stops are the stiffness check's.

    Parameters
    ----------
    P : dict
        The generated code's parameters by name: ``M`` [kg], ``b_v`` [N/(m/s)], ``F_c``, ``F_s`` [N],
        ``sigma0`` [N/m], ``sigma1`` [N s/m].
    speed : casadi.SX
        abs(v) the bound is for [m/s].

    Returns
    -------
    casadi.SX
        The bound [1/s].
    """
    M, s1 = P["M"], P["sigma1"]
    # why the floors: run_friction_rate evaluates this for the static map too (sigma0 = 0, F_c = 0 allowed),
    # where it must not divide by zero; a LuGre truth has sigma0 ~ 1e5 N/m and F_c, F_s > 0
    s0 = ca.fmax(ca.fabs(P["sigma0"]), 1.0)
    omega = ca.sqrt(s0 / M)
    a = s0 * speed / ca.fmax(ca.fmin(ca.fabs(P["F_c"]), ca.fabs(P["F_s"])), 1e-6)
    return ca.fmax(2.0 * omega + a, (2.0 * ca.fabs(s1) + ca.fabs(P["b_v"])) / M + omega + ca.fabs(s1) * a / (M * omega))


def run_friction_rate(P: dict[str, ca.SX], speed: ca.SX) -> ca.SX:
    """The rate the sub-steps must resolve [1/s]: :func:`lugre_rate` at ``speed`` for a LuGre truth
    (sigma0 > 0), else :func:`friction_rate` (the static map's, the same at every speed).

    Parameters
    ----------
    P : dict
        As :func:`friction_rate` and :func:`lugre_rate`.
    speed : casadi.SX
        abs(v) [m/s] (LuGre only).

    Returns
    -------
    casadi.SX
        The rate [1/s].
    """
    return ca.if_else(P["sigma0"] > 0, lugre_rate(P, speed), friction_rate(P))


def friction_substeps(params: Params, P: dict[str, ca.SX], v: ca.SX | float = 0.0) -> ca.SX:
    """RK4 steps per sample that keep h x the friction's rate <= :data:`FRICTION_H_RATE`.

    Parameters
    ----------
    params : Params
        Design parameters (the sample time Ts [s]).
    P : dict
        As :func:`run_friction_rate`.
    v : casadi.SX or float
        Velocity at the sample [m/s]: a LuGre truth's count is for 2 abs(v) + :data:`LUGRE_V_MARGIN`.

    Returns
    -------
    casadi.SX
        Ts x rate / FRICTION_H_RATE [steps per sample, real; the integrator rounds up to a level].
    """
    return run_friction_rate(P, 2.0 * ca.fabs(v) + LUGRE_V_MARGIN) * params.controller.Ts / FRICTION_H_RATE


def sim_fail_bits(params: Params, P: dict[str, ca.SX], x: ca.SX, h: ca.SX | float | None = None,
                  near: ca.SX | float = 0.0) -> ca.SX:
    """Sum of the :data:`SIM_FAIL_CRITERIA` bits that plant state ``x`` fails (0: none).

    Parameters
    ----------
    params : Params
        Design parameters (plant limits, supply pressure, v_max).
    P : dict
        The generated code's parameters by name (the truth spread ``M``, ``V0``, ``S`` and the friction
        ``b_v``, ``F_c``, ``F_s``, ``v_s``, ``v_w``).
    x : casadi.SX
        Plant state (p_N [Pa], p_P [Pa], v [m/s], y [m]).
    h : casadi.SX or float, optional
        The RK4 sub-step [s] about to be taken from ``x`` (None: no step, e.g. the final state).
    near : casadi.SX or float
        Whether the end stop's stiffness is part of that step.

    Returns
    -------
    casadi.SX
        The failed criteria's bits, summed.
    """
    pl, dom = params.plant, params.domain
    p_N, p_P, v, y = x[0], x[1], x[2], x[3]
    # Every test below is written "not (within range)" so that a NaN also fails it.
    finite = _finite(x)
    p_hi = FAIL_P_FACTOR * params.valve.p_s
    p_ok = ca.logic_and(ca.logic_and(p_N >= 0, p_N <= p_hi), ca.logic_and(p_P >= 0, p_P <= p_hi))
    V_P, V_N = P["V0"] + P["S"] * y, P["V0"] - P["S"] * y
    V_ok = ca.logic_and(V_P > 0, V_N > 0)
    y_ok = ca.fabs(y) <= pl.y_stop + FAIL_Y_PENETRATION
    v_ok = ca.fabs(v) <= FAIL_V_FACTOR * dom.v_max
    flags = [(ca.logic_not(finite), SIM_FAIL_NONFINITE),
             (ca.logic_and(finite, ca.logic_not(p_ok)), SIM_FAIL_PRESSURE),
             (ca.logic_and(finite, ca.logic_not(V_ok)), SIM_FAIL_VOLUME),
             (ca.logic_and(finite, ca.logic_not(y_ok)), SIM_FAIL_STROKE),
             (ca.logic_and(finite, ca.logic_not(v_ok)), SIM_FAIL_VELOCITY)]
    if h is not None:
        # Linearised mechanics M s^2 + c s + K: K = pneumatic spring k S^2 (p_P / V_P + p_N / V_N) plus
        # the stop's k_stop near it, c = b_v (+ c_stop). Every mode lies in |h lambda| <= RK4_STABILITY,
        # i.e. |lambda| <= L = RK4_STABILITY / h, iff: complex roots, |lambda|^2 = K / M <= L^2; real
        # roots, both in [-L, 0]: the vertex -c / 2M >= -L and the polynomial at s = -L is >= 0.
        # (No sqrt, no fmax: each would be a libm call per sample.)
        M, S = P["M"], P["S"]
        Vp = ca.if_else(V_P > 0, V_P, 1.0)  # why: both if_else branches are evaluated; avoid p / 0
        Vn = ca.if_else(V_N > 0, V_N, 1.0)
        K = pl.k * S * S * (p_P / Vp + p_N / Vn) + ca.if_else(near, pl.k_stop, 0.0)
        # the friction's slope is velocity feedback: its bound enters as damping (b_v when F_c = F_s = 0); a
        # LuGre truth's bristle modes are the friction check's (lugre_rate), its viscous b_v is here
        c = ca.if_else(P["sigma0"] > 0, ca.fabs(P["b_v"]), friction_slope(P)) + ca.if_else(near, pl.c_stop, 0.0)
        L = RK4_STABILITY / h
        stiff_ok = ca.logic_and(ca.logic_and(K <= M * L * L, c <= 2.0 * M * L), M * L * L - c * L + K >= 0)
        flags.append((ca.logic_and(ca.logic_and(finite, ca.logic_and(p_ok, V_ok)), ca.logic_not(stiff_ok)),
                      SIM_FAIL_STIFF))
        # why a margin: the chosen sub-step count is >= friction_substeps, so h x rate <= FRICTION_H_RATE up
        # to rounding; only a run that needed more than Config.max_substeps exceeds it.
        resolved = h * run_friction_rate(P, ca.fabs(v)) <= FRICTION_H_RATE * (1.0 + 1e-9)
        flags.append((ca.logic_not(resolved), SIM_FAIL_FRICTION))
    return _bits(flags)


def _bits(flags: list[tuple[ca.SX, int]]) -> ca.SX:
    total = ca.SX(0)
    for cond, bit in flags:
        total = total + ca.if_else(cond, float(bit), 0.0)
    return total


def update_sim_fail(A: dict[str, ca.SX], bits: ca.SX, k: ca.SX, x: ca.SX) -> dict[str, ca.SX]:
    """The failure accumulators after checking sample ``k``.

    Parameters
    ----------
    A : dict
        :data:`SIM_FAIL_ACC_NAMES` -> accumulator before the sample.
    bits : casadi.SX
        The criteria the sample failed (:func:`sim_fail_bits`).
    k : casadi.SX
        Sample index.
    x : casadi.SX
        Plant state at the sample [Pa, Pa, m/s, m].

    Returns
    -------
    dict
        :data:`SIM_FAIL_ACC_NAMES` -> accumulator after the sample.
    """
    failed = bits > 0
    first = ca.logic_and(failed, A["k_sim_fail"] < 0)
    return {
        "n_nonfinite": A["n_nonfinite"] + ca.if_else(_finite(x), 0.0, 1.0),
        "n_sim_fail": A["n_sim_fail"] + ca.if_else(failed, 1.0, 0.0),
        "k_sim_fail": ca.if_else(first, k, A["k_sim_fail"]),
        "sim_fail_bits": ca.if_else(first, bits, A["sim_fail_bits"]),
    }


def describe_sim_fail(bits: float) -> str:
    """The names of the :data:`SIM_FAIL_CRITERIA` in ``bits`` (as accumulated in ``sim_fail_bits``)."""
    b = int(bits) if math.isfinite(bits) else 0
    return ", ".join(name for bit, name in SIM_FAIL_CRITERIA if b & bit) or "none"
