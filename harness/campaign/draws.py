"""The campaign's configuration and the random draws of its spread: a function of (seed, index) only.

See :mod:`harness.campaign` for what is drawn and why; :func:`draw` is the one place the random
numbers come from, in a fixed order, so a campaign can be resumed or extended bit for bit. Draws added
later come after the earlier ones (the seal friction after ``noise_seed``), so a seed's earlier draws
stay what they were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from design.params import Params
from design.plant import FRICTION_NAMES
from harness import fastsim as fs

# Truth-plant spread: relative factors on Table I (uniform), except T in K; V0 is drawn separately
# (see V0_STOP_MARGIN). phi/psi are the published uncertainty of this family of benches
# (valve-model.md); the rest are plausible manufacturing and operating ranges.
SPREAD_RANGES: dict[str, tuple[float, float]] = {
    "M": (0.8, 1.2),
    "b_v": (0.7, 1.3),
    "S": (0.97, 1.03),
    "T": (283.0, 303.0),
    "phi_scale": (0.85, 1.15),
    "psi_scale": (0.95, 1.05),
}
# V0 uniform in [S (y_stop + V0_STOP_MARGIN), V0_MAX_FACTOR V0], S the run's drawn piston surface:
# at Table I S (y_stop + 1 mm) = 337.5e-6 m^3 = 0.993 V0; over the S spread 0.963 .. 1.022 V0.
V0_STOP_MARGIN = 1e-3  # m: chamber bottom at least this beyond the end stop
V0_MAX_FACTOR = 1.1
HEAVY_MASS = (17.0, 47.0)  # kg: the group's other bench (valve-model.md), behind --heavy
SENSOR_KINDS = ("bench", "ideal")
NOISE_SCALE_MAX = 2.0  # noise std = U[0, this] x [sensors] y_noise, p_noise (the same scale for both)
P_OFFSET_RANGE = (-2e3, 2e3)  # Pa: pressure calibration offset (p_N reads -offset, p_P +offset), uniform
DELAY_CHOICES = (0, 1)  # samples, equally likely
T_F_CHOICES = (1.0, 2.0, 3.0)  # s
REFERENCES = ("sine", "constant")  # 0.04 sin t, or 0.04 m
# The spread drawn first, in this order (the draws before the friction ones; fs.SPREAD_NAMES appends the friction).
BASE_SPREAD_NAMES = ("M", "b_v", "V0", "S", "T", "phi_scale", "psi_scale")
# Seal friction of the truth plant (design.plant.friction_force), drawn after noise_seed so that the other
# draws of a seed do not depend on the friction form. "none": the [plant] friction (F_c = F_s = 0 by
# default: the frictionless campaign); "static": Coulomb F_c uniform in F_C_RANGE, with probability
# STRIBECK_PROBABILITY a Stribeck peak F_s uniform in [F_c, 1.5 F_c + 10 N] (else F_s = F_c), v_s and v_w
# uniform in their ranges; "mixed" (the default): as "static", and with probability LUGRE_FRACTION the
# dynamic LuGre truth instead (design.plant.lugre_friction, the same F_c >= LUGRE_F_C_MIN, F_s, v_s;
# sigma0 log-uniform in SIGMA0_RANGE, sigma1 = 2 zeta sqrt(sigma0 M) with zeta uniform in LUGRE_ZETA).
# With "static" and "mixed" the shop's supply p_s is drawn too (SUPPLY_RANGE, after the friction), and each run's
# controller is retuned (design.tunable) to what commissioning gives it: the truth's steady friction map with a
# relative identification error per parameter, uniform in +- ID_ERROR (harness.identify's measured accuracy
# is within 1-7 %), and the supply as set. With "none" the controller keeps the parameter file's values.
FRICTION_KINDS = ("none", "static", "mixed")
F_C_RANGE = (0.0, 80.0)  # N: Coulomb force of the cylinder's seals (a few % of S p_s = 3.2 kN)
STRIBECK_PROBABILITY = 0.5
F_S_EXCESS = (0.5, 10.0)  # F_s - F_c uniform in [0, 0.5 F_c + 10 N]
V_S_RANGE = (2e-3, 2e-2)  # m/s: Stribeck velocity
V_W_RANGE = (1e-3, 5e-3)  # m/s: width of the smooth sign (>= 1 mm/s; the fast simulator sub-steps by F_s / v_w)
LUGRE_FRACTION = 0.25
LUGRE_F_C_MIN = 5.0  # N: g(v) >= F_c divides the bristle rate sigma0 |v| / g
SIGMA0_RANGE = (1e5, 1e6)  # N/m: bristle stiffness, log-uniform (Canudas de Wit et al. 1995 use 1e5)
LUGRE_ZETA = (0.2, 0.8)  # damping ratio of the bristles with the carriage: sigma1 = 2 zeta sqrt(sigma0 M)
SUPPLY_RANGE = (5e5, 7e5)  # Pa: a shop's supply pressure (the certificate covers [valve] p_s_min .. p_s)
ID_ERROR = 0.05  # identification error of each friction parameter the controller is given: U[-5 %, +5 %]


@dataclass(frozen=True)
class CampaignConfig:
    """What every row of one campaign shares (stored in ``campaign.json``; resuming checks it)."""

    seed: int = 0
    duration: float = 10.0
    kind: str = "proposed"
    valve: str = "iso"
    sensors: str = "bench"
    heavy: bool = False
    decimation: int = 10
    friction: str = "mixed"  # FRICTION_KINDS; campaigns stored before it existed are "none"

    def __post_init__(self) -> None:
        if self.friction not in FRICTION_KINDS:
            raise ValueError(f"CampaignConfig.friction = {self.friction!r}: allowed values are {list(FRICTION_KINDS)}")

    def sim_config(self, Ts: float) -> fs.Config:
        n = int(round(self.duration / Ts))
        n -= n % self.decimation
        return fs.Config(kind=self.kind, valve=self.valve, sensors=self.sensors, max_delay=max(DELAY_CHOICES),
                         n_samples=n, decimation=self.decimation)


@dataclass(frozen=True)
class RunSpec:
    """One run's draws (SI units). The sensor fields are the bench sensors' (``--sensors ideal`` does
    not apply them; the table then records zeros, see :func:`sensor_values`)."""

    index: int
    spread: dict[str, float]
    t_F: float
    reference: str
    noise_scale: float
    y_noise: float
    y_quant: float
    p_noise: float
    p_offset: float
    delay: int
    noise_seed: int
    controller: dict[str, float]  # the run's controller tunables (design.tunable names), {} for the file's


def draw(cfg: CampaignConfig, index: int, params) -> RunSpec:
    """The draws of run ``index``: a function of (seed, index) only, so runs can be resumed/extended.

    Parameters
    ----------
    cfg : CampaignConfig
        The campaign (seed, heavy, friction kind).
    index : int
        Run index.
    params : Params
        Parameters (Table I, sensors) the draws scale.

    Returns
    -------
    RunSpec
        The run's draws; ``spread`` in the order of ``harness.fastsim.SPREAD_NAMES`` (SI units), the
        friction F_c, F_s [N], v_s, v_w [m/s] drawn (``"static"``, ``"mixed"``) or the ``[plant]`` values
        (``"none"``), and the LuGre sigma0 [N/m], sigma1 [N s/m] (0 for the static map).
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), int(index)]))
    pl = params.plant
    spread = {}
    u_V0 = float("nan")
    for name in BASE_SPREAD_NAMES:  # drawn for every name, in this order, whatever the options
        if name == "V0":
            u_V0 = float(rng.uniform(0.0, 1.0))  # mapped once S is drawn
            continue
        lo, hi = SPREAD_RANGES[name]
        r = float(rng.uniform(lo, hi))
        spread[name] = r if name in ("T", "phi_scale", "psi_scale") else r * getattr(pl, name)
    V0_lo, V0_hi = v0_range(params, spread["S"])
    spread["V0"] = V0_lo + u_V0 * (V0_hi - V0_lo)
    m_heavy = float(rng.uniform(*HEAVY_MASS))
    if cfg.heavy:
        spread["M"] = m_heavy
    t_F = float(rng.choice(T_F_CHOICES))
    reference = str(rng.choice(REFERENCES))
    sp = params.sensors
    scale = float(rng.uniform(0.0, NOISE_SCALE_MAX))
    p_offset = float(rng.uniform(*P_OFFSET_RANGE))
    delay = int(rng.choice(DELAY_CHOICES))
    noise_seed = int(rng.integers(0, 2**63 - 1))
    # Friction last (see FRICTION_KINDS), every value drawn whatever the options.
    F_c = float(rng.uniform(*F_C_RANGE))
    stribeck = bool(rng.uniform() < STRIBECK_PROBABILITY)
    u_excess = float(rng.uniform())

    def peak(F_c_run: float) -> float:  # F_s [N] for the run's F_c
        return F_c_run + u_excess * (F_S_EXCESS[0] * F_c_run + F_S_EXCESS[1]) if stribeck else F_c_run

    v_s, v_w = float(rng.uniform(*V_S_RANGE)), float(rng.uniform(*V_W_RANGE))
    lugre = bool(rng.uniform() < LUGRE_FRACTION)
    sigma0 = float(10.0 ** rng.uniform(*np.log10(SIGMA0_RANGE)))
    zeta = float(rng.uniform(*LUGRE_ZETA))
    p_s = float(rng.uniform(*SUPPLY_RANGE))
    id_error = {n: float(rng.uniform(1.0 - ID_ERROR, 1.0 + ID_ERROR)) for n in FRICTION_NAMES}
    spread.update(sigma0=0.0, sigma1=0.0, p_s=float(params.valve.p_s))  # the static map, the fit's supply
    if cfg.friction == "mixed" and lugre:
        F_c_l = max(F_c, LUGRE_F_C_MIN)
        spread.update(F_c=F_c_l, F_s=peak(F_c_l), v_s=v_s, v_w=v_w, sigma0=sigma0,
                      sigma1=2.0 * zeta * float(np.sqrt(sigma0 * spread["M"])))
    elif cfg.friction in ("static", "mixed"):
        spread.update(F_c=F_c, F_s=peak(F_c), v_s=v_s, v_w=v_w)
    else:
        spread.update({n: float(getattr(pl, n)) for n in fs.FRICTION_SPREAD_NAMES})
    controller: dict[str, float] = {}
    if cfg.friction in ("static", "mixed"):
        spread["p_s"] = p_s
        # The steady map (LuGre's too: b_v v + g(v) sign v) as identified; v_w the smooth sign's width.
        controller = {n: id_error[n] * spread[n] for n in FRICTION_NAMES} | {"p_s": p_s}
        if spread["F_s"] == spread["F_c"]:  # no Stribeck peak: the identification fits F_s = F_c
            controller["F_s"] = controller["F_c"]
    spread = {n: spread[n] for n in fs.SPREAD_NAMES}
    return RunSpec(index=index, spread=spread, t_F=t_F, reference=reference, noise_scale=scale,
                   y_noise=scale * sp.y_noise, y_quant=sp.y_quant, p_noise=scale * sp.p_noise, p_offset=p_offset,
                   delay=delay, noise_seed=noise_seed, controller=controller)


def v0_range(params, S: float) -> tuple[float, float]:
    """V0's draw interval [m^3] for piston surface ``S``: chamber bottom V0 / S >= y_stop + V0_STOP_MARGIN."""
    return S * (params.plant.y_stop + V0_STOP_MARGIN), V0_MAX_FACTOR * params.plant.V0


def sensor_values(spec: RunSpec, sensors: str) -> dict[str, float]:
    """The sensor settings a run applies (recorded in the table): the draws, or zeros for ideal sensors."""
    if sensors == "ideal":
        return {"noise_scale": 0.0, "y_noise": 0.0, "y_quant": 0.0, "p_noise": 0.0, "p_offset": 0.0, "delay": 0}
    return {"noise_scale": spec.noise_scale, "y_noise": spec.y_noise, "y_quant": spec.y_quant,
            "p_noise": spec.p_noise, "p_offset": spec.p_offset, "delay": spec.delay}


def bench_sensors(spec: RunSpec, params):
    """The ``harness.simulate.Sensors`` that reproduces run ``spec`` in the reference simulator."""
    from harness.simulate import Sensors

    return Sensors.bench(params, scale=spec.noise_scale, seed=spec.noise_seed, delay=spec.delay,
                         p_offset=spec.p_offset)


def inputs(spec: RunSpec, p0: float, n: int, sensors: str, params) -> tuple[np.ndarray, np.ndarray | None]:
    """The fast simulator's inputs (parameter vector, noise array or None) for one run.

    ``p0`` [Pa]: the initial chamber pressures (the truth valve's leak equilibrium at the run's supply).
    """
    ref = {"sine": {"ref_amp": 0.04, "ref_offset": 0.0}, "constant": {"ref_amp": 0.0, "ref_offset": 0.04}}
    sv = sensor_values(spec, sensors)
    p = fs.default_inputs(params, t_F=spec.t_F, y_quant=sv["y_quant"], p_offset=sv["p_offset"], delay=sv["delay"],
                          p0=p0, **ref[spec.reference], **spec.spread)
    if sensors == "ideal":
        return p, None
    return p, fs.harness_noise(n, spec.noise_seed, spec.y_noise, spec.p_noise)


def load_params() -> Params:
    """The parameter set of design/actuator.toml (loaded now)."""
    from design.params import load

    return load()
