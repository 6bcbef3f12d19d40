"""Fast compiled closed-loop simulator: plant integrator + controller in one generated C function.

One sample of the closed loop (sensors, controller step, fixed-step integration of the truth plant
over the 1 ms hold, in-loop metric accumulators) is a CasADi SX Function. ``mapaccum`` chains it
over a decimation block and again over the run, the controller's ``init`` is composed in front, and
the whole run is code-generated to C, compiled with gcc (:data:`DEFAULT_FLAGS`) into
``build/fastsim/<hash of the source>/`` and called through ctypes on CasADi's C API (casadi.external
would convert the inputs to DM, which costs more than the run). One call from Python simulates one run.

Everything that varies inside a campaign is a runtime input (see :data:`PARAM_NAMES`): the truth
plant spread, t_F, the reference, the force, the quantisation step, the differentiator bound and the
initial pressures; the per-sample sensor noise is an input array (:data:`NOISE_NAMES`). The sines
of the reference and of the force are advanced by exact rotations inside the loop. What changes
the generated code is a :class:`Config`: controller kind, valve, sensor path, run length, decimation
and the integrator sub-step.

Integrator: classical RK4, ``substeps`` = 2 steps per sample (h = 0.5 ms; input held, F_ext at the
stage times). Measured closed-loop position difference to the CVODES reference (proposed controller,
paper experiments, 5 s): 2.9e-7 m with 1 step, 1.9e-8 m with 2, 4 or 8 (the reference's own floor),
for both the poly and the ISO valve. No implicit scheme is needed: the pressure dynamics are mild
(pneumatic spring ~150 rad/s, h lambda ~ 0.07), and the ISO square root at p -> p_s only makes an
explicit step overshoot the supply pressure by ~(h k)^2 ~ 1 Pa. The stiff part is the end stops
(eigenvalues down to ~ -7e3 1/s for M = 2.7 kg): h = 0.5 ms is at RK4's stability edge there, so a
run that hits the stop may blow up; it is then a failure anyway (``y_absmax`` keeps the largest
finite |y|, ``n_nonfinite`` counts the rest).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import subprocess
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
    "y_quant",     # m    position quantisation step (0: none); levant sensors only
    "L",           # m/s^3  Levant differentiator bound on |y'''|; levant sensors only
    "p0_N",        # Pa   initial chamber pressures (leak equilibrium of the truth valve)
    "p0_P",        # Pa
)
# Additive per-sample noise [m, Pa, Pa, m/s, m/s^2]: levant sensors use the first three, noisy all five.
NOISE_NAMES = ("y_noise", "p_N_noise", "p_P_noise", "v_noise", "a_noise")
# Sines of the reference and the force, advanced by an exact rotation each sample (no sin() in the
# loop, and no per-sample arrays to build in numpy: both cost as much as the simulation itself).
PHASOR_NAMES = ("sin_ref", "cos_ref", "sin_F", "cos_F")
PLANT_NAMES = ("p_N", "p_P", "v", "y")
DIFF_NAMES = ("z0", "z1", "z2")  # Levant differentiator state (m, m/s, m/s^2)
# In-loop metric accumulators (every sample, independent of the recording decimation).
ACC_NAMES = (
    "u_last", "tv_u", "energy_u2", "n_sat", "n_phi_floor", "max_sigma", "max_sigma_after_tF",
    "max_sigma_after_tF_0.1", "ssq_after_tF", "n_after_tF", "sigma_tF", "xs_tF_norm", "p_min", "p_max",
    "y_absmax", "n_nonfinite",
)


def state_names() -> tuple[str, ...]:
    """Names of the accumulated closed-loop state: plant, controller, differentiator, sample index, metrics.

    Built from ``control_law.STATE_NAMES`` each call: the controller's layout may grow.
    """
    return (PLANT_NAMES + tuple("c_" + n for n in control_law.STATE_NAMES) + DIFF_NAMES + ("k",) + PHASOR_NAMES
            + ACC_NAMES)


def rec_names() -> tuple[str, ...]:
    """Names of one recorded sample (columns of :attr:`FastRun.rec`)."""
    return (("t",) + PLANT_NAMES + ("u",) + tuple("m_" + n for n in control_law.MEAS_NAMES)
            + control_law.REF_NAMES + control_law.DIAG_NAMES)


@dataclass(frozen=True)
class Config:
    """What the generated code depends on (besides the design parameters baked into the controller).

    ``sensors``: ``"ideal"`` (exact state and dv/dt at the sample), ``"levant"`` (noisy, quantised
    position through the order-2 Levant differentiator, ``diff_substeps`` Euler steps per sample,
    noisy pressures; as ``harness.simulate.Sensors``) or ``"noisy"`` (the ideal measurements with
    additive noise on every channel and the position quantised: velocity and acceleration sensors).
    ``decimation``: record every n-th sample.
    """

    kind: str = "proposed"
    valve: str = "poly"
    sensors: str = "ideal"
    n_samples: int = 20000
    decimation: int = 10
    substeps: int = 2
    diff_substeps: int = 20

    def __post_init__(self) -> None:
        if self.kind not in ("proposed", "ism"):
            raise ValueError(f"Config.kind = {self.kind!r}: allowed values are ['proposed', 'ism']")
        if self.valve not in ("poly", "iso"):
            raise ValueError(f"Config.valve = {self.valve!r}: allowed values are ['poly', 'iso']")
        if self.sensors not in ("ideal", "levant", "noisy"):
            raise ValueError(f"Config.sensors = {self.sensors!r}: allowed values are ['ideal', 'levant', 'noisy']")
        for name in ("n_samples", "decimation", "substeps", "diff_substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Config.{name} = {getattr(self, name)!r}: allowed range is [1, inf)")
        if self.n_samples % self.decimation:
            raise ValueError(f"Config.n_samples = {self.n_samples}: must be a multiple of decimation "
                             f"= {self.decimation}")


def default_inputs(params: Params, *, t_F: float = 2.0, ref_amp: float = 0.04, ref_omega: float = 1.0,
                   ref_offset: float = 0.0, F_amp: float = 500.0, F_omega: float = 0.5, y_quant: float = 0.0,
                   L: float = 2000.0, p0: float | None = None, **spread: float) -> np.ndarray:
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
                y_quant=y_quant, L=L, p0_N=p0, p0_P=p0)
    return np.array([float(vals[n]) for n in PARAM_NAMES])


def n_force(cfg: Config) -> int:
    """Force values per sample: F_ext at the RK4 stage times t_k + j h / 2, j = 0 .. 2 substeps."""
    return 2 * cfg.substeps + 1


def c_param_names(cfg: Config) -> tuple[str, ...]:
    """Parameters the generated code reads: the spread, init and sensor settings, and the phasors'
    amplitudes and rotations (cos, sin of omega Ts) and the force's stage offsets (cos, sin of omega tau_j)."""
    stages = tuple(f"F_tau_{cs}{j}" for j in range(1, n_force(cfg)) for cs in "cs")
    return (SPREAD_NAMES + ("t_F", "y_quant", "L", "p0_N", "p0_P", "ref_amp", "ref_omega", "ref_offset", "ref_rot_c",
                            "ref_rot_s", "F_amp", "F_rot_c", "F_rot_s") + stages)


def input_names(cfg: Config) -> tuple[str, ...]:
    """Rows of the per-sample input array of the generated code."""
    return NOISE_NAMES


def _sense(params: Params, cfg: Config, P: dict[str, ca.SX], x: ca.SX, zd: ca.SX, noise: ca.SX, F: ca.SX,
           spread: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """Measurement at the sample (force F there) and the differentiator state after it: (meas, zd_next)."""
    if cfg.sensors in ("ideal", "noisy"):
        a = truth_rhs(params, x, 0.0, F, cfg.valve, spread=spread)[2]  # dv/dt does not depend on u
        if cfg.sensors == "ideal":
            return ca.vertcat(x[0], x[1], x[2], x[3], a), zd
    q = P["y_quant"]
    y = x[3] + noise[0]
    q_safe = ca.if_else(q > 0, q, 1.0)  # why: both if_else branches are evaluated; avoid y/0
    y = ca.if_else(q > 0, q_safe * ca.floor(y / q_safe + 0.5), y)
    if cfg.sensors == "noisy":
        return ca.vertcat(x[0] + noise[1], x[1] + noise[2], x[2] + noise[3], y, a + noise[4]), zd
    L = P["L"]
    L13, L23 = L ** (1.0 / 3.0), L ** (2.0 / 3.0)
    h = params.controller.Ts / cfg.diff_substeps
    z0, z1, z2 = zd[0], zd[1], zd[2]
    for _ in range(cfg.diff_substeps):  # the same Euler steps as harness.simulate.Sensors._differentiate
        e = z0 - y
        se = ca.sign(e)
        ae = ca.fabs(e)
        d0 = -2.0 * L13 * ae ** (2.0 / 3.0) * se + z1
        d1 = -2.12 * L23 * ae ** (1.0 / 3.0) * se + z2
        d2 = -1.1 * L * se
        z0, z1, z2 = z0 + h * d0, z1 + h * d1, z2 + h * d2
    meas = ca.vertcat(x[0] + noise[1], x[1] + noise[2], z1, y, z2)
    return meas, ca.vertcat(z0, z1, z2)


def _rk4(params: Params, cfg: Config, x: ca.SX, u: ca.SX, F: ca.SX, spread: dict[str, ca.SX]) -> ca.SX:
    """Truth plant over one sample with u held: ``cfg.substeps`` classical RK4 steps.

    ``F[j]`` is F_ext at t_k + j h / 2 (the stage times).
    """
    h = params.controller.Ts / cfg.substeps

    def f(xx: ca.SX, Fj: ca.SX) -> ca.SX:
        return truth_rhs(params, xx, u, Fj, cfg.valve, spread=spread)

    for i in range(cfg.substeps):
        k1 = f(x, F[2 * i])
        k2 = f(x + 0.5 * h * k1, F[2 * i + 1])
        k3 = f(x + 0.5 * h * k2, F[2 * i + 1])
        k4 = f(x + h * k3, F[2 * i + 2])
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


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
    ctrl = control_law.build(params, cfg.kind)  # rebuilt every time: the controller may change
    Ts = params.controller.Ts
    nc = len(control_law.STATE_NAMES)
    nm, nr = len(control_law.MEAS_NAMES), len(control_law.REF_NAMES)
    names = state_names()
    nx = len(names)
    nw = len(input_names(cfg))
    ia = {n: names.index(n) for n in ACC_NAMES}

    cpn = c_param_names(cfg)
    p = ca.SX.sym("p", len(cpn))
    P = {n: p[i] for i, n in enumerate(cpn)}
    spread = {n: P[n] for n in SPREAD_NAMES}
    X = ca.SX.sym("X", nx)
    w = ca.SX.sym("w", nw)
    x, c, zd, k = X[0:4], X[4:4 + nc], X[4 + nc:7 + nc], X[7 + nc]
    sR, cR, sF, cF = (X[names.index(n)] for n in PHASOR_NAMES)
    A = {n: X[ia[n]] for n in ACC_NAMES}
    t = k * Ts
    noise = w
    a_r, om_r = P["ref_amp"], P["ref_omega"]
    ref = ca.vertcat(P["ref_offset"] + a_r * sR, a_r * om_r * cR, -a_r * om_r**2 * sR, -a_r * om_r**3 * cR)
    assert ref.numel() == nr
    F = [P["F_amp"] * sF] + [P["F_amp"] * (sF * P[f"F_tau_c{j}"] + cF * P[f"F_tau_s{j}"])
                             for j in range(1, n_force(cfg))]
    phasors_next = [sR * P["ref_rot_c"] + cR * P["ref_rot_s"], cR * P["ref_rot_c"] - sR * P["ref_rot_s"],
                    sF * P["F_rot_c"] + cF * P["F_rot_s"], cF * P["F_rot_c"] - sF * P["F_rot_s"]]

    meas, zd_next = _sense(params, cfg, P, x, zd, noise, F[0], spread)
    assert meas.numel() == nm
    u, c_next, diag = ctrl.step(c, meas, ref)
    x_next = _rk4(params, cfg, x, u, F, spread)

    # Metrics as harness.simulate.metrics, accumulated at every sample.
    status = diag[control_law.DIAG_NAMES.index("status")]
    sigma = x[3] - ref[0]
    asig = ca.fabs(sigma)
    tF = P["t_F"]
    after = t > tF
    after01 = t > tF + 0.1
    k_tf = ca.fmin(ca.floor(tF / Ts + 0.5), cfg.n_samples - 1)
    at_tf = k == k_tf
    xs_norm = ca.norm_2(diag[0:3])
    finite = ca.SX(1)
    for i in range(4):
        finite = ca.logic_and(finite, ca.fabs(x_next[i]) <= 1.7e308)  # false for NaN and inf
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
        # why not fmax: keep the largest *finite* |y|, so a run that blows up after hitting the stop says so
        "y_absmax": ca.if_else(ca.fabs(x_next[3]) > A["y_absmax"], ca.fabs(x_next[3]), A["y_absmax"]),
        "n_nonfinite": A["n_nonfinite"] + ca.if_else(finite, 0.0, 1.0),
    }
    X_next = ca.vertcat(x_next, c_next, zd_next, k + 1, *phasors_next, *[acc[n] for n in ACC_NAMES])
    rec = ca.vertcat(t, x, u, meas, ref, diag)
    # cse: the RK4 stages share subexpressions (e.g. the force at t + h/2) that SX does not merge itself.
    step = ca.Function("fastsim_step", [X, p, w], [X_next, rec], ["X", "p", "w"], ["X_next", "rec"], {"cse": True})

    # Decimation block: D samples, keep the final state and the first sample's record.
    D = cfg.decimation
    inner = step.mapaccum("fastsim_block_map", D)
    Xb, pb, wb = ca.MX.sym("X", nx), ca.MX.sym("p", p.numel()), ca.MX.sym("w", nw, D)
    Xs, recs = inner(Xb, pb, wb)
    block = ca.Function("fastsim_block", [Xb, pb, wb], [Xs[:, D - 1], recs[:, 0]])
    outer = block.mapaccum("fastsim_outer", cfg.n_samples // D)

    # Whole run: first measurement -> controller init -> chained samples.
    pm = ca.MX.sym("p", p.numel())
    W = ca.MX.sym("W", nw, cfg.n_samples)
    x0s, w0 = ca.SX.sym("x0", 4), ca.SX.sym("w0", nw)
    m0, _ = _sense(params, cfg, P, x0s, ca.vertcat(x0s[3], 0, 0), w0, ca.SX(0), spread)
    first = ca.Function("fastsim_first", [x0s, p, w0], [m0])
    x0 = ca.vertcat(pm[cpn.index("p0_N")], pm[cpn.index("p0_P")], 0, 0)
    meas0 = first(x0, pm, W[:, 0])
    a0, om0 = pm[cpn.index("ref_amp")], pm[cpn.index("ref_omega")]
    ref0 = ca.vertcat(pm[cpn.index("ref_offset")], a0 * om0, 0, -a0 * om0**3)  # the reference at t = 0
    c0 = ctrl.init(pm[cpn.index("t_F")], meas0, ref0)[0]
    acc0 = {n: 0.0 for n in ACC_NAMES}
    acc0.update(p_min=np.inf, p_max=-np.inf)
    X0 = ca.vertcat(x0, c0, ca.vertcat(x0[3], 0, 0), 0, 0, 1, 0, 1, *[acc0[n] for n in ACC_NAMES])
    Xall, REC = outer(X0, pm, W)
    run = ca.Function("fastsim_run", [pm, W], [Xall[:, -1], REC], ["p", "W"], ["X_final", "rec"])
    return Functions(step=step, run=run, n_state=nx, n_rec=rec.numel())


# libm's fmax/fmin are out-of-line calls (~280 per sample) and drop NaN; these inline and propagate it.
_FMAX_FMIN_PATCH = (("return fmax(x, y);", "return (x > y || x != x) ? x : y;"),
                    ("return fmin(x, y);", "return (x < y || x != x) ? x : y;"))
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
    for old, new in _FMAX_FMIN_PATCH:
        if old not in src:
            raise RuntimeError(f"generated code changed: {old!r} not found; update _FMAX_FMIN_PATCH")
        src = src.replace(old, new)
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
    meta = Meta(config=asdict(cfg), Ts=params.controller.Ts, state_names=list(state_names()),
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

    def metrics(self) -> dict[str, float]:
        """The figures of ``harness.simulate.metrics``, from the every-sample accumulators."""
        n_after = self.acc("n_after_tF")
        nan = float("nan")
        return {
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
            "n_nonfinite": self.acc("n_nonfinite"),
        }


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
        Ts = self.Ts
        P.update(ref_rot_c=np.cos(P["ref_omega"] * Ts), ref_rot_s=np.sin(P["ref_omega"] * Ts),
                 F_rot_c=np.cos(P["F_omega"] * Ts), F_rot_s=np.sin(P["F_omega"] * Ts))
        for j in range(1, n_force(cfg)):
            tau = j * Ts / cfg.substeps / 2.0
            P[f"F_tau_c{j}"], P[f"F_tau_s{j}"] = np.cos(P["F_omega"] * tau), np.sin(P["F_omega"] * tau)
        return np.array([P[k] for k in c_param_names(cfg)]), noise

    def run(self, p: np.ndarray, noise: np.ndarray | None = None) -> FastRun:
        """Simulate one run with runtime inputs ``p`` (:data:`PARAM_NAMES`) and ``noise`` (n_samples x 5)."""
        pc, Wt = self.inputs(p, noise)
        Xf, REC = self.call(pc, Wt)
        return FastRun(rec=REC.T, final=Xf, rec_names=self.rec_names,
                       state_names=self.state_names, Ts=self.Ts, t_F=float(p[PARAM_NAMES.index("t_F")]))


def harness_noise(n_samples: int, seed: int, y_noise: float, p_noise: float) -> np.ndarray:
    """The noise sequence ``harness.simulate.Sensors(seed=seed)`` draws, as an (n_samples, 3) array.

    Sensors draws one normal for y then two for the pressures at each sample from one Generator,
    which is the same stream as n_samples x 3 normals in row order. The v and a columns are zero.
    """
    z = np.random.default_rng(seed).standard_normal((n_samples, 3))
    out = np.zeros((n_samples, len(NOISE_NAMES)))
    out[:, :3] = z * np.array([y_noise, p_noise, p_noise])
    return out
