"""Tuning as a design step (``python -m harness.tune [--params FILE] [--write] [--quick] [--out docs]``).

Chooses the nominal weight ``controller.Q_diag``, the super-twisting gains ``controller.k1, k2``, the
design bound ``controller.rho`` and the ESO's noise-model intensity ``estimator.q_w`` by closed-loop
simulation (``harness.simulate``: CVODES truth plant, symbolic CasADi step) on the bench's sensors.

Modules: :mod:`.grid` (the grid, the cases, rho, the predefined-time and float checks),
:mod:`.evaluate` (runs in worker processes, per-candidate summaries), :mod:`.choice` (the rule),
:mod:`.run` (the staged tuning run), :mod:`.report` and :mod:`.figure` (``docs/tune.md`` and
``docs/figures/tune_tradeoff.png``), :mod:`.toml_edit` (``--write``), :mod:`.cli`.

Grid
----
* Q = diag(w^6, w^4, w^2), R = 1 (the poles of Q = I times w), w in ``grid.W_GRID``.
* ESO noise model q_w in ``grid.QW_GRID`` [(m/s^5)^2/Hz].
* Super-twisting pairs meeting eq. (13) for rho (``observer.check_gains``): Levant's rule
  ``observer.design_gains(rho, 25)``, ``grid.FIXED_PAIRS`` and the file's current pair.
* rho = 1.1 x max abs(F_ext'')/M of the paper's force (acceleration decomposition, Lambda = -F_ext'/M),
  rounded up to 3 digits.
* Side by side (not part of the choice): Levant's differentiator, L in ``grid.L_GRID``, at the choice.

Cases (``grid.CASES``; F_ext = 500 sin(0.5 t) N, bench sensors, ``grid.DURATION`` = 6 s per run)
------------------------------------------------------------------------------------------------
* sine reference, t_F = 2 s, on the matched plant, the ISO 6358 valve, and the matched valve with the
  truth mass M x 1.2 (the paper's experiment, three truth plants);
* start-up: constant 40 mm reference, t_F = 1 s, matched plant (Lambda(0) = -F_ext'(0)/M = -73.5 m/s^3
  is not 0: the super-twisting transient must settle before t_F + 0.1 s);
* robustness: constant reference, t_F = 1 s and 3 s, ISO valve with T = 303 K and psi_scale = 1.05
  (valve flow gain 1.086 x the model's), bench noise x 2 and one sample of measurement delay (the
  campaign's failures: a growing 2-3 Hz oscillation within 0.3-0.7 s, then the end stops).

Per run: max abs(sigma) after t_F + 0.1 s, TV(u), the time saturated, and whether abs(y) left the
stroke y_max (the run is then stopped).

Choice
------
Admissible: on every case inside the stroke and never saturated, eq. (13), and delta(0) of the
paper's two initial conditions a normal float (>= FLT_MIN) for every t_F up to ``controller.t_F_max``.
Then the rule of :mod:`.choice` on the worst error and worst TV over all cases. Stages
(:func:`.run.tune`): (A) the robustness case at t_F = 1 s on the whole grid (seed 1); (B) the other
cases in the order of that error, which bounds a candidate's worst error from below: candidates that
are inadmissible, or whose bound exceeds 1.5 x the worst error of a fully evaluated admissible one,
are not run further (they can be neither chosen nor finalists); (C) the finalists (within 1.5 e* of
the screening, with and without the float criterion, and the file's design) re-run with seeds 2, 3,
and the rule applied to them over cases x seeds.

``--write`` rewrites ``Q_diag``, ``k1``, ``k2``, ``rho`` in [controller] and ``q_w`` in [estimator] of
the parameter file in place (those lines only, comments kept); without it they are printed.
"""

from __future__ import annotations

from .choice import ERR_FACTOR, TV_FACTOR, Choice, Score, choose
from .cli import main
from .evaluate import SEED, RunResult, Summary, Task
from .grid import (
    CASES,
    FIXED_PAIRS,
    RHO_MARGIN,
    Candidate,
    Case,
    design_rho,
    float_tf_limit,
    gain_pairs,
    plan_checks,
)
from .run import Result, tune
from .toml_edit import edit_values, format_value, write_values

__all__ = [
    "CASES", "ERR_FACTOR", "FIXED_PAIRS", "RHO_MARGIN", "SEED", "TV_FACTOR", "Candidate", "Case", "Choice",
    "Result", "RunResult", "Score", "Summary", "Task", "choose", "design_rho", "edit_values", "float_tf_limit",
    "format_value", "gain_pairs", "main", "plan_checks", "tune", "write_values",
]
