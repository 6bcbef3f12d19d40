"""Execution of a campaign: serial in this process, or in batches on Dask (a LocalCluster or an
existing scheduler; same code path). Every worker process loads the compiled library itself from its
path (casadi Functions are never pickled); ``run_batch`` takes and returns plain data."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from design.plant import FRICTION_NAMES
from harness import fastsim as fs
from harness.campaign.draws import (
    DELAY_CHOICES,
    F_C_RANGE,
    F_S_EXCESS,
    ID_ERROR,
    LUGRE_F_C_MIN,
    LUGRE_FRACTION,
    LUGRE_ZETA,
    NOISE_SCALE_MAX,
    P_OFFSET_RANGE,
    SIGMA0_RANGE,
    SPREAD_RANGES,
    STRIBECK_PROBABILITY,
    SUPPLY_RANGE,
    V0_MAX_FACTOR,
    V0_STOP_MARGIN,
    V_S_RANGE,
    V_W_RANGE,
    CampaignConfig,
    RunSpec,
    draw,
    inputs,
    load_params,
    sensor_values,
)
from harness.campaign.failures import FAIL_MAX_SIGMA, METRIC_COLUMNS, SIM_FAIL_COLUMNS, classify
from harness.campaign.storage import Rows, controller_settings, read_table, source_state, write_table

BATCH = 25  # runs per Dask task: ~0.25 s of work at 10 s per run, amortises the scheduling
# What a campaign stored before a CampaignConfig field existed ran with (its campaign.json lacks the key).
LEGACY_CONFIG = {"friction": "none"}

_SIMS: dict[str, fs.FastSim] = {}  # per worker process: library path -> loaded simulator


def worker_sim(lib: str) -> fs.FastSim:
    """The simulator of library ``lib``, loaded once per process (a Dask worker keeps it between tasks)."""
    if lib not in _SIMS:
        _SIMS[lib] = fs.FastSim.from_path(lib)
    return _SIMS[lib]


def warm_worker(lib: str) -> None:
    """Load the library in this (worker) process ahead of the first task."""
    worker_sim(lib)


def run_batch(lib: str, cfg_dict: dict, indices: Sequence[int], p0: dict[str, list[float]], params) -> list[dict]:
    """Simulate runs ``indices`` (executed on a worker: arguments are plain data).

    ``p0``: the truth valve's leak equilibrium [Pa] (``"p0"``) on a grid of supplies [Pa] (``"p_s"``), the
    initial chamber pressures of a run by linear interpolation at its supply. ``params``
    (design.params.Params, a frozen dataclass) is the set the library was built from; passing it keeps
    the draws consistent with the library even if the TOML file changes meanwhile.
    """
    cfg = CampaignConfig(**cfg_dict)
    sim = worker_sim(lib)
    rows = []
    for i in indices:
        spec = draw(cfg, i, params)
        m = simulate(sim, spec, p0, cfg, params).metrics()
        reason = classify(m, params.domain.y_max)
        row = {"seed": cfg.seed, "index": int(i), "t_F": spec.t_F, "reference": spec.reference,
               **{f"spread_{k}": v for k, v in spec.spread.items()}, **sensor_values(spec, cfg.sensors),
               "noise_seed": spec.noise_seed,
               **{f"ctl_{k}": float(v) for k, v in controller_values(spec, params).items()},
               **{k: float(m[k]) for k in METRIC_COLUMNS + SIM_FAIL_COLUMNS}, "failed": bool(reason),
               "reason": reason}
        rows.append(row)
    return rows


def simulate(sim: fs.FastSim, spec: RunSpec, p0: dict[str, list[float]], cfg: CampaignConfig, params) -> fs.FastRun:
    """One run of the campaign: its truth, sensors and initial pressures, its controller retuned as drawn."""
    p0_run = float(np.interp(spec.spread["p_s"], p0["p_s"], p0["p0"]))
    p, noise = inputs(spec, p0_run, sim.config.n_samples, cfg.sensors, params)
    return sim.run(p, noise, sim.retuned(params, spec.controller) if spec.controller else None)


def controller_values(spec, params) -> dict[str, float]:
    """The friction and supply a run's controller had (the table's ``ctl_`` columns): its retune or the file's."""
    pl = params.plant
    return {**{n: float(getattr(pl, n)) for n in FRICTION_NAMES}, "p_s": float(params.valve.p_s), **spec.controller}


def _with_friction_columns(row: dict, cfg: CampaignConfig, params) -> dict:
    """A stored row with the friction, supply and controller columns new rows have (a campaign stored before
    them lacks them).

    Its draws are recomputed (a function of seed and index): with ``friction = "none"`` (the only kind
    such a campaign resumes as) they are the [plant] friction and the fit's supply its truth had.
    """
    spec = draw(cfg, int(row["index"]), params)
    missing = {f"spread_{k}": spec.spread[k] for k in fs.FRICTION_SPREAD_NAMES + fs.LUGRE_SPREAD_NAMES + ("p_s",)}
    missing |= {f"ctl_{k}": v for k, v in controller_values(spec, params).items()}
    missing = {k: v for k, v in missing.items() if k not in row}
    return {**row, **missing} if missing else row


def batches(indices: Sequence[int], size: int) -> list[list[int]]:
    """``indices`` cut into consecutive lists of at most ``size`` (the Dask tasks)."""
    return [list(indices[i:i + size]) for i in range(0, len(indices), size)]


def prepare(cfg: CampaignConfig, out: Path, params=None):
    """Compile (or reuse) the library for ``cfg`` and check/record the campaign configuration.

    ``params``: the parameter set (default: design/actuator.toml, loaded now). Returns (library path,
    initial pressures on a supply grid (``run_batch``), params).
    """
    from harness.simulate import leak_equilibrium

    params = params if params is not None else load_params()
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "campaign.json"
    meta: dict = {}
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        old = {**LEGACY_CONFIG, **meta["config"]}
        if old != asdict(cfg):
            raise ValueError(f"{out}: holds a campaign with config {old}; this one is {asdict(cfg)}: "
                             "use another --out (or delete it)")
    lib = str(fs.compile_library(params, cfg.sim_config(params.controller.Ts)))
    grid = sorted({*np.linspace(*SUPPLY_RANGE, 21).tolist(), float(params.valve.p_s)})
    p0 = {"p_s": grid, "p0": [leak_equilibrium(params, cfg.valve, {"p_s": v}) for v in grid]}
    meta.update({"config": asdict(cfg), "library": lib, "p0": p0, "spread_ranges": SPREAD_RANGES,
                 "V0_range": {"lo": f"S (y_stop + {V0_STOP_MARGIN:g} m)", "hi": f"{V0_MAX_FACTOR:g} V0"},
                 "sensors": {"noise_scale_max": NOISE_SCALE_MAX, "p_offset_range": P_OFFSET_RANGE,
                             "delay_choices": DELAY_CHOICES, **asdict(params.sensors)},
                 "friction": {"kind": cfg.friction, "F_c_range": F_C_RANGE,
                              "stribeck_probability": STRIBECK_PROBABILITY,
                              "F_s_minus_F_c": f"U[0, 1] x ({F_S_EXCESS[0]:g} F_c + {F_S_EXCESS[1]:g} N)",
                              "v_s_range": V_S_RANGE, "v_w_range": V_W_RANGE, "lugre_fraction": LUGRE_FRACTION,
                              "lugre_F_c_min": LUGRE_F_C_MIN, "sigma0_range_log_uniform": SIGMA0_RANGE,
                              "sigma1": f"2 zeta sqrt(sigma0 M), zeta in {list(LUGRE_ZETA)}",
                              "supply_range": SUPPLY_RANGE if cfg.friction != "none" else None,
                              "controller_identification_error": ID_ERROR if cfg.friction != "none" else None},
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
    old = [_with_friction_columns(r, cfg, params) for r in read_table(table_path)]
    done = {int(r["index"]) for r in old}
    todo = [i for i in range(n) if i not in done]
    rows: list[dict] = []
    bar = tqdm(total=len(todo), desc=f"campaign seed {cfg.seed}", unit="run", disable=not progress or not todo,
               mininterval=0.5)
    cfg_dict = asdict(cfg)
    t_start = time.perf_counter()
    if todo and workers == 0 and scheduler is None:
        for b in batches(todo, batch):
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
            bs = batches(todo, batch)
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
