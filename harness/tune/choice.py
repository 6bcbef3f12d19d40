"""The tune's choice rule, on a table of scores (pure: no simulation, no parameters).

Among the admissible candidates, with e* the best worst-case error:

1. TV_ref = the smallest worst-case TV(u) among those with error <= ERR_FACTOR e* (1.5);
2. the TV budget is TV_FACTOR x TV_ref (2);
3. the choice is the smallest worst-case error within the budget (ties: smaller TV, then index).

So the chosen error is never worse than ERR_FACTOR e* (the candidate that sets TV_ref is within the
budget), and its TV never more than TV_FACTOR times what a design that accurate needs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

ERR_FACTOR = 1.5  # candidates within this factor of the best error set the TV reference ...
TV_FACTOR = 2.0  # ... and the TV budget is this factor times that reference


@dataclass(frozen=True)
class Score:
    """What the choice rule sees of a candidate.

    Attributes
    ----------
    error
        Worst error over the cases (and seeds) [m].
    tv
        Worst TV(u) over the cases (and seeds) [V].
    admissible
        Every run inside the stroke and never saturated, eq. (13), the float criterion.
    """

    error: float
    tv: float
    admissible: bool


@dataclass(frozen=True)
class Choice:
    """Outcome of :func:`choose`: the chosen index and the rule's intermediate numbers."""

    index: int
    best_error: float
    tv_reference: float
    tv_budget: float


def admissible(scores: Sequence[Score]) -> list[int]:
    """Indices of the admissible scores with finite numbers."""
    return [i for i, s in enumerate(scores) if s.admissible and math.isfinite(s.error) and math.isfinite(s.tv)]


def choose(scores: Sequence[Score], err_factor: float = ERR_FACTOR, tv_factor: float = TV_FACTOR) -> Choice:
    """Apply the choice rule of the module docstring.

    Parameters
    ----------
    scores
        One per candidate.
    err_factor, tv_factor
        The rule's factors.

    Returns
    -------
    Choice

    Raises
    ------
    ValueError
        When no score is admissible.
    """
    adm = admissible(scores)
    if not adm:
        raise ValueError("no admissible candidate: every one left the stroke, saturated, failed eq. (13) "
                         "or underflows float")
    best = min(scores[i].error for i in adm)
    tv_ref = min(scores[i].tv for i in adm if scores[i].error <= err_factor * best)
    budget = tv_factor * tv_ref
    idx = min((i for i in adm if scores[i].tv <= budget), key=lambda i: (scores[i].error, scores[i].tv, i))
    return Choice(index=idx, best_error=best, tv_reference=tv_ref, tv_budget=budget)


def near_best(scores: Sequence[Score], err_factor: float = ERR_FACTOR) -> list[int]:
    """Indices of the admissible scores within ``err_factor`` of the best error (none if none admissible)."""
    adm = admissible(scores)
    if not adm:
        return []
    best = min(scores[i].error for i in adm)
    return [i for i in adm if scores[i].error <= err_factor * best]


def cannot_be_chosen(lower_bound: float, best_upper: float, err_factor: float = ERR_FACTOR) -> bool:
    """Whether a candidate whose worst error is at least ``lower_bound`` is out of the race.

    ``best_upper`` is the worst error of an admissible, fully evaluated candidate, so e* <= best_upper;
    a candidate beyond ``err_factor`` x best_upper is beyond err_factor e*: it can neither be chosen,
    nor set TV_ref, nor become a finalist.
    """
    return math.isfinite(best_upper) and lower_bound > err_factor * best_upper
