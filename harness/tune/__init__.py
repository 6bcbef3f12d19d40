"""Tuning as a design step (``python -m harness.tune [--params FILE] [--write] [--out DIR]``, ``make tune``).

Chooses the nominal weight ``controller.Q_diag`` (Q = diag(w^6, w^4, w^2)), the super-twisting gains
``controller.k1, k2`` and the ESO's noise-model intensity ``estimator.q_w`` by differential evolution over
the realism suite (``harness.realism``) on the fast compiled closed loop; the objective is the worst
scenario's error relative to its bound (:mod:`.search`). Modules: :mod:`.space` (the search space, the
candidates as parameter sets, rho and the float check), :mod:`.search` (objective and optimiser, candidates
on Dask), :mod:`.report` (``tune.md`` and its figure), :mod:`.toml_edit` (``--write``), :mod:`.cli`.
"""

from __future__ import annotations

from .cli import main
from .search import Evaluation, Result, evaluate, objective, tune
from .space import BOUNDS, NAMES, Candidate, design_rho, float_tf_limit, gain_margin
from .toml_edit import edit_values, format_value, write_values

__all__ = ["BOUNDS", "NAMES", "Candidate", "Evaluation", "Result", "design_rho", "edit_values", "evaluate",
           "float_tf_limit", "format_value", "gain_margin", "main", "objective", "tune", "write_values"]
