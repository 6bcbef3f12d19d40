"""Monte-Carlo robustness campaign on the compiled fast simulator (``python -m harness.campaign``).

Each run's truth plant, sensors, t_F and reference derive deterministically from ``(seed, index)``
(:func:`draw`), so a campaign can be resumed or extended: rows already in the output table are
skipped.

Draws per run: the truth plant spread of :data:`SPREAD_RANGES` (relative factors on Table I, T in K),
except V0, which is uniform in [S (y_stop + V0_STOP_MARGIN), V0_MAX_FACTOR V0] with the run's drawn S:
the chamber bottom V0 / S stays beyond the end stop (the former 0.9 V0 gave V0 / S < y_stop in 40 % of
the draws, a plant whose chamber bottoms out inside the stroke; the spec's V0 reading rests on
V0 / S > 72 mm). The truth valve is the ISO 6358 one (``--valve iso``, mismatched with the
controller's polynomial model). Bench sensors (``--sensors bench``, the default; as
``harness.simulate.Sensors.bench``): noise levels of ``[sensors]`` times a scale uniform in
[0, NOISE_SCALE_MAX], a pressure offset uniform in P_OFFSET_RANGE, a delay of 0 or 1 sample
(probability 1/2 each), quantisation ``[sensors] y_quant``; the noise stream of run i is
``harness.fastsim.harness_noise(n, noise_seed_i, ...)``, i.e. ``Sensors.bench(params, scale=, seed=
noise_seed_i, delay=, p_offset=)`` reproduces the run in ``harness.simulate``. A run fails when (in
this order) the simulator failed, |y| left the stroke, the controller output was non-finite, or
max |sigma| after t_F exceeded FAIL_MAX_SIGMA = 1 mm (issue 11's criterion: >= 99 % of the runs
within it). Runs go to Dask (a LocalCluster with ``--workers`` single-threaded worker processes, or the
cluster at ``--scheduler``; same code path), in batches; every worker process loads the compiled
library itself from its path (casadi Functions are never pickled). With ``--workers 0`` the runs
execute serially in this process.

Outputs in ``--out``: ``runs.parquet`` (one row per run), ``campaign.json`` (the configuration the
rows belong to), ``histograms.png``, ``worst_trajectories.png`` and ``summary.md``.

An external cluster's workers must import this repository (``harness``, ``design``) and read the
library path (``build/fastsim/...``) on a shared file system.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from design.cli import Parser
from harness import fastsim as fs

ROOT = Path(__file__).resolve().parents[1]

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
NOISE_SCALE_BINS = (0.0, 0.5, 1.0, 1.5, 2.0)  # summary: failure rate per noise-scale bin
# summary: failure rate per bin of g = T / T_0 x psi_scale (the truth's opening-flow gain over the model's)
GAIN_BINS = (0.9, 0.95, 0.97, 1.03, 1.05, 1.1)
T_F_CHOICES = (1.0, 2.0, 3.0)  # s
REFERENCES = ("sine", "constant")  # 0.04 sin t, or 0.04 m
# Failure: max |sigma| after t_F above this: issue 11's bench criterion (>= PASS_FRACTION of the runs
# within 1 mm after t_F, none beyond the stroke, none non-finite, no simulator failure).
FAIL_MAX_SIGMA = 1e-3  # m
PASS_FRACTION = 0.99
BATCH = 25  # runs per Dask task: ~0.25 s of work at 10 s per run, amortises the scheduling
METRIC_COLUMNS = ("sigma_tF", "xs_tF_norm", "max_sigma_after_tF", "max_sigma_after_tF_0.1", "rms_sigma_after_tF",
                  "total_variation_u", "energy_u2", "time_saturated", "time_phi_floor", "p_min", "p_max",
                  "y_absmax", "n_nonfinite")
# The simulator-failure record of each run (harness.fastsim: FastRun.metrics); in the table, not in the
# percentile summary (a failed run's metrics are NaN, and these are mostly 0 / NaN).
SIM_FAIL_COLUMNS = ("n_sim_fail", "t_sim_fail", "sim_fail_bits")
METRIC_UNITS = {"sigma_tF": "m", "xs_tF_norm": "1 (mixed SI)", "max_sigma_after_tF": "m",
                "max_sigma_after_tF_0.1": "m", "rms_sigma_after_tF": "m", "total_variation_u": "V",
                "energy_u2": "V^2 s", "time_saturated": "s", "time_phi_floor": "s", "p_min": "Pa", "p_max": "Pa",
                "y_absmax": "m", "n_nonfinite": "samples", "n_sim_fail": "samples", "t_sim_fail": "s",
                "sim_fail_bits": "1"}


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


# Failure categories, in the order classify tests them (a run gets the first that applies). A simulator
# failure comes first: its other metrics are NaN, and a blown-up |y| is not a stroke the controller made.
FAILURES = ("simulator failure", "beyond stroke", "non-finite controller output", "max error after t_F")


def classify(m: dict[str, float], y_max: float) -> str:
    """Failure reason of one run, ``"<one of FAILURES>: <detail>"`` ('' when the run passed).

    Parameters
    ----------
    m : dict
        ``harness.fastsim.FastRun.metrics()`` of the run.
    y_max : float
        Stroke limit [m] (``params.domain.y_max``).

    Returns
    -------
    str
        The reason; ``"simulator failure: ..."`` (the plant integration broke, see
        ``harness.fastsim.SIM_FAIL_CRITERIA``) is tested before every other category.
    """
    if m["sim_failure"] > 0 or m["n_sim_fail"] > 0:
        return (f"simulator failure: {fs.describe_sim_fail(m['sim_fail_bits'])} at t = {m['t_sim_fail']:.3f} s "
                f"({m['n_sim_fail']:.0f} samples, {m['n_nonfinite']:.0f} non-finite)")
    if m["y_absmax"] > y_max:
        return f"beyond stroke: |y| reached {m['y_absmax'] * 1e3:.1f} mm > {y_max * 1e3:.0f} mm"
    if not (math.isfinite(m["energy_u2"]) and math.isfinite(m["total_variation_u"])):
        # why: the plant state is checked by the simulator; this is the controller's own output
        return "non-finite controller output: u was NaN or +/-Inf"
    if m["max_sigma_after_tF"] > FAIL_MAX_SIGMA:  # NaN (run ends before t_F) does not fail
        return f"max error after t_F: {m['max_sigma_after_tF'] * 1e3:.2f} mm > {FAIL_MAX_SIGMA * 1e3:.0f} mm"
    return ""


def failure_counts(table: Rows) -> dict[str, int]:
    """Runs per :data:`FAILURES` category (every category, 0 included), from the rows' ``reason``."""
    counts = dict.fromkeys(FAILURES, 0)
    for r in table:
        if r["failed"]:
            k = r["reason"].split(":")[0]
            counts[k] = counts.get(k, 0) + 1
    return counts


_SIMS: dict[str, fs.FastSim] = {}  # per worker process: library path -> loaded simulator
_P0: dict[str, float] = {}


def _worker_sim(lib: str) -> fs.FastSim:
    if lib not in _SIMS:
        _SIMS[lib] = fs.FastSim.from_path(lib)
    return _SIMS[lib]


def warm_worker(lib: str) -> None:
    """Load the library in this (worker) process ahead of the first task."""
    _worker_sim(lib)


def _params():
    from design.params import load

    return load()


def run_batch(lib: str, cfg_dict: dict, indices: Sequence[int], p0: float, params) -> list[dict]:
    """Simulate runs ``indices`` (executed on a worker: arguments are plain data).

    ``params`` (design.params.Params, a frozen dataclass) is the set the library was built from;
    passing it keeps the draws consistent with the library even if the TOML file changes meanwhile.
    """
    cfg = CampaignConfig(**cfg_dict)
    sim = _worker_sim(lib)
    rows = []
    for i in indices:
        spec = draw(cfg, i, params)
        p, noise = inputs(spec, p0, sim.config.n_samples, cfg.sensors, params)
        m = sim.run(p, noise).metrics()
        reason = classify(m, params.domain.y_max)
        row = {"seed": cfg.seed, "index": int(i), "t_F": spec.t_F, "reference": spec.reference,
               **{f"spread_{k}": v for k, v in spec.spread.items()}, **sensor_values(spec, cfg.sensors),
               "noise_seed": spec.noise_seed,
               **{k: float(m[k]) for k in METRIC_COLUMNS + SIM_FAIL_COLUMNS}, "failed": bool(reason),
               "reason": reason}
        rows.append(row)
    return rows


def _batches(indices: Sequence[int], size: int) -> list[list[int]]:
    return [list(indices[i:i + size]) for i in range(0, len(indices), size)]


Rows = list[dict]  # the table: one dict per run, sorted by index (pyarrow reads and writes it)


def read_table(path: Path) -> Rows:
    """Rows of a campaign table (empty if the file does not exist)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist() if Path(path).exists() else []


def write_table(rows: Rows, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = path.with_suffix(".tmp.parquet")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    tmp.replace(path)  # why: an interrupted write must not destroy the rows a resume relies on


def column(rows: Rows, name: str) -> np.ndarray:
    return np.array([r[name] for r in rows])


def controller_settings(params) -> dict[str, object]:
    """The controller constants a campaign's figures depend on (recorded in campaign.json and the summary)."""
    c, e = params.controller, params.estimator
    return {"k1": c.k1, "k2": c.k2, "rho": c.rho, "Q_diag": list(c.Q_diag), "K_ism": c.K_ism,
            "observer": c.observer, "z_extrapolation": c.z_extrapolation, "decomposition": c.decomposition,
            "estimator": e.kind, "q_w": e.q_w, "q_j": e.q_j, "sigma_y": e.sigma_y, "q_y": e.q_y,
            "profile": params.profile}


def source_state(params) -> dict[str, object]:
    """Which controller the figures belong to: git HEAD, and whether the design sources this process
    imported (design/*.py and the parameter file) are HEAD's (``design_clean``); ``design_sha256``
    digests them. Others may edit design/ while a campaign runs: a dirty state is reported, not hidden."""
    import hashlib
    import subprocess

    import design

    ddir = Path(design.__file__).resolve().parent
    toml = Path(params.source) if params.source else ddir / "actuator.toml"
    files = {f.name: f.read_bytes() for f in sorted(ddir.glob("*.py"))}
    files[toml.name] = toml.read_bytes()

    def digest(fs_: dict[str, bytes]) -> str:
        h = hashlib.sha256()
        for name in sorted(fs_):
            h.update(name.encode() + b"\0" + fs_[name] + b"\0")
        return h.hexdigest()[:16]

    state: dict[str, object] = {"design_sha256": digest(files), "git_head": None, "design_clean": None}
    try:
        def git(*a: str) -> bytes:
            return subprocess.run(["git", "-C", str(ROOT), *a], check=True, capture_output=True).stdout

        state["git_head"] = git("rev-parse", "--short", "HEAD").decode().strip()
        head = {name: git("show", f"HEAD:design/{name}") for name in files}
        state["design_clean"] = digest(head) == state["design_sha256"]
    except (OSError, subprocess.CalledProcessError):
        pass  # why: no git (an installed copy): the digest alone identifies the sources
    return state


def prepare(cfg: CampaignConfig, out: Path, params=None):
    """Compile (or reuse) the library for ``cfg`` and check/record the campaign configuration.

    ``params``: the parameter set (default: design/actuator.toml, loaded now). Returns (library path,
    initial pressure, params).
    """
    from harness.simulate import leak_equilibrium

    params = params if params is not None else _params()
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "campaign.json"
    meta: dict = {}
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        old = meta["config"]
        if old != asdict(cfg):
            raise ValueError(f"{out}: holds a campaign with config {old}; this one is {asdict(cfg)}: "
                             "use another --out (or delete it)")
    lib = str(fs.compile_library(params, cfg.sim_config(params.controller.Ts)))
    p0 = leak_equilibrium(params, cfg.valve)
    meta.update({"config": asdict(cfg), "library": lib, "p0": p0, "spread_ranges": SPREAD_RANGES,
                 "V0_range": {"lo": f"S (y_stop + {V0_STOP_MARGIN:g} m)", "hi": f"{V0_MAX_FACTOR:g} V0"},
                 "sensors": {"noise_scale_max": NOISE_SCALE_MAX, "p_offset_range": P_OFFSET_RANGE,
                             "delay_choices": DELAY_CHOICES, **asdict(params.sensors)},
                 "controller": controller_settings(params), "fail_max_sigma": FAIL_MAX_SIGMA})
    sources = source_state(params)
    old_sources = meta.setdefault("sources", sources)  # why: the rows belong to the sources of the first execution
    if old_sources.get("design_sha256") != sources["design_sha256"]:
        print(f"warning: {out}: rows made with design sources {old_sources.get('design_sha256')}, now "
              f"{sources['design_sha256']} (design/ changed): new rows mix controllers; use another --out",
              file=sys.stderr)
    meta_path.write_text(json.dumps(meta, indent=1))
    return lib, p0, params


def execute(cfg: CampaignConfig, n: int, out: Path, *, workers: int = 2, scheduler: str | None = None,
            progress: bool = True, batch: int = BATCH, params=None) -> Rows:
    """Run indices [0, n) not yet in ``out/runs.parquet``; return the whole table sorted by index."""
    from tqdm import tqdm

    lib, p0, params = prepare(cfg, out, params)
    table_path = out / "runs.parquet"
    old = read_table(table_path)
    done = {int(r["index"]) for r in old}
    todo = [i for i in range(n) if i not in done]
    rows: list[dict] = []
    bar = tqdm(total=len(todo), desc=f"campaign seed {cfg.seed}", unit="run", disable=not progress or not todo,
               mininterval=0.5)
    cfg_dict = asdict(cfg)
    t_start = time.perf_counter()
    if todo and workers == 0 and scheduler is None:
        for b in _batches(todo, batch):
            rows.extend(run_batch(lib, cfg_dict, b, p0, params))
            bar.update(len(b))
    elif todo:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        try:
            bs = _batches(todo, batch)
            futures = client.map(run_batch, [lib] * len(bs), [cfg_dict] * len(bs), bs, [p0] * len(bs),
                                 [params] * len(bs), pure=False)
            for fut in as_completed(futures):
                part = fut.result()
                rows.extend(part)
                bar.update(len(part))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    bar.close()
    if todo:  # why: the summary reports the cost of the runs, not of a later resume that only re-plots
        meta = json.loads((out / "campaign.json").read_text())
        meta["last_execution"] = {"new_runs": len(todo), "wall_s": time.perf_counter() - t_start,
                                  "workers": workers, "scheduler": scheduler}
        (out / "campaign.json").write_text(json.dumps(meta, indent=1))
    table = sorted(old + rows, key=lambda r: r["index"])
    if rows or not table_path.exists():
        write_table(table, table_path)
    return table


def _percentiles(x: np.ndarray) -> list[float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return [float("nan")] * 6
    return [float(v) for v in np.percentile(x, [5, 50, 95, 99])] + [float(x.max()), float(x.mean())]


def criteria(table: Rows) -> list[tuple[str, bool, str]]:
    """Issue 11's acceptance criteria on the rows: (criterion, passed, measured count).

    Within 1 mm counts the runs that did not fail (any category: a simulator failure or a run beyond
    the stroke is not within the bound either); non-finite counts a non-finite controller output or a
    non-finite plant state at any sample.
    """
    n = len(table)
    counts = failure_counts(table)
    ok = sum(not r["failed"] for r in table)
    nonfinite = sum(r["reason"].startswith(FAILURES[2]) or (math.isfinite(r["n_nonfinite"]) and r["n_nonfinite"] > 0)
                    for r in table)
    frac = ok / n if n else float("nan")
    return [
        (f">= {100 * PASS_FRACTION:g} % of the runs within {FAIL_MAX_SIGMA * 1e3:g} mm after t_F",
         frac >= PASS_FRACTION, f"{ok} / {n} = {100.0 * frac:.1f} %"),
        ("0 runs beyond the stroke", counts[FAILURES[1]] == 0, f"{counts[FAILURES[1]]}"),
        ("0 runs non-finite (controller output or plant state)", nonfinite == 0, f"{nonfinite}"),
        ("0 simulator failures", counts[FAILURES[0]] == 0, f"{counts[FAILURES[0]]}"),
    ]


def _rate(failed: np.ndarray, mask: np.ndarray) -> str:
    k = int(mask.sum())
    return f"{int(failed[mask].sum())} / {k} ({100.0 * failed[mask].mean():.1f} %)" if k else "-"


def summary_markdown(table: Rows, cfg: CampaignConfig, last: dict | None = None, params=None,
                     sources: dict | None = None) -> str:
    """Summary: acceptance criteria, failures by reason and by sensor draw, percentiles, the configuration.

    ``sources``: :func:`source_state` of the run (stated when given).
    """
    params = params if params is not None else _params()
    n = len(table)
    fails = [r for r in table if r["failed"]]
    sp = params.sensors
    lines = [f"# Monte-Carlo campaign: {n} runs, seed {cfg.seed}", "",
             f"Controller `{cfg.kind}` (estimator `{params.estimator.kind}`), truth valve `{cfg.valve}`, sensors "
             f"`{cfg.sensors}`, {cfg.duration:g} s per run{', heavy bench mass 17-47 kg' if cfg.heavy else ''}. "
             "Generated by `python -m harness.campaign`.", "",
             "Controller constants: " + ", ".join(f"{k} = {v}" for k, v in controller_settings(params).items()
                                                  if v != "") + ".", ""]
    if sources:
        clean = sources.get("design_clean")
        lines += [f"Design sources: git {sources.get('git_head') or '?'}, "
                  + ("design/ as committed" if clean else "design/ with uncommitted changes" if clean is False
                     else "design/ not compared with git")
                  + f" (sha256 {sources['design_sha256']} over design/*.py and the parameter file).", ""]
    if last:
        where = last.get("scheduler") or (f"{last['workers']} local Dask workers" if last["workers"] else "serial")
        lines += [f"Last execution: {last['new_runs']} new runs in {last['wall_s']:.1f} s wall "
                  f"({last['new_runs'] / last['wall_s']:.1f} runs/s including cluster start-up; {where}).", ""]
    V0_lo, V0_hi = v0_range(params, params.plant.S)
    lines += ["Draws per run (uniform unless stated): " + ", ".join(
        f"{k} x [{lo:g}, {hi:g}]" if k != "T" else f"T in [{lo:g}, {hi:g}] K" for k, (lo, hi) in SPREAD_RANGES.items())
        + f"; V0 in [S (y_stop + {V0_STOP_MARGIN * 1e3:g} mm), {V0_MAX_FACTOR:g} V0] with the run's S "
        f"({V0_lo * 1e6:.1f} .. {V0_hi * 1e6:.1f} cm^3 at Table I S: the chamber bottom V0 / S stays beyond the "
        f"end stop y_stop = {params.plant.y_stop * 1e3:g} mm, where the former 0.9 V0 put it inside the stroke)"
        + f"{'; M in [17, 47] kg' if cfg.heavy else ''}; t_F in {list(T_F_CHOICES)} s; reference in "
        f"{list(REFERENCES)}.", ""]
    if cfg.sensors == "bench":
        lines += [f"Bench sensors (`harness.simulate.Sensors.bench`): noise scale s in [0, {NOISE_SCALE_MAX:g}], "
                  f"y noise std s x {sp.y_noise * 1e6:g} um, pressure noise std s x {sp.p_noise:g} Pa, y quantised "
                  f"to {sp.y_quant * 1e6:g} um, pressure offset in [{P_OFFSET_RANGE[0] / 1e3:g}, "
                  f"{P_OFFSET_RANGE[1] / 1e3:g}] kPa (p_N reads -offset, p_P +offset), delay in "
                  f"{list(DELAY_CHOICES)} samples (equally likely); no velocity or acceleration sensor.", ""]
    else:
        lines += ["Ideal sensors: exact p_N, p_P, v, y and dv/dt at the sample (sensor draws unused).", ""]
    lines += ["Acceptance (issue 11):", ""]
    for label, passed, measured in criteria(table):
        lines.append(f"- **{'PASS' if passed else 'FAIL'}**: {label}: measured {measured}")
    ms = column(table, "max_sigma_after_tF").astype(float) * 1e3 if n else np.zeros(0)
    ms = ms[np.isfinite(ms)]
    if ms.size:
        q = np.percentile(ms, [50, 95, 99])
        lines += ["", f"max |sigma| after t_F over the {ms.size} runs with figures: p50 {q[0]:.3f} mm, p95 "
                  f"{q[1]:.3f} mm, p99 {q[2]:.3f} mm, max {ms.max():.3f} mm."]
    lines += ["", f"Failures: **{len(fails)} / {n}** ({100.0 * len(fails) / max(n, 1):.1f} %); criteria, in this "
              "order: simulator failure (the plant integration broke: non-finite or impossible state, or an "
              "unstable RK4 step; the run's metrics are NaN), |y| > y_max (stroke), non-finite controller "
              f"output, max |sigma| after t_F > {FAIL_MAX_SIGMA * 1e3:g} mm.", ""]
    # why every category, 0 included: a reader must see that simulator failures were looked for
    lines += ["| failure | runs |", "|---|---|"] + [f"| {k} | {v} |" for k, v in failure_counts(table).items()] + [""]
    sim_fails = [r for r in table if r["reason"].startswith(FAILURES[0])]
    if sim_fails:
        lines += ["Simulator failures (index: reason): " + "; ".join(
            f"#{r['index']}: {r['reason'].split(': ', 1)[1]}" for r in sim_fails[:20])
            + (" ..." if len(sim_fails) > 20 else "") + ".", ""]
    failed = column(table, "failed").astype(bool) if n else np.zeros(0, dtype=bool)
    if fails:
        T0 = params.plant.T
        lines += ["Failed runs (g = T / T_0 x psi_scale: the truth valve's opening-flow gain into the chamber "
                  "pressures relative to the controller's model, which uses T_0 and psi_scale = 1):", "",
                  "| run | reference | t_F [s] | M [kg] | g | noise scale | offset [kPa] | delay | reason |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in fails[:30]:
            lines.append(f"| {r['index']} | {r['reference']} | {r['t_F']:g} | {r['spread_M']:.2f} | "
                         f"{r['spread_T'] / T0 * r['spread_psi_scale']:.3f} | {r['noise_scale']:.2f} | "
                         f"{r['p_offset'] / 1e3:.2f} | {r['delay']} | {r['reason']} |")
        lines += ([f"({len(fails) - 30} more in runs.parquet.)"] if len(fails) > 30 else []) + [""]
    if n:
        g = column(table, "spread_T").astype(float) / params.plant.T * column(table, "spread_psi_scale").astype(float)
        ref = np.array([r["reference"] for r in table])
        lines += ["Failure rate by valve gain g = T / T_0 x psi_scale and reference:", "",
                  "| g | " + " | ".join(REFERENCES) + " |", "|---|" + "---|" * len(REFERENCES)]
        for j, (lo, hi) in enumerate(zip(GAIN_BINS[:-1], GAIN_BINS[1:], strict=True)):
            last_bin = j == len(GAIN_BINS) - 2
            mask = (g >= lo) & ((g <= hi) if last_bin else (g < hi))
            lines.append(f"| [{lo:g}, {hi:g}{']' if last_bin else ')'} | "
                         + " | ".join(_rate(failed, mask & (ref == rf)) for rf in REFERENCES) + " |")
        lines.append("")
    if cfg.sensors == "bench" and n:
        scale = column(table, "noise_scale").astype(float)
        edges = NOISE_SCALE_BINS
        lines += ["Failure rate by noise scale s (noise std = s x [sensors] levels):", "",
                  "| noise scale | runs failed |", "|---|---|"]
        for j, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            last_bin = j == len(edges) - 2
            mask = (scale >= lo) & ((scale <= hi) if last_bin else (scale < hi))
            lines.append(f"| [{lo:g}, {hi:g}{']' if last_bin else ')'} | {_rate(failed, mask)} |")
        delay = column(table, "delay").astype(int)
        lines += ["", "Failure rate by delay:", "", "| delay [samples] | runs failed |", "|---|---|"]
        for d in DELAY_CHOICES:
            lines.append(f"| {d} | {_rate(failed, delay == d)} |")
        lines.append("")
    lines += ["| metric | unit | p5 | p50 | p95 | p99 | max | mean |", "|---|---|---|---|---|---|---|---|"]
    for col in METRIC_COLUMNS:
        vals = _percentiles(column(table, col).astype(float))
        lines.append(f"| {col} | {METRIC_UNITS[col]} | " + " | ".join(f"{v:.4g}" for v in vals) + " |")
    lines += ["", "By t_F and reference (p50 / p95 / max of max |sigma| after t_F, mm; failures):", "",
              "| t_F [s] | reference | runs | p50 | p95 | max | failed |", "|---|---|---|---|---|---|---|"]
    for tf in T_F_CHOICES:
        for ref in REFERENCES:
            g = [r for r in table if r["t_F"] == tf and r["reference"] == ref]
            if not g:
                continue
            v = column(g, "max_sigma_after_tF").astype(float) * 1e3
            v = v[np.isfinite(v)]
            q = np.percentile(v, [50, 95]) if v.size else [float("nan")] * 2
            vmax = v.max() if v.size else float("nan")
            lines.append(f"| {tf:g} | {ref} | {len(g)} | {q[0]:.3f} | {q[1]:.3f} | {vmax:.3f} "
                         f"| {sum(r['failed'] for r in g)} |")
    # Which draws the failures come from: failure rate in the lower, middle and upper third of each range.
    lines += ["", "Failure rate by third of each drawn range (low / mid / high):", "",
              "| draw | low | mid | high |", "|---|---|---|---|"]
    draws = [f"spread_{k}" for k in fs.SPREAD_NAMES] + (["noise_scale", "p_offset"] if cfg.sensors == "bench" else [])
    derived = {"g = T / T_0 x psi_scale": (column(table, "spread_T").astype(float) / params.plant.T
                                          * column(table, "spread_psi_scale").astype(float)) if n else np.zeros(0)}
    for col in draws + list(derived):
        v = derived[col] if col in derived else (column(table, col).astype(float) if n else np.zeros(0))
        if v.size < 3 or not np.ptp(v) > 0:
            continue
        edges = np.quantile(v, [1 / 3, 2 / 3])
        bins = np.digitize(v, edges)
        rates = [f"{100.0 * failed[bins == b].mean():.1f} %" if (bins == b).any() else "-" for b in range(3)]
        lines.append(f"| {col} | " + " | ".join(rates) + " |")
    return "\n".join(lines) + "\n"


def plot_histograms(table: Rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [c for c in METRIC_COLUMNS if c != "n_nonfinite"]
    nc = 4
    nr = math.ceil(len(cols) / nc)
    fig, axes = plt.subplots(nr, nc, figsize=(4 * nc, 2.8 * nr))
    for ax, col in zip(axes.ravel(), cols, strict=False):
        v = column(table, col).astype(float)
        v = v[np.isfinite(v)]
        unit = METRIC_UNITS[col]
        if unit == "Pa":  # why: pressures read better in bar
            v, unit = v / 1e5, "bar"
        if unit == "m" and col != "y_absmax" and v.size and (v > 0).all() and v.max() > 100 * v.min():
            # why log: the errors span um (most runs) to cm (failures); a linear axis hides the threshold
            ax.hist(v, bins=np.logspace(np.log10(v.min()), np.log10(v.max()), 40), color="C0")
            ax.set_xscale("log")
        else:
            ax.hist(v, bins=40, color="C0")
        if col == "max_sigma_after_tF":
            ax.axvline(FAIL_MAX_SIGMA, color="C3", ls="--", label="failure threshold")
            ax.legend(fontsize=7)
        ax.set_title(f"{col} [{unit}]", fontsize=9)
    for ax in axes.ravel()[len(cols):]:
        ax.axis("off")
    fig.suptitle(f"{len(table)} runs", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_worst(table: Rows, cfg: CampaignConfig, lib: str, p0: float, path: Path, params, k: int = 4) -> list[int]:
    """Re-simulate the k runs with the largest max |sigma| after t_F (deterministic) and plot them.

    Simulator failures rank last (their metrics are NaN; the summary lists them).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim = _worker_sim(lib)
    key = np.nan_to_num(column(table, "max_sigma_after_tF").astype(float), nan=np.inf)
    # why: a simulator failure's metrics are NaN, not large; it is listed in the summary, not ranked here
    key[np.array([str(r["reason"]).startswith(FAILURES[0]) for r in table], dtype=bool)] = -np.inf
    worst = [int(table[j]["index"]) for j in np.argsort(-key, kind="stable")[:k]]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for j, i in enumerate(worst):
        spec = draw(cfg, i, params)
        p, noise = inputs(spec, p0, sim.config.n_samples, cfg.sensors, params)
        r = sim.run(p, noise)
        lab = f"#{i}: t_F={spec.t_F:g}, {spec.reference}, M={spec.spread['M']:.2f}"
        if cfg.sensors == "bench":
            lab += f", noise x{spec.noise_scale:.2f}, offset {spec.p_offset / 1e3:.2f} kPa, delay {spec.delay}"
        axes[0].plot(r.t, r.y * 1e3, color=f"C{j}", label=lab)
        axes[0].plot(r.t, r.r("y_ref") * 1e3, color=f"C{j}", ls=":", lw=0.8)
        axes[1].plot(r.t, (r.y - r.r("y_ref")) * 1e3, color=f"C{j}")
        axes[1].axvline(spec.t_F, color=f"C{j}", ls="--", lw=0.6)
        axes[2].plot(r.t, r.r("u"), color=f"C{j}", lw=0.6)
    y_max = params.domain.y_max * 1e3
    for s_ in (-1, 1):
        axes[0].axhline(s_ * y_max, color="k", lw=0.6, ls="--")
    axes[0].set_ylim(-1.15 * y_max, 1.15 * y_max)  # why: a run that blew up at the end stop would flatten the rest
    axes[0].set_ylabel("y, y_ref [mm] (dashed: stroke)")
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel("sigma [mm]")
    axes[1].set_ylim(-5, 5)
    for s_ in (-1, 1):
        axes[1].axhline(s_ * FAIL_MAX_SIGMA * 1e3, color="C3", lw=0.6, ls="--")
    axes[2].set_ylabel("u [V]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"worst {k} runs by max |sigma| after t_F (recorded every {cfg.decimation} ms)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return worst


def report(table: Rows, cfg: CampaignConfig, out: Path, publish: Path | None = None, params=None) -> str:
    """Write summary.md and the plots to ``out`` (and to ``publish``/docs if given)."""
    meta = json.loads((out / "campaign.json").read_text())
    params = params if params is not None else _params()
    text = summary_markdown(table, cfg, meta.get("last_execution"), params, meta.get("sources"))
    plot_histograms(table, out / "histograms.png")
    worst = plot_worst(table, cfg, meta["library"], meta["p0"], out / "worst_trajectories.png", params)
    text += f"\nWorst runs (re-simulated for the trajectory plot): {worst}.\n"
    (out / "summary.md").write_text(text)
    if publish is not None:
        fig_dir = publish / "figures"
        fig_dir.mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "histograms.png", fig_dir / "campaign_histograms.png")
        shutil.copy(out / "worst_trajectories.png", fig_dir / "campaign_worst_trajectories.png")
        pub = text + ("\n![histograms](figures/campaign_histograms.png)\n"
                      "\n![worst trajectories](figures/campaign_worst_trajectories.png)\n")
        (publish / "campaign_summary.md").write_text(pub)
    return text


def bench(n: int, duration: float, workers: Iterable[int], seed: int = 12345) -> list[dict]:
    """Wall time of an n-run campaign for each worker count (fresh output each, cluster start-up apart).

    Worker count 0 is the serial in-process loop (no Dask), the baseline of the speed-up.
    """
    import os

    from dask.distributed import Client, LocalCluster

    cfg = CampaignConfig(seed=seed, duration=duration)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        lib, p0, params = prepare(cfg, Path(tmp) / "warm")
        for w in workers:
            load0 = os.getloadavg()[0]
            if w == 0:
                warm_worker(lib)
                t1 = time.perf_counter()
                rows = sum((run_batch(lib, asdict(cfg), b, p0, params) for b in _batches(list(range(n)), BATCH)), [])
                wall = time.perf_counter() - t1
                results.append({"workers": 0, "runs": n, "wall_s": wall, "runs_per_s": n / wall, "startup_s": 0.0,
                                "sim_s_per_wall_s": n * duration / wall, "load_before": load0})
                continue
            out = Path(tmp) / f"w{w}"
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
            client.run(warm_worker, lib)  # each worker loads the library once, outside the timing
            t_start = time.perf_counter() - t0
            prepare(cfg, out, params)
            t1 = time.perf_counter()
            bs = _batches(list(range(n)), BATCH)
            futures = client.map(run_batch, [lib] * len(bs), [asdict(cfg)] * len(bs), bs, [p0] * len(bs),
                                 [params] * len(bs), pure=False)
            rows = sum(client.gather(futures), [])
            wall = time.perf_counter() - t1
            client.close()
            cluster.close()
            assert len(rows) == n
            results.append({"workers": w, "runs": n, "wall_s": wall, "runs_per_s": n / wall, "startup_s": t_start,
                            "sim_s_per_wall_s": n * duration / wall, "load_before": load0})
    base = next((r["wall_s"] for r in results if r["workers"] == 1), results[0]["wall_s"])
    for r in results:
        r["speedup"] = base / r["wall_s"]  # relative to 1 Dask worker
    return results


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.campaign", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="runs: indices 0 .. n-1 (existing rows are skipped)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "report" / "campaign")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes; 0: serial in-process")
    ap.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (tcp://host:port)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--kind", choices=("proposed", "ism"), default="proposed")
    ap.add_argument("--valve", choices=("poly", "iso"), default="iso", help="truth valve (iso: mismatched bench)")
    ap.add_argument("--sensors", choices=SENSOR_KINDS, default="bench",
                    help="bench: y and pressures with drawn noise, offset and delay (default); ideal: exact state")
    ap.add_argument("--heavy", action="store_true", help="moving mass 17-47 kg (the group's other bench)")
    ap.add_argument("--publish", type=Path, default=None,
                    help="also write campaign_summary.md and figures/ here (e.g. docs)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--bench", action="store_true", help="benchmark --n runs (default 1000) on 1 and 2 workers")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error(f"--n {args.n}: allowed range is n >= 1")
    if not args.duration > 0:
        ap.error(f"--duration {args.duration}: allowed range is > 0 s")
    if args.bench:
        n = args.n if "--n" in (argv or sys.argv) else 1000
        import os

        res = bench(n, args.duration, (0, 1, 2))
        print(f"\nCampaign benchmark: {n} runs x {args.duration:g} s (proposed, iso valve, bench sensors), "
              f"LocalCluster, threads_per_worker=1; {os.cpu_count()} CPUs; workers 0 = serial, no Dask")
        print(f"{'workers':>8}{'wall [s]':>10}{'runs/s':>9}{'speed-up':>10}{'sim s/wall s':>14}{'start-up [s]':>14}"
              f"{'load avg':>10}")
        for r in res:
            print(f"{r['workers']:>8}{r['wall_s']:>10.2f}{r['runs_per_s']:>9.1f}{r['speedup']:>10.2f}"
                  f"{r['sim_s_per_wall_s']:>14.0f}{r['startup_s']:>14.2f}{r['load_before']:>10.2f}")
        print("speed-up relative to 1 Dask worker; start-up = cluster + library load, excluded from wall; "
              "load avg = 1-min load average before the row (other processes share the CPUs)")
        return 0
    cfg = CampaignConfig(seed=args.seed, duration=args.duration, kind=args.kind, valve=args.valve,
                         sensors=args.sensors, heavy=args.heavy)
    params = _params()  # why once: the draws, the library and the report must see the same parameter set
    table = execute(cfg, args.n, args.out, workers=args.workers, scheduler=args.scheduler, params=params)
    sub = [r for r in table if r["index"] < args.n]
    if not args.no_plots:
        text = report(sub, cfg, args.out, args.publish, params)
    else:
        meta = json.loads((args.out / "campaign.json").read_text())
        text = summary_markdown(sub, cfg, meta.get("last_execution"), params, meta.get("sources"))
        (args.out / "summary.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    # why: run the importable module's main, so Dask pickles run_batch by reference (harness.campaign)
    # rather than by value from __main__, and each worker keeps its loaded library between tasks.
    from harness import campaign as _campaign

    raise SystemExit(_campaign.main())
