"""Monte-Carlo robustness campaign on the compiled fast simulator (``python -m harness.campaign``).

Each run's truth plant, sensors, t_F and reference derive deterministically from ``(seed, index)``
(:func:`draw`), so a campaign can be resumed or extended: rows already in the output table are
skipped.

Draws per run: the truth plant spread of :data:`SPREAD_RANGES` (relative factors on Table I, T in K),
except V0, which is uniform in [S (y_stop + V0_STOP_MARGIN), V0_MAX_FACTOR V0] with the run's drawn S:
the chamber bottom V0 / S stays beyond the end stop (the former 0.9 V0 gave V0 / S < y_stop in 40 % of
the draws, a plant whose chamber bottoms out inside the stroke; the spec's V0 reading rests on V0 / S >
72 mm). The truth's seal friction (``--friction mixed``, the default; drawn after every earlier draw, so
a seed's other draws are those of the campaigns before it): Coulomb F_c uniform in [0, 80] N, for half
of the runs with a Stribeck peak F_s uniform in [F_c, 1.5 F_c + 10 N] (else F_s = F_c), v_s uniform in
[2, 20] mm/s, v_w in [1, 5] mm/s, as the static map; for a quarter of the runs the dynamic LuGre truth
instead (F_c >= 5 N, sigma0 log-uniform in [1e5, 1e6] N/m, sigma1 = 2 zeta sqrt(sigma0 M), zeta in [0.2,
0.8]); the fast simulator sub-steps by the friction's stiffness (``harness.fastsim``). ``--friction
static`` draws the static map only, ``--friction none`` keeps the ``[plant]`` friction (a campaign
stored before the friction draws resumes as one). The truth valve is the ISO 6358 one (``--valve iso``,
mismatched with the controller's polynomial model). Bench sensors (``--sensors bench``, the default; as
``harness.simulate.Sensors.bench``): noise levels of ``[sensors]`` times a scale uniform in [0,
NOISE_SCALE_MAX], a pressure offset uniform in P_OFFSET_RANGE, a delay of 0 or 1 sample (probability 1/2
each), quantisation ``[sensors] y_quant``; the noise stream of run i is
``harness.fastsim.harness_noise(n, noise_seed_i, ...)``, i.e. ``Sensors.bench(params, scale=, seed=
noise_seed_i, delay=, p_offset=)`` reproduces the run in ``harness.simulate``. A run fails when (in this
order) the simulator failed, abs(y) left the stroke, the controller output was non-finite, or max abs(sigma)
after t_F exceeded FAIL_MAX_SIGMA = 1 mm (the criterion: >= 99 % of the runs within it). Runs go
to Dask (a LocalCluster with ``--workers`` single-threaded worker processes, or the cluster at
``--scheduler``; same code path), in batches; every worker process loads the compiled library itself
from its path (casadi Functions are never pickled). With ``--workers 0`` the runs execute serially in
this process.

Outputs in ``--out``: ``runs.parquet`` (one row per run), ``campaign.json`` (the configuration the
rows belong to), ``histograms.png``, ``worst_trajectories.png`` and ``summary.md``.

An external cluster's workers must import this repository (``harness``, ``design``) and read the
library path (``build/fastsim/...``) on a shared file system.

Modules, one concept each: :mod:`~harness.campaign.draws` (configuration and the random draws),
:mod:`~harness.campaign.failures` (metric columns, failure categories, acceptance criteria),
:mod:`~harness.campaign.storage` (the Parquet table and the provenance in campaign.json),
:mod:`~harness.campaign.run` (serial and Dask execution), :mod:`~harness.campaign.summary` (Markdown),
:mod:`~harness.campaign.plots` (figures), :mod:`~harness.campaign.bench` (execution benchmark) and
:mod:`~harness.campaign.cli` (the command line). This package re-exports their public names.
"""

from __future__ import annotations

from harness import fastsim as fs
from harness.campaign.bench import bench
from harness.campaign.cli import main
from harness.campaign.draws import (
    BASE_SPREAD_NAMES,
    DELAY_CHOICES,
    F_C_RANGE,
    F_S_EXCESS,
    FRICTION_KINDS,
    HEAVY_MASS,
    LUGRE_F_C_MIN,
    LUGRE_FRACTION,
    LUGRE_ZETA,
    NOISE_SCALE_MAX,
    P_OFFSET_RANGE,
    REFERENCES,
    SENSOR_KINDS,
    SIGMA0_RANGE,
    SPREAD_RANGES,
    STRIBECK_PROBABILITY,
    T_F_CHOICES,
    V0_MAX_FACTOR,
    V0_STOP_MARGIN,
    V_S_RANGE,
    V_W_RANGE,
    CampaignConfig,
    RunSpec,
    bench_sensors,
    draw,
    inputs,
    load_params,
    sensor_values,
    v0_range,
)
from harness.campaign.failures import (
    FAIL_MAX_SIGMA,
    FAILURES,
    METRIC_COLUMNS,
    METRIC_UNITS,
    PASS_FRACTION,
    SIM_FAIL_COLUMNS,
    classify,
    criteria,
    failure_counts,
)
from harness.campaign.plots import plot_histograms, plot_worst
from harness.campaign.run import BATCH, LEGACY_CONFIG, batches, execute, prepare, run_batch, warm_worker, worker_sim
from harness.campaign.storage import ROOT, Rows, column, controller_settings, read_table, source_state, write_table
from harness.campaign.summary import FRICTION_BINS, GAIN_BINS, NOISE_SCALE_BINS, report, summary_markdown

__all__ = [
    "BASE_SPREAD_NAMES", "BATCH", "DELAY_CHOICES", "FAILURES", "FAIL_MAX_SIGMA", "FRICTION_BINS", "FRICTION_KINDS",
    "F_C_RANGE", "F_S_EXCESS", "GAIN_BINS", "HEAVY_MASS", "LEGACY_CONFIG", "LUGRE_FRACTION", "LUGRE_F_C_MIN",
    "LUGRE_ZETA", "SIGMA0_RANGE", "METRIC_COLUMNS", "METRIC_UNITS",
    "NOISE_SCALE_BINS", "NOISE_SCALE_MAX", "PASS_FRACTION", "P_OFFSET_RANGE", "REFERENCES", "ROOT", "SENSOR_KINDS",
    "SIM_FAIL_COLUMNS", "SPREAD_RANGES", "STRIBECK_PROBABILITY", "T_F_CHOICES", "V0_MAX_FACTOR", "V0_STOP_MARGIN",
    "V_S_RANGE", "V_W_RANGE",
    "CampaignConfig", "Rows", "RunSpec", "batches", "bench", "bench_sensors", "classify", "column",
    "controller_settings", "criteria", "draw", "execute", "failure_counts", "fs", "inputs", "load_params", "main",
    "plot_histograms", "plot_worst", "prepare", "read_table", "report", "run_batch", "sensor_values",
    "source_state", "summary_markdown", "v0_range", "warm_worker", "worker_sim", "write_table",
]
