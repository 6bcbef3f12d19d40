"""The fast simulator's interface: its configuration, runtime inputs, state and record layout, sensor inputs.

Everything that varies inside a campaign is a runtime input (:data:`PARAM_NAMES`): the truth plant
spread, t_F, the reference, the force, the sensors' quantisation step, pressure offset and delay, and
the initial pressures; the per-sample sensor noise is an input array (:data:`NOISE_NAMES`). What
changes the generated code is a :class:`Config`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from design import control_law
from design.params import Params
from harness import metrics

from .simfail import SIM_FAIL_ACC_NAMES

# Truth-plant spread (design.plant.truth_rhs's keys). The seal friction F_c, F_s, v_s, v_w (design.plant.friction_force)
# comes after the original seven, so that the names and draws of the earlier spread keep their places.
FRICTION_SPREAD_NAMES = ("F_c", "F_s", "v_s", "v_w")
# The truth's supply pressure p_s [Pa] (design.plant.truth_rhs scales the valve's supply port by it) comes last.
TRUTH_SPREAD_NAMES = ("M", "b_v", "V0", "S", "T", "phi_scale", "psi_scale", *FRICTION_SPREAD_NAMES, "p_s")
# LuGre friction (design.plant.lugre_friction): bristle stiffness sigma0 [N/m] and damping sigma1 [N s/m].
# sigma0 > 0 makes the run's truth the LuGre model (with b_v, F_c, F_s, v_s of the spread; v_w unused) in
# place of the static map; 0, the default, keeps the static map.
LUGRE_SPREAD_NAMES = ("sigma0", "sigma1")
SPREAD_NAMES = TRUTH_SPREAD_NAMES + LUGRE_SPREAD_NAMES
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
# The LuGre bristle deflection [m]: a plant state of every run (0 throughout with the static map), kept at
# the end of the state and of the record so that the other entries keep their places.
Z_NAME = "z_lugre"
# In-loop accumulators (every sample, independent of the recording decimation): the metrics of
# harness.metrics, then the simulator-failure record.
ACC_NAMES = metrics.ACC_NAMES + SIM_FAIL_ACC_NAMES
SENSOR_KINDS = ("ideal", "bench")  # as harness.simulate.SENSOR_KINDS
MAX_DELAY = 10  # samples: harness.simulate.Sensors' range
# RK4 steps per 1 ms sample off the end stops, and near one (see harness.fastsim.model). 1: the cheapest
# count whose measured error against the reference is <= 0.5 um (the 1 um spec / 2) on every paper
# experiment (harness.fastsim.accuracy; figures in the package docstring).
DEFAULT_SUBSTEPS = 1
DEFAULT_CONTACT_SUBSTEPS = 16
# Most RK4 steps per sample the friction-adaptive choice may take (substep_levels): the campaign's steepest
# static friction (F_s = 130 N over v_w = 1 mm/s, v_s = 2 mm/s, on 2.72 kg) needs 27 (level 32); 64 leaves
# a factor 2 for studies beyond it.
DEFAULT_MAX_SUBSTEPS = 64


def delay_names(max_delay: int) -> tuple[str, ...]:
    """The sensor delay line: ``d<j>_<field>`` is the sensor sample of k - j (j = 1 .. max_delay)."""
    return tuple(f"d{j}_{n}" for j in range(1, max_delay + 1) for n in control_law.MEAS_NAMES)


def state_names(max_delay: int = 1) -> tuple[str, ...]:
    """Names of the accumulated closed-loop state: plant, controller, sensor delay line, sample index, metrics.

    Built from ``control_law.STATE_NAMES`` each call: the controller's layout may grow.
    """
    return (PLANT_NAMES + tuple("c_" + n for n in control_law.STATE_NAMES) + delay_names(max_delay) + ("k",)
            + PHASOR_NAMES + ACC_NAMES + (Z_NAME,))


def rec_names() -> tuple[str, ...]:
    """Names of one recorded sample (columns of :attr:`FastRun.rec`)."""
    return (("t",) + PLANT_NAMES + ("u",) + tuple("m_" + n for n in control_law.MEAS_NAMES)
            + control_law.REF_NAMES + control_law.DIAG_NAMES + (Z_NAME,))



@dataclass(frozen=True)
class Config:
    """What the generated code depends on (besides the design parameters baked into the controller).

    Attributes
    ----------
    kind : str
        Controller: ``"proposed"`` or ``"ism"``.
    valve : str
        Truth valve: ``"poly"`` or ``"iso"``.
    sensors : str
        ``"ideal"`` or ``"bench"``, the kinds of ``harness.simulate.Sensors`` (see
        ``harness.fastsim.model``); ``"bench"`` needs an estimator in the step (``[estimator] kind``
        other than ``"measured"``: there is no velocity or acceleration sensor).
    max_delay : int
        Longest measurement delay a run may ask for [samples] (its ``delay`` input; the delay line
        holds 5 state entries per sample of delay).
    n_samples : int
        Run length [samples of Ts].
    decimation : int
        Record every n-th sample.
    substeps : int
        RK4 steps per sample off the end stops (:data:`DEFAULT_SUBSTEPS`, chosen by the measured
        error against the CVODES reference, ``python -m harness.bench_sim``).
    contact_substeps : int
        RK4 steps per sample that may reach an end stop (a multiple of ``substeps``; equal values
        disable the switch).
    max_substeps : int
        Most RK4 steps per sample the friction-adaptive choice may take (``substeps`` times a power of 2,
        a multiple of ``contact_substeps``): a run whose friction slope (``harness.fastsim.simfail.
        friction_rate``) needs more is a simulator failure (``SIM_FAIL_FRICTION``), not an unstable step.
    """

    kind: str = "proposed"       # controller
    valve: str = "poly"          # truth valve
    sensors: str = "ideal"       # sensor model
    max_delay: int = 1           # samples
    n_samples: int = 20000       # samples
    decimation: int = 10         # samples per record
    substeps: int = DEFAULT_SUBSTEPS                  # RK4 steps per sample off the stops
    contact_substeps: int = DEFAULT_CONTACT_SUBSTEPS  # RK4 steps per sample near a stop
    max_substeps: int = DEFAULT_MAX_SUBSTEPS          # RK4 steps per sample at most (steep friction)

    def __post_init__(self) -> None:
        if self.kind not in ("proposed", "ism"):
            raise ValueError(f"Config.kind = {self.kind!r}: allowed values are ['proposed', 'ism']")
        if self.valve not in ("poly", "iso"):
            raise ValueError(f"Config.valve = {self.valve!r}: allowed values are ['poly', 'iso']")
        if self.sensors not in SENSOR_KINDS:
            raise ValueError(f"Config.sensors = {self.sensors!r}: allowed values are {list(SENSOR_KINDS)}")
        if not (isinstance(self.max_delay, int) and 0 <= self.max_delay <= MAX_DELAY):
            raise ValueError(f"Config.max_delay = {self.max_delay!r}: allowed range is 0 .. {MAX_DELAY}")
        for name in ("n_samples", "decimation", "substeps", "contact_substeps", "max_substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Config.{name} = {getattr(self, name)!r}: allowed range is [1, inf)")
        if self.contact_substeps % self.substeps:
            raise ValueError(f"Config.contact_substeps = {self.contact_substeps}: must be a multiple of substeps "
                             f"= {self.substeps}")
        ratio = self.max_substeps // self.substeps
        if (self.max_substeps % self.substeps or ratio & (ratio - 1) or self.max_substeps % self.contact_substeps):
            raise ValueError(f"Config.max_substeps = {self.max_substeps}: must be substeps = {self.substeps} times a "
                             f"power of 2 and a multiple of contact_substeps = {self.contact_substeps}")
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
    vals = {"M": pl.M, "b_v": pl.b_v, "V0": pl.V0, "S": pl.S, "T": pl.T, "phi_scale": 1.0, "psi_scale": 1.0,
            **{n: getattr(pl, n) for n in FRICTION_SPREAD_NAMES},  # the [plant] friction (F_c = F_s = 0: none)
            "p_s": params.valve.p_s, "sigma0": 0.0, "sigma1": 0.0}  # the fit's supply; the static map
    vals.update(spread)
    if vals["sigma0"] != 0.0 and not (vals["sigma0"] > 0 and vals["sigma1"] >= 0 and vals["F_c"] > 0
                                      and vals["F_s"] > 0):
        raise ValueError(f"LuGre truth (sigma0 = {vals['sigma0']!r} N/m): needs sigma0 > 0, sigma1 >= 0 and F_c, "
                         f"F_s > 0 (g(v) divides); got sigma1 = {vals['sigma1']!r}, F_c = {vals['F_c']!r}, "
                         f"F_s = {vals['F_s']!r}")
    vals.update(t_F=t_F, ref_amp=ref_amp, ref_omega=ref_omega, ref_offset=ref_offset, F_amp=F_amp, F_omega=F_omega,
                y_quant=y_quant, p_offset=p_offset, delay=delay, p0_N=p0, p0_P=p0)
    return np.array([float(vals[n]) for n in PARAM_NAMES])


def substep_levels(cfg: Config) -> tuple[int, ...]:
    """The RK4 sub-step counts per sample the generated integrator can switch between, ascending.

    ``substeps`` times the powers of 2 up to ``max_substeps``, and ``contact_substeps``; the loop takes,
    per sample, the smallest that covers both the end stop (near one: at least ``contact_substeps``) and
    the run's friction slope (``harness.fastsim.simfail.friction_substeps``).

    Parameters
    ----------
    cfg : Config
        The sub-step settings.

    Returns
    -------
    tuple of int
        Sub-step counts [steps per sample], each a divisor of ``max_substeps``.
    """
    levels = {cfg.contact_substeps}
    n = cfg.substeps
    while n <= cfg.max_substeps:
        levels.add(n)
        n *= 2
    return tuple(sorted(levels))


def n_force(cfg: Config) -> int:
    """Force values per sample: F_ext at the finest RK4 stage times t_k + j h / 2, j = 0 .. 2 max_substeps.

    Every sub-step count the integrator may take (``substep_levels``) divides ``max_substeps``, so each
    uses every (max_substeps / count)-th of them.
    """
    return 2 * cfg.max_substeps + 1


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
