"""The campaign's configuration and the random draws of its spread: a function of (seed, index) only.

See :mod:`harness.campaign` for what is drawn and why; :func:`draw` is the one place the random
numbers come from, in a fixed order, so a campaign can be resumed or extended bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from design.params import Params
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


def draw(cfg: CampaignConfig, index: int, params) -> RunSpec:
    """The draws of run ``index``: a function of (seed, index) only, so runs can be resumed/extended."""
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), int(index)]))
    pl = params.plant
    spread = {}
    u_V0 = float("nan")
    for name in fs.SPREAD_NAMES:  # drawn for every name, in this order, whatever the options
        if name == "V0":
            u_V0 = float(rng.uniform(0.0, 1.0))  # mapped once S is drawn
            continue
        lo, hi = SPREAD_RANGES[name]
        r = float(rng.uniform(lo, hi))
        spread[name] = r if name in ("T", "phi_scale", "psi_scale") else r * getattr(pl, name)
    V0_lo, V0_hi = v0_range(params, spread["S"])
    spread["V0"] = V0_lo + u_V0 * (V0_hi - V0_lo)
    spread = {n: spread[n] for n in fs.SPREAD_NAMES}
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
    return RunSpec(index=index, spread=spread, t_F=t_F, reference=reference, noise_scale=scale,
                   y_noise=scale * sp.y_noise, y_quant=sp.y_quant, p_noise=scale * sp.p_noise, p_offset=p_offset,
                   delay=delay, noise_seed=noise_seed)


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
    """The fast simulator's inputs (parameter vector, noise array or None) for one run."""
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
