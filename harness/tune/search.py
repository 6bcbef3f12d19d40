"""The tune: differential evolution over the realism suite on the compiled closed loop.

Objective (minimised): the worst ratio of a scenario's error to its bound,

.. math:: J(x) = \\max_s \\frac{e_s(x)}{b_s},

e_s the max abs(sigma) after t_F + 0.1 s of scenario s of ``harness.realism.SUITE`` (fast simulator,
bench sensors, each scenario's controller retuned as commissioning sets it) and b_s its bound; J <= 1
meets every bound. A run that leaves the stroke or fails the simulation scores :data:`FAILED`. Constraints
(a violation scores :data:`INFEASIBLE` plus its size, graded so that the population moves back): eq. (13)
for the file's rho; delta(0) a normal float up to the file's t_F_max (the float build); and the valve's
activity, TV(u) of every scenario <= :data:`TV_MAX` (without it the optimum chatters: 40x the TV for a
2-3x smaller error).

Optimiser: ``scipy.optimize.differential_evolution`` (Storn and Price 1997) on the log10 box of
``space.BOUNDS``, Sobol initial population, best1bin, a fixed seed; every generation's candidates are
evaluated on Dask (a LocalCluster of worker processes, each loading the compiled libraries once).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from design import tunable
from design.params import Params
from harness import realism

from .space import Candidate, bounds, float_tf_limit, gain_margin

FAILED = 1.0e3  # J of a candidate whose run left the stroke or failed the simulation
INFEASIBLE = 1.0e4  # J of a candidate that violates a constraint, plus its violation
TV_MAX = 250.0  # V: total variation of u per scenario run (the file's design: 55-160 V; the reference [18]: 600-1500 V)
POPSIZE = 8  # individuals per coordinate (scipy's popsize): 32 candidates per generation
MAXITER = 30  # generations at most
SEED = 1
WORKERS = 2


@dataclass(frozen=True)
class Evaluation:
    """One candidate on the suite: J and each scenario's :class:`harness.realism.Figure`."""

    candidate: Candidate
    J: float
    figures: tuple[realism.Figure, ...]


_SUITES: dict[tuple, realism.Suite] = {}  # per process: the loaded libraries


def _suite(params: Params, libraries: dict[str, str]) -> realism.Suite:
    key = tuple(sorted(libraries.items()))
    if key not in _SUITES:
        _SUITES[key] = realism.Suite(params, "proposed", libraries)
    return _SUITES[key]


def evaluate(c: Candidate, params: Params, libraries: dict[str, str]) -> Evaluation:
    """Candidate ``c`` on the suite (runs in a worker: arguments are plain data)."""
    cp = params.controller
    margin = gain_margin(c, cp.rho)
    if margin <= 0.0:
        return Evaluation(c, INFEASIBLE - margin, ())
    t_float = float_tf_limit(round(c.w, 9), cp.Ts)
    if t_float < cp.t_F_max:
        return Evaluation(c, INFEASIBLE + (cp.t_F_max - t_float), ())
    suite = _suite(params, libraries)
    figs = tuple(suite.run(tunable.vector(c.params(params), "proposed")))
    ratios = [f.error / s.bound if math.isfinite(f.error) else FAILED for f, s in zip(figs, suite.scenarios,
                                                                                        strict=True)]
    tv = max((f.tv for f in figs if math.isfinite(f.tv)), default=math.inf)
    if not tv <= TV_MAX:
        return Evaluation(c, INFEASIBLE + min(tv / TV_MAX, FAILED), figs)
    return Evaluation(c, float(max(ratios)), figs)


def objective(x: np.ndarray, params: Params, libraries: dict[str, str]) -> float:
    """J of :func:`evaluate` at ``x`` = log10 [w, k1, k2, q_w] (what the optimiser minimises)."""
    return evaluate(Candidate.from_x(x), params, libraries).J


@dataclass(frozen=True)
class Result:
    """The tune's outcome: the file's design and the choice (as written, rounded), the history, the cost."""

    start: Evaluation
    choice: Evaluation
    history: tuple[float, ...]  # best J per generation
    n_evaluations: int
    runtime: float  # s wall
    workers: int
    on_bound: tuple[str, ...]


def tune(params: Params, *, workers: int = WORKERS, maxiter: int = MAXITER, popsize: int = POPSIZE,
         seed: int = SEED, progress: Callable[[str], None] = print) -> Result:
    """Differential evolution of (w, k1, k2, q_w) over the realism suite.

    Parameters
    ----------
    params : Params
        The parameter file (its structure, rho, and the design DE starts from for comparison).
    workers : int
        Dask worker processes (0: serial in this process).
    maxiter, popsize, seed : int
        Differential evolution's generations, individuals per coordinate, and seed.
    progress : callable
        Receives one line per generation.

    Returns
    -------
    Result
        The choice rounded to the digits written into the parameter file, evaluated again as rounded.
    """
    from scipy.optimize import differential_evolution

    t0 = time.perf_counter()
    libs = {v: str(realism.fs.compile_library(params, realism.config(params, "proposed", v)))
            for v in sorted({s.valve for s in realism.SUITE})}
    start = evaluate(Candidate.of(params), params, libs)
    progress(f"the file's design: J = {start.J:.3f} ({Candidate.of(params).label()})")
    history: list[float] = []
    count = [0]

    def run(mapper: Callable[[Callable, Iterable], list]) -> np.ndarray:
        def f(x: np.ndarray) -> float:
            return objective(x, params, libs)

        def callback(intermediate_result) -> None:  # noqa: ANN001 (scipy's OptimizeResult)
            history.append(float(intermediate_result.fun))
            progress(f"generation {len(history)}: best J = {intermediate_result.fun:.3f} "
                     f"({Candidate.from_x(intermediate_result.x).label()}), {time.perf_counter() - t0:.0f} s")

        def counted(func: Callable, xs: Iterable) -> list:
            xs = list(xs)
            count[0] += len(xs)
            return mapper(func, xs)

        res = differential_evolution(f, bounds(), popsize=popsize, maxiter=maxiter, seed=seed, init="sobol",
                                     polish=False, updating="deferred", workers=counted, callback=callback,
                                     tol=1e-3)
        return res.x

    if workers == 0:
        x = run(lambda func, xs: [func(v) for v in xs])
    else:
        from dask.distributed import Client, LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
                Client(cl) as client:
            def mapper(func: Callable, xs: list) -> list:
                return client.gather(client.map(objective, xs, params=params, libraries=libs, pure=False))

            x = run(mapper)
    chosen = Candidate.from_x(x).rounded()
    choice = evaluate(chosen, params, libs)
    return Result(start=start, choice=choice, history=tuple(history), n_evaluations=count[0],
                  runtime=time.perf_counter() - t0, workers=workers, on_bound=tuple(Candidate.from_x(x).on_bound()))
