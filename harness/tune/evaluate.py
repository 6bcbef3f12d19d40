"""Closed-loop runs of the tune's candidates (``harness.simulate``, CVODES, symbolic CasADi step).

Runs execute in worker processes (:func:`init_worker` receives the parameter document); each
candidate's controller is built from the nominal parameters with the candidate's values, and the
truth plant is the nominal one changed only by the case (valve, ``spread``): the candidates share
their plant integrators (``simulate``'s cache).
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from design import observer
from design import params as params_mod
from design.params import Params

from .choice import Score
from .grid import BOUND_CASE, Candidate, Case

SEED = 1  # screening seed (common random numbers: one noise stream for every candidate)


@dataclass(frozen=True)
class Task:
    """One run: a candidate on a case, at a noise scale (None: the case's) and a seed, for ``duration`` s."""

    candidate: Candidate
    case: Case
    duration: float
    seed: int = SEED
    scale: float | None = None


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run.

    Attributes
    ----------
    error
        max abs(sigma) after t_F + 0.1 s [m].
    tv
        Total variation of u [V].
    t_sat
        Time saturated [s].
    left_stroke
        abs(y) exceeded y_max (the run was then stopped).
    t_end
        Simulated time [s].
    failure
        The simulator's error message, if it failed.
    """

    error: float
    tv: float
    t_sat: float
    left_stroke: bool
    t_end: float
    failure: str = ""

    @property
    def ok(self) -> bool:
        """Inside the stroke, completed, never saturated, finite error."""
        return not self.left_stroke and not self.failure and self.t_sat == 0.0 and math.isfinite(self.error)

    @property
    def worst(self) -> float:
        """The error, +inf for a run that left the stroke or failed."""
        return math.inf if self.left_stroke or self.failure else self.error


# Worker side: the parameter document and per-process caches.
_BASE: dict[str, Any] = {}


def init_worker(base: dict[str, Any]) -> None:
    """Pool initializer: keep the parameter document ``base`` for :func:`run_task`."""
    _BASE.clear()
    _BASE.update(base)
    _params.cache_clear()
    _truth.cache_clear()
    _controller.cache_clear()


def candidate_data(base: dict[str, Any], cand: Candidate) -> dict[str, Any]:
    """The parameter document ``base`` with the candidate's values."""
    d = copy.deepcopy(base)
    c, e = d["controller"], d["estimator"]
    c["Q_diag"], c["k1"], c["k2"], c["rho"] = list(cand.Q_diag), cand.k1, cand.k2, cand.rho
    e["kind"], e["q_w"], e["L"] = cand.kind, cand.q_w, cand.L
    return d


@lru_cache(maxsize=16)
def _params(cand: Candidate) -> Params:
    return params_mod.from_dict(candidate_data(_BASE, cand), source="harness.tune")


@lru_cache(maxsize=1)
def _truth() -> Params:
    d = copy.deepcopy(_BASE)
    d["estimator"]["kind"] = "eso"  # the truth side reads only the plant, the sensors and Ts
    return params_mod.from_dict(d, source="harness.tune (truth)")


@lru_cache(maxsize=4)
def _controller(cand: Candidate) -> Any:
    from harness.simulate import SymbolicController

    return SymbolicController(params=_params(cand))


class _LeftStrokeError(Exception):
    def __init__(self, k: int) -> None:
        super().__init__(k)
        self.k = k


def run_task(task: Task) -> RunResult:
    """One closed-loop run (in a worker process after :func:`init_worker`).

    Parameters
    ----------
    task
        What to run.

    Returns
    -------
    RunResult
        Its metrics; a run whose measured abs(y) exceeds y_max is stopped there.
    """
    from harness.simulate import CONSTANT, PAPER_FORCE, SINE, Sensors, metrics, simulate

    case = task.case
    truth = _truth()
    ctrl = _controller(task.candidate)
    y_max, Ts = truth.domain.y_max, truth.controller.Ts
    scale = case.noise_scale if task.scale is None else task.scale

    def watch(k: int, meas: np.ndarray) -> np.ndarray:
        if abs(meas[3]) > y_max:
            raise _LeftStrokeError(k)
        return meas

    try:
        run = simulate(truth, ctrl, t_F=case.t_F, duration=task.duration,
                       reference=SINE if case.reference == "sine" else CONSTANT, force=PAPER_FORCE,
                       valve=case.valve, sensors=Sensors.bench(truth, scale=scale, seed=task.seed, delay=case.delay),
                       fault=watch, spread=case.spread_dict(truth))
    except _LeftStrokeError as exc:
        return RunResult(math.nan, math.nan, math.nan, True, exc.k * Ts)
    except RuntimeError as exc:
        return RunResult(math.nan, math.nan, math.nan, False, math.nan, failure=str(exc).splitlines()[0])
    m = metrics(run, Ts)
    return RunResult(m["max_sigma_after_tF_0.1"], m["total_variation_u"], m["time_saturated"], False, task.duration)


@dataclass
class Summary:
    """A candidate's runs and what the choice rule sees of them.

    Attributes
    ----------
    candidate
        The design.
    runs
        ``{(case name, seed): RunResult}``.
    float_ok
        delta(0) a normal float up to controller.t_F_max (``grid.float_tf_limit``).
    pruned
        Why the evaluation stopped before every case ran ('' if it did not).
    """

    candidate: Candidate
    runs: dict[tuple[str, int], RunResult] = field(default_factory=dict)
    float_ok: bool = True
    pruned: str = ""

    @property
    def gains_ok(self) -> bool:
        """eq. (13) for the candidate's rho."""
        c = self.candidate
        return observer.check_gains(c.k1, c.k2, c.rho).ok

    def select(self, seeds: Iterable[int] | None = None) -> list[RunResult]:
        """The runs with the given seeds (all runs if None)."""
        keep = None if seeds is None else set(seeds)
        return [r for (_, sd), r in self.runs.items() if keep is None or sd in keep]

    def case_runs(self, case: str, seeds: Iterable[int] | None = None) -> list[RunResult]:
        """The runs of one case."""
        keep = None if seeds is None else set(seeds)
        return [r for (c, sd), r in self.runs.items() if c == case and (keep is None or sd in keep)]

    def case_error(self, case: str, seeds: Iterable[int] | None = None) -> float:
        """Worst error of a case over the seeds [m] (inf: left the stroke; nan: not run)."""
        rs = self.case_runs(case, seeds)
        return max(r.worst for r in rs) if rs else math.nan

    def case_tv(self, case: str, seeds: Iterable[int] | None = None) -> float:
        """Worst TV(u) of a case over the seeds [V] (nan if it left the stroke or did not run)."""
        rs = self.case_runs(case, seeds)
        return max(r.tv for r in rs) if rs else math.nan

    def error(self, seeds: Iterable[int] | None = None) -> float:
        """Worst error over the cases run [m]."""
        rs = self.select(seeds)
        return max(r.worst for r in rs) if rs else math.nan

    def tv(self, seeds: Iterable[int] | None = None) -> float:
        """Worst TV(u) over the cases run [V]."""
        rs = self.select(seeds)
        return max(r.tv for r in rs) if rs else math.nan

    def complete(self, cases: Sequence[Case], seeds: Iterable[int]) -> bool:
        """Every case ran with every seed."""
        return all((c.name, sd) in self.runs for c in cases for sd in seeds)

    def failed(self) -> list[tuple[str, str]]:
        """(case, reason) of every run that is not ok."""
        out = []
        for (case, _), r in sorted(self.runs.items()):
            why = ("stroke" if r.left_stroke else "failed" if r.failure else "saturated" if r.t_sat > 0 else "")
            if why and (case, why) not in out:
                out.append((case, why))
        return out

    def score(self, cases: Sequence[Case], seeds: Iterable[int], float_check: bool = True) -> Score:
        """The choice rule's view: worst error and TV over the runs of ``cases`` and ``seeds``, and admissibility.

        Admissible: every case ran with every seed, every run ok, eq. (13), and (with
        ``float_check``) the float criterion.
        """
        seeds, names = tuple(seeds), {c.name for c in cases}
        rs = [r for (c, sd), r in self.runs.items() if c in names and sd in seeds]
        ok = (self.complete(cases, seeds) and all(r.ok for r in rs) and self.gains_ok
              and (self.float_ok or not float_check))
        return Score(error=max((r.worst for r in rs), default=math.nan), tv=max((r.tv for r in rs), default=math.nan),
                     admissible=ok)

    @property
    def lower_bound(self) -> float:
        """The screening error of :data:`grid.BOUND_CASE`: a lower bound of the worst error [m]."""
        return self.case_error(BOUND_CASE, (SEED,))


def run_all(tasks: Sequence[Task], pool: ProcessPoolExecutor | None, desc: str) -> list[RunResult]:
    """The results of ``tasks`` in order, through the pool (or serially), with a progress bar."""
    from tqdm import tqdm

    out: list[RunResult | None] = [None] * len(tasks)
    with tqdm(total=len(tasks), desc=desc, unit="run", file=sys.stderr, mininterval=0.5) as bar:
        if pool is None:
            for i, t in enumerate(tasks):
                out[i] = run_task(t)
                bar.update()
        else:
            futs = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
            while futs:
                done, _ = wait(futs, return_when=FIRST_COMPLETED)
                for f in done:
                    out[futs.pop(f)] = f.result()
                    bar.update()
    return [r for r in out if r is not None]


def run_pruned(order: Sequence[Summary], tasks_of: Callable[[Summary], list[Task]],
               prune: Callable[[Summary], str], pool: ProcessPoolExecutor | None, workers: int, desc: str) -> None:
    """Run the candidates' tasks in ``order``, asking ``prune`` before each candidate starts.

    Parameters
    ----------
    order
        The candidates, most promising first.
    tasks_of
        The tasks of a candidate; their results go to ``summary.runs``.
    prune
        Called with a candidate just before its tasks are submitted (so it sees every candidate
        completed by then): '' to run it, else the reason it is skipped (stored in ``pruned``).
    pool, workers
        The process pool and its size (None: serially).
    desc
        Progress-bar label.
    """
    from tqdm import tqdm

    queue = list(order)
    inflight: dict[Future[RunResult], tuple[Summary, Task]] = {}
    with tqdm(total=sum(len(tasks_of(s)) for s in order), desc=desc, unit="run", file=sys.stderr,
              mininterval=0.5) as bar:
        while queue or inflight:
            while queue and (pool is None or len(inflight) < 2 * workers):
                s = queue.pop(0)
                ts, why = tasks_of(s), prune(s)
                if why:
                    s.pruned = why
                    bar.total -= len(ts)
                    bar.refresh()
                    continue
                if pool is None:
                    for t in ts:
                        s.runs[(t.case.name, t.seed)] = run_task(t)
                        bar.update()
                    continue
                for t in ts:
                    inflight[pool.submit(run_task, t)] = (s, t)
            if not inflight:
                continue
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for f in done:
                s, t = inflight.pop(f)
                s.runs[(t.case.name, t.seed)] = f.result()
                bar.update()
