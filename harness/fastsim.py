"""Fast compiled closed-loop simulator: plant integrator + controller in one generated C function.

One sample of the closed loop (sensors, controller step, fixed-step integration of the truth plant
over the 1 ms hold, in-loop metric accumulators) is a CasADi SX Function. ``mapaccum`` chains it
over a decimation block and again over the run, the controller's ``init`` is composed in front, and
the whole run is code-generated to C, compiled with gcc (:data:`DEFAULT_FLAGS`) into
``build/fastsim/<hash of the source>/`` and called through ctypes on CasADi's C API (casadi.external
would convert the inputs to DM, which costs more than the run). One call from Python simulates one run.

Everything that varies inside a campaign is a runtime input (see :data:`PARAM_NAMES`): the truth
plant spread, t_F, the reference, the force, the sensors' quantisation step, pressure offset and
delay, and the initial pressures; the per-sample sensor noise is an input array
(:data:`NOISE_NAMES`). The sines of the reference and of the force are advanced by exact rotations
inside the loop. What changes the generated code is a :class:`Config`: controller kind, valve,
sensor kind, largest delay, run length, decimation and the integrator sub-steps.

Sensors: the two kinds of ``harness.simulate.Sensors``, sample for sample. ``"ideal"``: exact p_N,
p_P, v, y and dv/dt at the sample. ``"bench"``: y plus the noise input, quantised to ``y_quant``
(round to nearest); p_N + noise - ``p_offset`` and p_P + noise + ``p_offset``; v and a are NaN (no
sensor: the configured step must not read them, see ``control_law.measured_fields``). Either kind is
delayed by ``delay`` samples (0 .. ``Config.max_delay``): the controller at sample k reads the sensor
sample of k - delay, the first one (k = 0) until then. :func:`harness_noise` is the noise stream
``Sensors(kind="bench", seed=seed)`` draws, and :func:`sensor_inputs` turns a ``Sensors`` into this
simulator's inputs.

Integrator: classical RK4, ``substeps`` = 2 steps per sample (h = 0.5 ms; input held, F_ext at the
stage times). Measured closed-loop position difference to the CVODES reference (proposed controller,
paper experiments, 5 s): 2.9e-7 m with 1 step, 1.9e-8 m with 2, 4 or 8 (the reference's own floor),
for both the poly and the ISO valve. No implicit scheme is needed off the end stops: the pressure
dynamics are mild (pneumatic spring ~150 rad/s, h lambda ~ 0.07), and the ISO square root at
p -> p_s only makes an explicit step overshoot the supply pressure by ~(h k)^2 ~ 1 Pa. The stiff part
is the end stops (fast eigenvalue (c + sqrt(c^2 - 4 k M)) / 2M: -5.3e3 1/s at M = 3.4 kg, -6.8e3 1/s
at 2.72 kg): h = 0.5 ms leaves RK4's stability interval (h |lambda| <= 2.785) below M = 3.27 kg, and
such a run blew up on the stop. So a sample that may touch a stop (|y| + |v| Ts + CONTACT_MARGIN >=
y_stop) is integrated with ``contact_substeps`` = 16 steps instead (h = 62.5 us, stable well below
M ~ 1 kg; 8 steps left 7.4 um at the first contact sample of the test's 6 kN push with the tuned
controller, 16 steps 0.27 um) through a CasADi switch, which evaluates only the branch taken: a run
that stays off the stops costs what it did.

The simulated controller is the shipped one: the generated C is compiled as CasADi emits it (libm
fmax/fmin, exactly as in generated/), with flags that do not change floating-point semantics.

Simulator failure: every sample checks the plant state it starts from, and the step it is about to
take, against :data:`SIM_FAIL_CRITERIA` (non-finite; a pressure < 0 or > FAIL_P_FACTOR p_s; a chamber
volume V0 +/- S y <= 0, where the model is singular; |y| beyond y_stop + FAIL_Y_PENETRATION, which the
stops' spring-damper makes physically impossible; |v| > FAIL_V_FACTOR v_max; a sub-step outside RK4's
stability interval for the linearised mechanics, pneumatic spring plus the stop when near it), and
the final state is checked too. The stability check covers the mechanical modes only (the valve
flow's own stiffness, h lambda ~ 0.07 at Table I, has an unbounded derivative at p -> p_s for the ISO
valve, so a Jacobian-based check would flag sound steps): a flow-driven blow-up is caught by its
consequences (pressure range, non-finite). The accumulators count the failing samples
(``n_sim_fail``), the first one (``k_sim_fail``, -1 if none) and which criteria it failed
(``sim_fail_bits``); :meth:`FastRun.metrics` then reports every other metric as NaN: a broken run is
never kept as data. Example: a truth plant whose chamber bottom V0 / S lies inside the stroke (the
campaign's former V0 spread, 0.9 V0, allowed 66 mm < y_stop = 74 mm; it now keeps V0 / S >= y_stop +
1 mm) driven there: the pneumatic spring's
1 / V stiffness grows without bound as V -> 0, CVODES stops with mxstep at V ~ 0.5 % V0 and RK4 steps
across V = 0 into a negative volume; the run fails "RK4 step unstable" one sample before that.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from design import control_law
from design.params import Params
from design.plant import truth_rhs

ROOT = Path(__file__).resolve().parents[1]
CACHE_DIR = ROOT / "build" / "fastsim"

SPREAD_NAMES = ("M", "b_v", "V0", "S", "T", "phi_scale", "psi_scale")
PARAM_NAMES = SPREAD_NAMES + (
    "t_F",         # s    predefined convergence time passed to init
    "ref_amp",     # m    y_ref = ref_offset + ref_amp sin(ref_omega t)
    "ref_omega",   # rad/s
    "ref_offset",  # m
    "F_amp",       # N    F_ext = F_amp sin(F_omega t)
    "F_omega",     # rad/s
    "y_quant",     # m    position quantisation step (0: none); bench sensors only
    "p_offset",    # Pa   pressure calibration offset: p_N reads -p_offset, p_P +p_offset; bench sensors only
    "delay",       # samples  measurement delay, an integer in [0, Config.max_delay] (both kinds)
    "p0_N",        # Pa   initial chamber pressures (leak equilibrium of the truth valve)
    "p0_P",        # Pa
)
# Additive per-sample sensor noise [m, Pa, Pa] (bench sensors; ideal ones ignore it).
NOISE_NAMES = ("y_noise", "p_N_noise", "p_P_noise")
# Sines of the reference and the force, advanced by an exact rotation each sample (no sin() in the
# loop, and no per-sample arrays to build in numpy: both cost as much as the simulation itself).
PHASOR_NAMES = ("sin_ref", "cos_ref", "sin_F", "cos_F")
PLANT_NAMES = ("p_N", "p_P", "v", "y")
# In-loop metric accumulators (every sample, independent of the recording decimation).
ACC_NAMES = (
    "u_last", "tv_u", "energy_u2", "n_sat", "n_phi_floor", "max_sigma", "max_sigma_after_tF",
    "max_sigma_after_tF_0.1", "ssq_after_tF", "n_after_tF", "sigma_tF", "xs_tF_norm", "p_min", "p_max",
    "y_absmax", "n_nonfinite", "n_sim_fail", "k_sim_fail", "sim_fail_bits",
)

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
SIM_FAIL_CRITERIA = ((SIM_FAIL_NONFINITE, "non-finite state"), (SIM_FAIL_PRESSURE, "pressure out of range"),
                     (SIM_FAIL_VOLUME, "chamber volume <= 0"), (SIM_FAIL_STROKE, "far beyond the end stop"),
                     (SIM_FAIL_VELOCITY, "absurd velocity"), (SIM_FAIL_STIFF, "RK4 step unstable"))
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
# A sample starting within |v| Ts + this of a stop may reach it: covers 0.5 a Ts^2 for |a| <= 2000 m/s^2
# (S p_s / M + F_ext / M ~ 1.3e3 m/s^2 at the campaign's lightest 2.72 kg).
CONTACT_MARGIN = 1e-3  # m


def delay_names(max_delay: int) -> tuple[str, ...]:
    """The sensor delay line: ``d<j>_<field>`` is the sensor sample of k - j (j = 1 .. max_delay)."""
    return tuple(f"d{j}_{n}" for j in range(1, max_delay + 1) for n in control_law.MEAS_NAMES)


def state_names(max_delay: int = 1) -> tuple[str, ...]:
    """Names of the accumulated closed-loop state: plant, controller, sensor delay line, sample index, metrics.

    Built from ``control_law.STATE_NAMES`` each call: the controller's layout may grow.
    """
    return (PLANT_NAMES + tuple("c_" + n for n in control_law.STATE_NAMES) + delay_names(max_delay) + ("k",)
            + PHASOR_NAMES + ACC_NAMES)


def rec_names() -> tuple[str, ...]:
    """Names of one recorded sample (columns of :attr:`FastRun.rec`)."""
    return (("t",) + PLANT_NAMES + ("u",) + tuple("m_" + n for n in control_law.MEAS_NAMES)
            + control_law.REF_NAMES + control_law.DIAG_NAMES)


SENSOR_KINDS = ("ideal", "bench")  # as harness.simulate.SENSOR_KINDS
MAX_DELAY = 10  # samples: harness.simulate.Sensors' range


@dataclass(frozen=True)
class Config:
    """What the generated code depends on (besides the design parameters baked into the controller).

    ``sensors``: ``"ideal"`` or ``"bench"``, the kinds of ``harness.simulate.Sensors`` (see the
    module docstring); ``"bench"`` needs an estimator in the step (``[estimator] kind`` other than
    ``"measured"``: there is no velocity or acceleration sensor). ``max_delay``: the longest
    measurement delay a run may ask for (its ``delay`` input; the delay line holds 5 state entries per
    sample of delay). ``decimation``: record every n-th sample. ``substeps``: RK4 steps per sample off
    the end stops; ``contact_substeps`` (a multiple of it) near one (see the module docstring); equal
    values disable the switch.
    """

    kind: str = "proposed"
    valve: str = "poly"
    sensors: str = "ideal"
    max_delay: int = 1
    n_samples: int = 20000
    decimation: int = 10
    substeps: int = 2
    contact_substeps: int = 16

    def __post_init__(self) -> None:
        if self.kind not in ("proposed", "ism"):
            raise ValueError(f"Config.kind = {self.kind!r}: allowed values are ['proposed', 'ism']")
        if self.valve not in ("poly", "iso"):
            raise ValueError(f"Config.valve = {self.valve!r}: allowed values are ['poly', 'iso']")
        if self.sensors not in SENSOR_KINDS:
            raise ValueError(f"Config.sensors = {self.sensors!r}: allowed values are {list(SENSOR_KINDS)}")
        if not (isinstance(self.max_delay, int) and 0 <= self.max_delay <= MAX_DELAY):
            raise ValueError(f"Config.max_delay = {self.max_delay!r}: allowed range is 0 .. {MAX_DELAY}")
        for name in ("n_samples", "decimation", "substeps", "contact_substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Config.{name} = {getattr(self, name)!r}: allowed range is [1, inf)")
        if self.contact_substeps % self.substeps:
            raise ValueError(f"Config.contact_substeps = {self.contact_substeps}: must be a multiple of substeps "
                             f"= {self.substeps}")
        if self.n_samples % self.decimation:
            raise ValueError(f"Config.n_samples = {self.n_samples}: must be a multiple of decimation "
                             f"= {self.decimation}")


def default_inputs(params: Params, *, t_F: float = 2.0, ref_amp: float = 0.04, ref_omega: float = 1.0,
                   ref_offset: float = 0.0, F_amp: float = 500.0, F_omega: float = 0.5, y_quant: float = 0.0,
                   p_offset: float = 0.0, delay: int = 0, p0: float | None = None, **spread: float) -> np.ndarray:
    """The runtime parameter vector (ordered as :data:`PARAM_NAMES`); spread defaults to Table I.

    ``p0`` defaults to the leak equilibrium of the ``poly`` valve; pass the valve's own (see
    ``harness.simulate.leak_equilibrium``) for ``iso``.
    """
    unknown = sorted(set(spread) - set(SPREAD_NAMES))
    if unknown:
        raise ValueError(f"spread[{unknown[0]!r}]: unknown; allowed are {', '.join(SPREAD_NAMES)}")
    pl = params.plant
    if p0 is None:
        from harness.simulate import leak_equilibrium

        p0 = leak_equilibrium(params, "poly")
    vals = {"M": pl.M, "b_v": pl.b_v, "V0": pl.V0, "S": pl.S, "T": pl.T, "phi_scale": 1.0, "psi_scale": 1.0}
    vals.update(spread)
    vals.update(t_F=t_F, ref_amp=ref_amp, ref_omega=ref_omega, ref_offset=ref_offset, F_amp=F_amp, F_omega=F_omega,
                y_quant=y_quant, p_offset=p_offset, delay=delay, p0_N=p0, p0_P=p0)
    return np.array([float(vals[n]) for n in PARAM_NAMES])


def n_force(cfg: Config) -> int:
    """Force values per sample: F_ext at the finest RK4 stage times t_k + j h / 2, j = 0 .. 2 contact_substeps.

    The coarse integrator uses every (contact_substeps / substeps)-th of them.
    """
    return 2 * cfg.contact_substeps + 1


def c_param_names(cfg: Config) -> tuple[str, ...]:
    """Parameters the generated code reads: the spread, t_F, the sensor settings, the initial pressures,
    the phasors' amplitudes and rotations (cos, sin of omega Ts) and the force's stage offsets (cos, sin
    of omega tau_j)."""
    stages = tuple(f"F_tau_{cs}{j}" for j in range(1, n_force(cfg)) for cs in "cs")
    return (SPREAD_NAMES + ("t_F", "y_quant", "p_offset", "delay", "p0_N", "p0_P", "ref_amp", "ref_omega",
                            "ref_offset", "ref_rot_c", "ref_rot_s", "F_amp", "F_rot_c", "F_rot_s") + stages)


def input_names(cfg: Config) -> tuple[str, ...]:
    """Rows of the per-sample input array of the generated code."""
    return NOISE_NAMES


def _sense(params: Params, cfg: Config, P: dict[str, ca.SX], x: ca.SX, noise: ca.SX, F: ca.SX,
           spread: dict[str, ca.SX]) -> ca.SX:
    """The sensor sample at the sample (force F there), before the delay: MEAS_NAMES as
    ``harness.simulate.Sensors.measure`` forms it."""
    if cfg.sensors == "ideal":
        a = truth_rhs(params, x, 0.0, F, cfg.valve, spread=spread)[2]  # dv/dt does not depend on u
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
         spread: dict[str, ca.SX], k1_first: ca.SX | None = None) -> ca.SX:
    """Truth plant over one sample with u held: ``n_sub`` classical RK4 steps.

    ``F[j]`` is F_ext at t_k + j h / 2 (the stage times), j = 0 .. 2 n_sub; ``k1_first``: the rhs at
    (x, F[0]) if already computed.
    """
    h = params.controller.Ts / n_sub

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

    ``k1``: the rhs at the sample (computed with the measurement, which shares most of it).
    """
    x, k1, u = ca.SX.sym("x", 4), ca.SX.sym("k1", 4), ca.SX.sym("u")
    sF, cF = ca.SX.sym("sin_F"), ca.SX.sym("cos_F")
    p = ca.SX.sym("p", len(cpn))
    P = {n: p[i] for i, n in enumerate(cpn)}
    stride = cfg.contact_substeps // n_sub  # why: the force parameters are on the finest stage grid
    F = [P["F_amp"] * sF] + [P["F_amp"] * (sF * P[f"F_tau_c{j}"] + cF * P[f"F_tau_s{j}"])
                             for j in range(stride, n_force(cfg), stride)]
    x_next = _rk4(params, cfg.valve, n_sub, x, u, F, {n: P[n] for n in SPREAD_NAMES}, k1_first=k1)
    # cse: the RK4 stages share subexpressions (e.g. the force at t + h/2) that SX does not merge itself.
    return ca.Function(f"fastsim_rk4_{n_sub}", [x, k1, u, sF, cF, p], [x_next], {"cse": True})


def _near_stop(params: Params, x: ca.SX) -> ca.SX:
    """True if the sample starting at ``x`` may reach an end stop (see :data:`CONTACT_MARGIN`)."""
    Ts = params.controller.Ts
    return ca.fabs(x[3]) + ca.fabs(x[2]) * Ts + CONTACT_MARGIN >= params.plant.y_stop


def _sim_fail_bits(params: Params, P: dict[str, ca.SX], x: ca.SX, h: ca.SX | float | None = None,
                   near: ca.SX | float = 0.0) -> ca.SX:
    """Sum of the :data:`SIM_FAIL_CRITERIA` bits that plant state ``x`` fails (0: none).

    ``h``: the RK4 sub-step about to be taken from ``x`` (None: no step, e.g. the final state);
    ``near``: whether the end stop's stiffness is part of that step.
    """
    pl, dom = params.plant, params.domain
    p_N, p_P, v, y = x[0], x[1], x[2], x[3]
    # fabs(x) <= DBL_MAX is false for NaN and +/-Inf (CasADi folds x == x, not this); every test
    # below is written "not (within range)" so that a NaN also fails it.
    finite = ca.SX(1)
    for i in range(4):
        finite = ca.logic_and(finite, ca.fabs(x[i]) <= sys.float_info.max)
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
        c = P["b_v"] + ca.if_else(near, pl.c_stop, 0.0)
        L = RK4_STABILITY / h
        stiff_ok = ca.logic_and(ca.logic_and(K <= M * L * L, c <= 2.0 * M * L), M * L * L - c * L + K >= 0)
        flags.append((ca.logic_and(ca.logic_and(finite, ca.logic_and(p_ok, V_ok)), ca.logic_not(stiff_ok)),
                      SIM_FAIL_STIFF))
    return _bits(flags)


def _bits(flags: list[tuple[ca.SX, int]]) -> ca.SX:
    total = ca.SX(0)
    for cond, bit in flags:
        total = total + ca.if_else(cond, float(bit), 0.0)
    return total


def _update_sim_fail(A: dict[str, ca.SX], bits: ca.SX, k: ca.SX, x: ca.SX) -> dict[str, ca.SX]:
    """The failure accumulators after checking sample ``k`` (state ``x``, failed criteria ``bits``)."""
    failed = bits > 0
    first = ca.logic_and(failed, A["k_sim_fail"] < 0)
    finite = ca.SX(1)
    for i in range(4):
        finite = ca.logic_and(finite, ca.fabs(x[i]) <= sys.float_info.max)
    return {
        "n_nonfinite": A["n_nonfinite"] + ca.if_else(finite, 0.0, 1.0),
        "n_sim_fail": A["n_sim_fail"] + ca.if_else(failed, 1.0, 0.0),
        "k_sim_fail": ca.if_else(first, k, A["k_sim_fail"]),
        "sim_fail_bits": ca.if_else(first, bits, A["sim_fail_bits"]),
    }


def describe_sim_fail(bits: float) -> str:
    """The names of the :data:`SIM_FAIL_CRITERIA` in ``bits`` (as accumulated in ``sim_fail_bits``)."""
    b = int(bits) if math.isfinite(bits) else 0
    return ", ".join(name for bit, name in SIM_FAIL_CRITERIA if b & bit) or "none"


def _status_bit(status: ca.SX, bit: int) -> ca.SX:
    return ca.fmod(ca.floor(status / bit), 2) >= 1


@dataclass
class Functions:
    """The symbolic pieces: per-sample ``step``, the whole-run ``run``, and their sizes."""

    step: ca.Function
    run: ca.Function
    n_state: int
    n_rec: int


def build(params: Params, cfg: Config) -> Functions:
    """Build the per-sample Function and the whole-run Function ``run(p, W) -> (X_final, REC)``.

    ``p``: :func:`c_param_names`; ``W``: len(input_names(cfg)) x n_samples (the sensor noise);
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
    spread = {n: P[n] for n in SPREAD_NAMES}
    X = ca.SX.sym("X", nx)
    w = ca.SX.sym("w", nw)
    x, c, line, k = X[0:4], X[4:4 + nc], X[4 + nc:4 + nc + nd], X[4 + nc + nd]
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

    meas, line_next = _delay(cfg, P, _sense(params, cfg, P, x, noise, F0, spread), line)
    assert meas.numel() == nm
    u, c_next, diag = ctrl.step(c, meas, ref)
    # The first RK4 stage is evaluated here: with ideal sensors it shares dv/dt with the measurement.
    k1 = truth_rhs(params, x, u, F0, cfg.valve, spread=spread)
    near = _near_stop(params, x)  # why also without the switch: the stability check includes the stop
    h = ca.if_else(near, Ts / cfg.contact_substeps, Ts / cfg.substeps)
    fail_bits = _sim_fail_bits(params, P, x, h, near)

    # Metrics as harness.simulate.metrics, accumulated at every sample from the state the sample starts at.
    status = diag[control_law.DIAG_NAMES.index("status")]
    sigma = x[3] - ref[0]
    asig = ca.fabs(sigma)
    tF = P["t_F"]
    after = t > tF
    after01 = t > tF + 0.1
    k_tf = ca.fmin(ca.floor(tF / Ts + 0.5), cfg.n_samples - 1)
    at_tf = k == k_tf
    xs_norm = ca.norm_2(diag[0:3])
    acc = {
        "u_last": u,
        "tv_u": A["tv_u"] + ca.if_else(k > 0, ca.fabs(u - A["u_last"]), 0.0),
        "energy_u2": A["energy_u2"] + Ts * u * u,
        "n_sat": A["n_sat"] + ca.if_else(_status_bit(status, control_law.STATUS_SATURATED), 1.0, 0.0),
        "n_phi_floor": A["n_phi_floor"] + ca.if_else(_status_bit(status, control_law.STATUS_PHI_FLOOR), 1.0, 0.0),
        "max_sigma": ca.fmax(A["max_sigma"], asig),
        "max_sigma_after_tF": ca.if_else(after, ca.fmax(A["max_sigma_after_tF"], asig), A["max_sigma_after_tF"]),
        "max_sigma_after_tF_0.1": ca.if_else(after01, ca.fmax(A["max_sigma_after_tF_0.1"], asig),
                                             A["max_sigma_after_tF_0.1"]),
        "ssq_after_tF": A["ssq_after_tF"] + ca.if_else(after, sigma * sigma, 0.0),
        "n_after_tF": A["n_after_tF"] + ca.if_else(after, 1.0, 0.0),
        "sigma_tF": ca.if_else(at_tf, asig, A["sigma_tF"]),
        "xs_tF_norm": ca.if_else(at_tf, xs_norm, A["xs_tF_norm"]),
        "p_min": ca.fmin(A["p_min"], ca.fmin(x[0], x[1])),
        "p_max": ca.fmax(A["p_max"], ca.fmax(x[0], x[1])),
        # why not fmax: a libm call, and if_else keeps the largest *finite* |y| (NaN compares false)
        "y_absmax": ca.if_else(ca.fabs(x[3]) > A["y_absmax"], ca.fabs(x[3]), A["y_absmax"]),
        **_update_sim_fail(A, fail_bits, k, x),
    }
    rest_next = ca.vertcat(c_next, line_next, k + 1, *phasors_next, *[acc[n] for n in ACC_NAMES])
    rec = ca.vertcat(t, x, u, meas, ref, diag)
    # Everything but the plant integration is one SX function (cse: one evaluation of shared terms).
    pre = ca.Function("fastsim_pre", [X, p, w], [u, k1, near, rest_next, rec], {"cse": True})

    # The plant step: the contact integrator only on samples that may reach a stop. A CasADi switch
    # (not if_else on SX, which evaluates both branches) so that the off-stop samples do not pay for it.
    coarse = _integrator(params, cfg, cfg.substeps, cpn)
    if cfg.contact_substeps != cfg.substeps:
        integrate = ca.Function.if_else("fastsim_integrate", _integrator(params, cfg, cfg.contact_substeps, cpn),
                                        coarse)
    Xm, pmx, wm = ca.MX.sym("X", nx), ca.MX.sym("p", p.numel()), ca.MX.sym("w", nw)
    u_m, k1_m, near_m, rest_m, rec_m = pre(Xm, pmx, wm)
    phasor = [Xm[names.index(n)] for n in ("sin_F", "cos_F")]
    if cfg.contact_substeps != cfg.substeps:
        x_next = integrate(near_m, Xm[0:4], k1_m, u_m, *phasor, pmx)
    else:
        x_next = coarse(Xm[0:4], k1_m, u_m, *phasor, pmx)
    step = ca.Function("fastsim_step", [Xm, pmx, wm], [ca.vertcat(x_next, rest_m), rec_m], ["X", "p", "w"],
                       ["X_next", "rec"])

    # Decimation block: D samples, keep the final state and the first sample's record.
    D = cfg.decimation
    inner = step.mapaccum("fastsim_block_map", D)
    Xb, pb, wb = ca.MX.sym("X", nx), ca.MX.sym("p", p.numel()), ca.MX.sym("w", nw, D)
    Xs, recs = inner(Xb, pb, wb)
    block = ca.Function("fastsim_block", [Xb, pb, wb], [Xs[:, D - 1], recs[:, 0]])
    outer = block.mapaccum("fastsim_outer", cfg.n_samples // D)

    # The final state (after the last sample) is checked as well; no step is taken from it.
    Xf = ca.SX.sym("X", nx)
    Af = {n: Xf[ia[n]] for n in ACC_NAMES}
    upd = _update_sim_fail(Af, _sim_fail_bits(params, P, Xf[0:4]), Xf[names.index("k")], Xf[0:4])
    Xf_out = ca.SX(Xf)
    for n, v in upd.items():
        Xf_out[ia[n]] = v
    finish = ca.Function("fastsim_finish", [Xf, p], [Xf_out])

    # Whole run: first measurement -> controller init -> chained samples -> final check.
    pm = ca.MX.sym("p", p.numel())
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
    c0 = ctrl.init(pm[cpn.index("t_F")], meas0, ref0)[0]
    acc0 = {n: 0.0 for n in ACC_NAMES}
    acc0.update(p_min=np.inf, p_max=-np.inf, k_sim_fail=-1.0)
    X0 = ca.vertcat(x0, c0, line0, 0, 0, 1, 0, 1, *[acc0[n] for n in ACC_NAMES])
    Xall, REC = outer(X0, pm, W)
    run = ca.Function("fastsim_run", [pm, W], [finish(Xall[:, -1], pm), REC], ["p", "W"], ["X_final", "rec"])
    return Functions(step=step, run=run, n_state=nx, n_rec=int(rec.numel()))


# -fno-semantic-interposition lets gcc inline the generated helpers (casadi_sq, ...) in a -fPIC library;
# -fno-math-errno inlines sqrt (NaN semantics unchanged). No -march=native: a shared cache may serve other CPUs.
DEFAULT_FLAGS = ("-O3", "-fno-semantic-interposition", "-fno-math-errno")


@dataclass(frozen=True)
class Meta:
    """What a loader needs besides the library: stored as JSON next to it (workers read this)."""

    config: dict
    Ts: float
    state_names: list[str]
    rec_names: list[str]
    param_names: list[str]
    noise_names: list[str]
    source_hash: str
    lib: str = ""
    extra: dict = field(default_factory=dict)


def compile_library(params: Params, cfg: Config, cache_dir: Path = CACHE_DIR, *, cc: str = "gcc",
                    flags: tuple[str, ...] = DEFAULT_FLAGS) -> Path:
    """Generate C for ``cfg``, compile it into ``cache_dir/<hash>/`` (if not there yet); return the .so path.

    The cache key is the SHA-256 of the generated source (plus the compiler flags), so any change of
    the controller, the plant or the parameters gives a new library.
    """
    fns = build(params, cfg)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("fastsim_run.c", {"with_header": False})
        cg.add(fns.run)
        cg.generate(tmp + os.sep)
        src = Path(tmp, "fastsim_run.c").read_text()
    src = f"/* harness.fastsim {json.dumps(asdict(cfg))} */\n" + src
    key = hashlib.sha256((src + "\n" + cc + " " + " ".join(flags)).encode()).hexdigest()[:16]
    out = Path(cache_dir) / key
    lib = out / "fastsim_run.so"
    meta_path = out / "meta.json"
    if lib.exists() and meta_path.exists():
        return lib
    out.mkdir(parents=True, exist_ok=True)
    (out / "fastsim_run.c").write_text(src)
    tmp_lib = out / f"fastsim_run.{os.getpid()}.so"  # why: concurrent builders must not load a half-written file
    subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(tmp_lib), str(out / "fastsim_run.c"), "-lm"],
                   check=True, capture_output=True, text=True)
    os.replace(tmp_lib, lib)
    meta = Meta(config=asdict(cfg), Ts=params.controller.Ts, state_names=list(state_names(cfg.max_delay)),
                rec_names=list(rec_names()), param_names=list(c_param_names(cfg)), noise_names=list(input_names(cfg)),
                source_hash=key, lib=str(lib))
    meta_path.write_text(json.dumps(asdict(meta), indent=1))
    return lib


@dataclass(frozen=True)
class FastRun:
    """One run of the fast simulator. ``rec``: (n_samples / decimation, len(rec_names)), SI units."""

    rec: np.ndarray
    final: np.ndarray
    rec_names: tuple[str, ...]
    state_names: tuple[str, ...]
    Ts: float
    t_F: float

    def r(self, name: str) -> np.ndarray:
        """A recorded column by name (see :func:`rec_names`)."""
        return self.rec[:, self.rec_names.index(name)]

    def acc(self, name: str) -> float:
        """A final state entry / accumulator by name (see :func:`state_names`)."""
        return float(self.final[self.state_names.index(name)])

    @property
    def t(self) -> np.ndarray:
        return self.r("t")

    @property
    def y(self) -> np.ndarray:
        return self.r("y")

    @property
    def sim_failed(self) -> bool:
        """True if a sample failed a :data:`SIM_FAIL_CRITERIA` check: the run's figures are not data."""
        return self.acc("n_sim_fail") > 0

    def metrics(self) -> dict[str, float]:
        """The figures of ``harness.simulate.metrics``, from the every-sample accumulators.

        Returns
        -------
        dict
            ``sigma_tF`` ... ``time_phi_floor`` (NaN for all of them when the simulator failed: a
            blown-up integration is never kept as a result), and the failure record: ``sim_failure``
            (1.0 or 0.0), ``n_sim_fail`` (failing samples), ``t_sim_fail`` (time of the first one [s],
            NaN if none), ``sim_fail_bits`` (criteria it failed, see :func:`describe_sim_fail`) and
            ``n_nonfinite`` (samples with a non-finite plant state).
        """
        n_after = self.acc("n_after_tF")
        nan = float("nan")
        m = {
            "sigma_tF": self.acc("sigma_tF"),
            "xs_tF_norm": self.acc("xs_tF_norm"),
            "max_sigma_after_tF": self.acc("max_sigma_after_tF") if n_after > 0 else nan,
            "max_sigma_after_tF_0.1": self.acc("max_sigma_after_tF_0.1") if n_after > 0 else nan,
            "rms_sigma_after_tF": float(np.sqrt(self.acc("ssq_after_tF") / n_after)) if n_after > 0 else nan,
            "total_variation_u": self.acc("tv_u"),
            "energy_u2": self.acc("energy_u2"),
            "time_saturated": self.acc("n_sat") * self.Ts,
            "p_min": self.acc("p_min"),
            "p_max": self.acc("p_max"),
            "max_sigma": self.acc("max_sigma"),
            "y_absmax": self.acc("y_absmax"),
            "time_phi_floor": self.acc("n_phi_floor") * self.Ts,
        }
        failed = self.sim_failed
        if failed:
            # why: libm fmax/fmin drop NaN, so after a blow-up the accumulators hold finite but meaningless
            # values (e.g. the largest |y| before the state went NaN); none of them describes the controller.
            m = dict.fromkeys(m, nan)
        k_fail = self.acc("k_sim_fail")
        m.update(sim_failure=1.0 if failed else 0.0, n_sim_fail=self.acc("n_sim_fail"),
                 t_sim_fail=k_fail * self.Ts if k_fail >= 0 else nan, sim_fail_bits=self.acc("sim_fail_bits"),
                 n_nonfinite=self.acc("n_nonfinite"))
        return m


class FastSim:
    """A loaded fast-simulator library; construct with :meth:`load` (compile + load) or :meth:`from_path`.

    Each process loads its own copy (casadi Functions are not pickled): pass the library path.
    """

    def __init__(self, lib: Path | str) -> None:
        lib = Path(lib)
        meta = json.loads((lib.parent / "meta.json").read_text())
        self.lib = lib
        self.config = Config(**meta["config"])
        self.Ts = float(meta["Ts"])
        self.state_names = tuple(meta["state_names"])
        self.rec_names = tuple(meta["rec_names"])
        if (tuple(meta["param_names"]) != c_param_names(self.config)
                or tuple(meta["noise_names"]) != input_names(self.config)):
            raise ValueError(f"{lib}: built for another input layout; rebuild it")
        self._zeros: np.ndarray | None = None
        self._bind(lib)

    def _bind(self, lib: Path) -> None:
        # ctypes on the generated C API, not casadi.external: converting a 12 x 20000 numpy array to
        # a DM costs more than the simulation itself (28 ms vs 17 ms for 20 s).
        dll = ctypes.CDLL(str(lib))
        self._dll = dll
        ci = ctypes.c_longlong
        dll.fastsim_run_sparsity_in.restype = ctypes.POINTER(ci)
        dll.fastsim_run_sparsity_out.restype = ctypes.POINTER(ci)
        dll.fastsim_run_sparsity_in.argtypes = dll.fastsim_run_sparsity_out.argtypes = [ci]

        def shape(sp: ctypes._Pointer) -> tuple[int, int]:
            nrow, ncol = int(sp[0]), int(sp[1])
            # CasADi writes dense patterns compactly as {nrow, ncol, 1} (a CCS colind starts with 0).
            if int(sp[2]) != 1 and int(sp[2 + ncol]) != nrow * ncol:
                raise ValueError(f"{lib}: expected dense inputs/outputs")
            return nrow, ncol

        self._in_shapes = [shape(dll.fastsim_run_sparsity_in(i)) for i in range(2)]
        self._out_shapes = [shape(dll.fastsim_run_sparsity_out(i)) for i in range(2)]
        sz = [ci() for _ in range(4)]
        dll.fastsim_run_work(*[ctypes.byref(v) for v in sz])
        n_arg, n_res, n_iw, n_w = (int(v.value) for v in sz)
        self._arg = (ctypes.c_void_p * max(n_arg, 2))()
        self._res = (ctypes.c_void_p * max(n_res, 2))()
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        dll.fastsim_run.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        dll.fastsim_run.restype = ctypes.c_int

    def call(self, pc: np.ndarray, Wt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Call the generated function on (C parameters, n x nw inputs): (X_final, REC n_rec x m)."""
        pc = np.ascontiguousarray(pc, dtype=float)
        Wt = np.ascontiguousarray(Wt, dtype=float)  # row-major n x nw is the column-major nw x n it reads
        if pc.size != self._in_shapes[0][0] or Wt.shape != self._in_shapes[1][::-1]:
            raise ValueError(f"inputs {pc.shape}, {Wt.shape}: expected {self._in_shapes}")
        Xf = np.zeros(self._out_shapes[0][0])
        REC = np.zeros(self._out_shapes[1][::-1])
        self._arg[0], self._arg[1] = pc.ctypes.data, Wt.ctypes.data
        self._res[0], self._res[1] = Xf.ctypes.data, REC.ctypes.data
        if self._dll.fastsim_run(self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data, 0):
            raise RuntimeError(f"{self.lib}: fastsim_run returned an error")
        return Xf, REC.T

    @classmethod
    def load(cls, params: Params, cfg: Config, cache_dir: Path = CACHE_DIR) -> FastSim:
        """Compile (or reuse from the cache) and load the simulator for ``cfg``."""
        return cls(compile_library(params, cfg, cache_dir))

    @classmethod
    def from_path(cls, lib: Path | str) -> FastSim:
        """Load an already compiled library (what a worker process does)."""
        return cls(lib)

    @property
    def duration(self) -> float:
        return self.config.n_samples * self.Ts

    def inputs(self, p: np.ndarray, noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The generated code's inputs for ``p`` (:data:`PARAM_NAMES`): C parameters, (n x nw) array.

        Rows of the array are samples, columns :func:`input_names`.
        """
        p = np.asarray(p, dtype=float).ravel()
        if p.size != len(PARAM_NAMES):
            raise ValueError(f"p has {p.size} entries: expected {len(PARAM_NAMES)} ({', '.join(PARAM_NAMES)})")
        cfg = self.config
        n = cfg.n_samples
        if noise is None:
            if self._zeros is None:
                self._zeros = np.zeros((n, len(NOISE_NAMES)))
            noise = self._zeros
        noise = np.asarray(noise, dtype=float)
        if noise.shape != (n, len(NOISE_NAMES)):
            raise ValueError(f"noise shape {noise.shape}: expected {(n, len(NOISE_NAMES))}")
        P = dict(zip(PARAM_NAMES, p, strict=True))
        d = P["delay"]
        if not (d == int(d) and 0 <= d <= cfg.max_delay):
            raise ValueError(f"delay = {d!r} samples: allowed are the integers 0 .. {cfg.max_delay} "
                             f"(Config.max_delay of this library)")
        Ts = self.Ts
        P.update(ref_rot_c=np.cos(P["ref_omega"] * Ts), ref_rot_s=np.sin(P["ref_omega"] * Ts),
                 F_rot_c=np.cos(P["F_omega"] * Ts), F_rot_s=np.sin(P["F_omega"] * Ts))
        for j in range(1, n_force(cfg)):
            tau = j * Ts / cfg.contact_substeps / 2.0  # the finest stage grid (see n_force)
            P[f"F_tau_c{j}"], P[f"F_tau_s{j}"] = np.cos(P["F_omega"] * tau), np.sin(P["F_omega"] * tau)
        return np.array([P[k] for k in c_param_names(cfg)]), noise

    def run(self, p: np.ndarray, noise: np.ndarray | None = None) -> FastRun:
        """Simulate one run with runtime inputs ``p`` (:data:`PARAM_NAMES`) and ``noise`` (n_samples x 3,
        :data:`NOISE_NAMES`; None: zero)."""
        pc, Wt = self.inputs(p, noise)
        Xf, REC = self.call(pc, Wt)
        return FastRun(rec=REC.T, final=Xf, rec_names=self.rec_names,
                       state_names=self.state_names, Ts=self.Ts, t_F=float(p[PARAM_NAMES.index("t_F")]))


def harness_noise(n_samples: int, seed: int, y_noise: float, p_noise: float) -> np.ndarray:
    """The noise ``harness.simulate.Sensors(kind="bench", seed=seed)`` adds, as an (n_samples, 3) array.

    Sensors draws one normal for y then two for the pressures at each sample from one Generator,
    which is the same stream as n_samples x 3 normals in row order; columns :data:`NOISE_NAMES`
    [m, Pa, Pa], scaled by ``y_noise`` and ``p_noise``.
    """
    z = np.random.default_rng(seed).standard_normal((n_samples, len(NOISE_NAMES)))
    return z * np.array([y_noise, p_noise, p_noise])


def sensor_inputs(sensors, n_samples: int) -> tuple[dict[str, float], np.ndarray | None]:
    """This simulator's view of a ``harness.simulate.Sensors``: (keywords of :func:`default_inputs`,
    noise array or None for ideal sensors); the ``Config.sensors`` to build with is ``sensors.kind``."""
    kw = {"delay": int(sensors.delay)}
    if sensors.kind == "ideal":
        return kw, None
    kw.update(y_quant=float(sensors.y_quant), p_offset=float(sensors.p_offset))
    return kw, harness_noise(n_samples, sensors.seed, sensors.y_noise, sensors.p_noise)
