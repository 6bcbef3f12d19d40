"""The tuning run: screening with pruning, finalists over more seeds, the choice, side studies."""

from __future__ import annotations

import math
import multiprocessing
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from design import observer
from design import params as params_mod

from . import choice as ch
from .evaluate import SEED, RunResult, Summary, Task, init_worker, run_all, run_pruned
from .grid import (
    BOUND_CASE,
    CASES,
    Case,
    PlanCheck,
    case_duration,
    design_rho,
    float_tf_limit,
    grid,
    levant_grid,
    plan_checks,
)

WORKERS = 2
FINAL_SEEDS = (1, 2, 3)  # finalists are re-run with these seeds (worst case over cases and seeds)
QUICK_SEEDS = (1, 2)
NOISE_SCALES = (0.5, 1.0, 2.0)  # bench noise levels of the noise study (cases with nominal sensors)
QUICK_NOISE_SCALES = (1.0,)


@dataclass
class Result:
    """Everything a tuning produces, for the report, the figure and the writer."""

    params_path: Path
    rho_raw: float
    rho: float
    cases: tuple[Case, ...]
    durations: dict[str, float]  # case name -> s per run
    eso: list[Summary]
    levant: list[Summary]
    choice: ch.Choice
    screen: ch.Choice
    unconstrained: ch.Choice | None  # the final choice without the float criterion
    finalists: list[int]  # indices into eso, re-run with every seed
    seeds: tuple[int, ...]
    alternative: int
    current: int | None  # the candidate equal to the parameter file's design, if in the grid
    noise: dict[int, dict[float, dict[str, RunResult]]]  # candidate index -> scale -> case -> run (seed 1)
    scales: tuple[float, ...]
    checks: list[PlanCheck]
    gains: observer.GainCheck
    Ts: float
    t_F_max: float
    est_base: Any
    runtime: float
    stage_times: dict[str, float] = field(default_factory=dict)
    values: dict[tuple[str, str], Any] = field(default_factory=dict)

    @property
    def chosen(self) -> Summary:
        """The chosen candidate's summary."""
        return self.eso[self.choice.index]

    def tf_limit(self, w: float) -> float:
        """Largest t_F with delta(0) of w a normal float [s]."""
        return float_tf_limit(w, self.Ts, max(10.0, self.t_F_max))

    def final_score(self, i: int, float_check: bool = True) -> ch.Score:
        """Candidate i's score over every case and the seeds it ran (finalists: all seeds)."""
        s = self.eso[i]
        return s.score(self.cases, self.seeds if i in self.finalists else (SEED,), float_check)


def _best_upper(eso: list[Summary], cases: tuple[Case, ...], float_check: bool) -> float:
    errs = [sc.error for s in eso if (sc := s.score(cases, (SEED,), float_check)).admissible]
    return min(errs) if errs else math.inf


def tune(params_path: Path, quick: bool = False, workers: int = WORKERS, duration: float | None = None) -> Result:
    """Evaluate the grid, choose, check eq. (13) and the predefined time; nothing is written.

    Parameters
    ----------
    params_path
        The parameter file.
    quick
        Three candidates, runs of t_F + 0.3 s, two seeds (for the test).
    workers
        Worker processes.
    duration
        Seconds per run for every case (default: ``grid.DURATION``).

    Returns
    -------
    Result
    """
    cases = CASES
    if duration is not None and not (math.isfinite(duration) and duration > max(c.t_F for c in cases) + 0.2):
        raise ValueError(f"duration = {duration!r} s: allowed range is > max t_F + 0.2 = "
                         f"{max(c.t_F for c in cases) + 0.2:g} s (the error is measured after t_F + 0.1 s)")
    t0 = time.perf_counter()
    params = params_mod.load(params_path)
    base = tomllib.loads(params_path.read_text())
    rho_raw, rho = design_rho(params)
    cp = params.controller
    Ts, t_F_max = cp.Ts, cp.t_F_max
    cands = grid(rho, quick, (cp.k1, cp.k2))
    current = next((i for i, c in enumerate(cands) if c.Q_diag == tuple(cp.Q_diag) and (c.k1, c.k2) == (cp.k1, cp.k2)
                    and c.q_w == params.estimator.q_w), None)
    dur = {c.name: case_duration(c, duration, quick) for c in cases}
    seeds = QUICK_SEEDS if quick else FINAL_SEEDS
    eso = [Summary(c, float_ok=float_tf_limit(c.w, Ts, max(10.0, t_F_max)) >= t_F_max) for c in cands]
    bound = next(c for c in cases if c.name == BOUND_CASE)
    rest = [c for c in cases if c.name != BOUND_CASE]
    times: dict[str, float] = {}

    def prune(s: Summary) -> str:
        if current is not None and s is eso[current]:
            return ""
        bad = s.failed()
        if bad:
            return "not admissible: " + ", ".join(f"{why} on {case}" for case, why in bad)
        ub = _best_upper(eso, cases, float_check=s.float_ok)
        if ch.cannot_be_chosen(s.lower_bound, ub):
            return f"{BOUND_CASE} error {s.lower_bound * 1e6:.1f} um > {ch.ERR_FACTOR:g} x {ub * 1e6:.1f} um"
        return ""

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=init_worker, initargs=(base,)) as pool:
        # Stage A: the bound case on the whole grid (unstable designs stop at the stroke within ~1 s).
        tk = time.perf_counter()
        tasks = [Task(s.candidate, bound, dur[bound.name]) for s in eso]
        for s, r in zip(eso, run_all(tasks, pool, f"grid: {BOUND_CASE}"), strict=True):
            s.runs[(bound.name, SEED)] = r
        times["A"] = time.perf_counter() - tk
        # Stage B: the other cases, most promising first, skipping what the bound already excludes.
        tk = time.perf_counter()
        order = sorted(eso, key=lambda s: (not (current is not None and s is eso[current]), s.lower_bound))
        run_pruned(order, lambda s: [Task(s.candidate, c, dur[c.name]) for c in rest], prune, pool, workers,
                   "grid: other cases")
        times["B"] = time.perf_counter() - tk
        scores = [s.score(cases, (SEED,)) for s in eso]
        screen = ch.choose(scores)
        fin = set(ch.near_best(scores)) | set(ch.near_best([s.score(cases, (SEED,), False) for s in eso]))
        finalists = sorted(fin | ({current} if current is not None else set()))
        # Stage C: finalists with every seed; the rule on them.
        tk = time.perf_counter()
        tasks = [Task(eso[i].candidate, c, dur[c.name], sd) for i in finalists for sd in seeds if sd != SEED
                 for c in cases]
        for t, r in zip(tasks, run_all(tasks, pool, "finalists: more seeds"), strict=True):
            eso[cands.index(t.candidate)].runs[(t.case.name, t.seed)] = r
        times["C"] = time.perf_counter() - tk

        def final_choice(float_check: bool) -> ch.Choice:
            local = ch.choose([eso[i].score(cases, seeds, float_check) for i in finalists])
            return replace(local, index=finalists[local.index])

        choice = final_choice(True)
        try:
            unconstrained: ch.Choice | None = final_choice(False)
        except ValueError:
            unconstrained = None
        chosen = eso[choice.index].candidate
        # Alternative: the most accurate admissible finalist other than the choice, else the runner-up.
        adm = sorted((i for i in finalists if i != choice.index and eso[i].score(cases, seeds).admissible),
                     key=lambda i: (eso[i].error(seeds), i))
        alternative = adm[0] if adm else choice.index
        # Side studies: Levant's differentiator at the chosen design; noise levels.
        tk = time.perf_counter()
        lev = [Summary(c) for c in levant_grid(chosen, quick)]
        scales = QUICK_NOISE_SCALES if quick else NOISE_SCALES
        noise_idx = sorted({choice.index, alternative} | ({current} if current is not None else set()))
        nominal_cases = [c for c in cases if c.nominal_sensors]
        tasks = [Task(s.candidate, c, dur[c.name]) for s in lev for c in cases]
        tasks += [Task(eso[i].candidate, c, dur[c.name], SEED, sc) for i in noise_idx for sc in scales if sc != 1.0
                  for c in nominal_cases]
        results = run_all(tasks, pool, "Levant + noise levels")
        times["side"] = time.perf_counter() - tk
    noise: dict[int, dict[float, dict[str, RunResult]]] = {i: {sc: {} for sc in scales} for i in noise_idx}
    for i in noise_idx:
        for c in nominal_cases:
            noise[i][1.0][c.name] = eso[i].runs[(c.name, SEED)]
    for t, r in zip(tasks, results, strict=True):
        if t.candidate.kind == "levant":
            next(s for s in lev if s.candidate == t.candidate).runs[(t.case.name, t.seed)] = r
        else:
            for i in noise_idx:
                if eso[i].candidate == t.candidate and t.scale is not None:
                    noise[i][t.scale][t.case.name] = r
    gains = observer.check_gains(chosen.k1, chosen.k2, rho)
    if not gains.ok:
        raise ValueError(f"chosen design fails eq. (13): {gains.message()}")
    values: dict[tuple[str, str], Any] = {
        ("controller", "Q_diag"): list(chosen.Q_diag), ("controller", "k1"): chosen.k1,
        ("controller", "k2"): chosen.k2, ("controller", "rho"): rho, ("estimator", "q_w"): chosen.q_w}
    return Result(params_path=params_path, rho_raw=rho_raw, rho=rho, cases=cases, durations=dur, eso=eso,
                  levant=lev, choice=choice, screen=screen, unconstrained=unconstrained, finalists=finalists,
                  seeds=tuple(seeds), alternative=alternative, current=current, noise=noise, scales=tuple(scales),
                  checks=plan_checks(chosen.Q_diag, Ts), gains=gains, Ts=Ts, t_F_max=t_F_max,
                  est_base=params.estimator, runtime=time.perf_counter() - t0, stage_times=times, values=values)
