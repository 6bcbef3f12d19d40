"""Tuning as a design step (``python -m harness.tune [--params FILE] [--write] [--quick] [--out docs]``).

Chooses the nominal weight ``controller.Q_diag``, the super-twisting gains ``controller.k1, k2``, the
design bound ``controller.rho`` and the ESO's noise-model intensity ``estimator.q_w`` against the
bench's sensor model and a spread of truth plants, by closed-loop simulation (``harness.simulate``,
CVODES; symbolic CasADi step).

Design knobs and grid
---------------------
* Nominal weight: :math:`Q = \\operatorname{diag}(w^6, w^4, w^2)`, R = 1, whose closed-loop poles are
  those of Q = I scaled by w, for w in :data:`W_GRID` (12 is the largest that keeps delta(0) a normal
  float up to t_F_max = 5 s, see below).
* ESO noise model: q_w in :data:`QW_GRID` [(m/s^5)^2/Hz] (its poles: ``design.estimator.eso_poles``).
* Super-twisting gains: every pair satisfies eq. (13) for the new rho (``observer.check_gains``):
  Levant's rule ``observer.design_gains(rho, LEVANT_MARGIN)`` (margin 25 > 20.85, the least margin at
  which that rule's k1 meets eq. (13)), the fixed pairs of :data:`FIXED_PAIRS` (two smaller, one
  larger), and the parameter file's current pair when it meets eq. (13) for the new rho.
* Side by side (not part of the choice; the default estimator stays ``"eso"``): Levant's
  differentiator with L in :data:`L_GRID` at the chosen w and gains.

Evaluation
----------
Each candidate runs the paper's sine reference with t_F = 2 s and F_ext = 500 sin(0.5 t) N for
:data:`DURATION` s, bench sensors (``Sensors.bench(params, scale, seed=SEED)``, one seed for every
run: common random numbers, so candidates differ by design and not by draw) on three truth plants
(:data:`PLANTS`): the matched plant (the controller's polynomials), the ISO 6358 valve (mismatched)
and the matched valve with the moving mass M x 1.2 (truth only: ``simulate`` takes the truth from the
params it is given, the controller is built from the nominal ones). Per run: max abs(sigma) after
t_F + 0.1 s, TV(u), the time saturated, and whether the carriage left the stroke (abs(y) > y_max;
the run is then stopped). Per candidate: the worst error and the worst TV over the three plants.

Choice rule
-----------
Two stages: the whole grid is screened with seed SEED; the candidates within ERR_FACTOR of the
screening's best error (with and without the float criterion below) and the parameter file's current
design are re-run with :data:`FINAL_SEEDS`, and the rule is applied to these finalists with the worst
case over plants and seeds (one seed's noise moves the worst error by tenths of a micrometre, as much
as the best designs differ).

A candidate is *admissible* when every run completed inside the stroke, never saturated (a
saturation hands u_n to the recovery law and so abandons the predefined-time plan), its gains meet
eq. (13), and its Q keeps the plan representable in the single-precision build over the whole
accepted range of t_F: delta(0) of the paper's two initial conditions stays a normal float
(>= FLT_MIN = 1.18e-38) for every t_F up to ``controller.t_F_max`` (delta(0) ~ e^(-w t_F); below
FLT_MIN it loses its relative precision, and the plan with it). Among admissible ESO candidates, with
e* the best worst-case error:

1. TV_ref = the smallest worst-case TV(u) among those with error <= ERR_FACTOR e* (1.5);
2. the TV budget is TV_FACTOR x TV_ref (2);
3. the choice is the smallest worst-case error within the budget (ties: smaller TV).

So the chosen error is never worse than 1.5 e*, and its TV never more than twice what a design that
accurate needs: accuracy is bought with input activity only while the price stays within 2x. The
report also gives the choice without the float criterion, and says when the choice sits on an edge
of the grid.

rho and the predefined time
---------------------------
With the acceleration decomposition Lambda = -F_ext'/M, so rho = RHO_MARGIN x max abs(F_ext'')/M over
the paper's force (sampled, ``observer.measure_rho``), rounded up to 3 digits. Eq. (13) is checked for
the chosen gains, and delta(0) of the chosen Q is printed for the paper's two initial conditions at
t_F = 2 s, with x_s(t_F) of the sampled (ZOH) nominal loop run from it: the predefined time holds
when it is 0 to rounding.

``--duration`` sets the run length (default DURATION = 4 s: the error window t_F + 0.1 .. 4 s covers
less than a sixth of the force's 12.6 s period; longer runs see larger peaks, see docs/tune.md).

``--write`` rewrites ``Q_diag``, ``k1``, ``k2``, ``rho`` in [controller] and ``q_w`` in [estimator] of
the parameter file in place (:func:`write_values`: those lines only, comments kept); without it the
lines are printed. ``--out`` receives ``tune.md`` and ``figures/tune_tradeoff.png``.
"""

from __future__ import annotations

import copy
import math
import multiprocessing
import re
import sys
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from design import estimator as est_mod
from design import nominal, observer
from design import params as params_mod
from design.cli import Parser
from design.params import Params

W_GRID = (3.0, 5.0, 7.0, 10.0, 12.0, 14.0)  # 1/s-scale of the nominal poles (Q = diag(w^6, w^4, w^2))
QW_GRID = (1.0e3, 1.0e4, 1.0e5)  # (m/s^5)^2/Hz
L_GRID = (3.0, 10.0, 30.0)  # m/s^3, Levant differentiator (side by side)
FIXED_PAIRS = ((30.0, 100.0), (60.0, 200.0), (700.0, 1500.0))  # (k1, k2), each checked against eq. (13)
LEVANT_MARGIN = 25.0  # observer.design_gains margin: its k1 meets eq. (13) only for margin > 20.85
RHO_MARGIN = 1.1  # rho = RHO_MARGIN * max|F_ext''| / M
ERR_FACTOR = 1.5  # candidates within this factor of the best error set the TV reference ...
TV_FACTOR = 2.0  # ... and the TV budget is this factor times that reference
NOISE_SCALES = (0.5, 1.0, 2.0)  # bench noise levels of the trade-off figure's second panel
QUICK_NOISE_SCALES = (1.0, 2.0)  # ... with --quick
PLANTS: dict[str, tuple[str, float]] = {"matched": ("poly", 1.0), "iso": ("iso", 1.0), "M+20%": ("poly", 1.2)}
T_F = 2.0  # s
DURATION = 4.0  # s per run
QUICK_DURATION = 2.5  # s per run with --quick
SEED = 1  # screening seed
FINAL_SEEDS = (1, 2, 3)  # finalists are re-run with these seeds (worst case over plants and seeds)
QUICK_SEEDS = (1, 2)
WORKERS = 2
X0S = {"sine": (0.0, -0.04, 0.0), "constant": (-0.04, 0.0, 0.0)}  # paper's x_s(0) [m, m/s, m/s^2]
FLT_MIN = float(np.finfo(np.float32).tiny)  # smallest normal single-precision number
TF_SCAN = 0.05  # s, step of the scan for the largest t_F whose delta(0) is a normal float


# --------------------------------------------------------------------------------------------------
# Writing the choice into the TOML


_SECTION_RE = re.compile(r"^\s*\[\[?\s*(?P<name>[^\]\[]+?)\s*\]\]?\s*(?:#.*)?$")
_KEY_RE = re.compile(r"^(?P<head>\s*(?P<key>[A-Za-z0-9_-]+)\s*=\s*)(?P<rest>.*?)(?P<eol>\r?\n?)$")


def format_value(value: Any) -> str:
    """A TOML literal for a number, bool, string or list of those (floats round-trip exactly)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"value {value!r}: not a finite number")
        if value.is_integer() and 1e4 <= abs(value) < 1e16:
            mant, exp = f"{value:.17e}".split("e")
            mant = mant.rstrip("0")
            return f"{mant}0e{int(exp)}" if mant.endswith(".") else f"{mant}e{int(exp)}"
        r = repr(value)
        if "e" in r:
            mant, exp = r.split("e")
            return f"{mant if '.' in mant else mant + '.0'}e{int(exp)}"
        return r
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    raise ValueError(f"value {value!r}: expected a number, bool, string or list")


def _split_comment(rest: str) -> tuple[str, str, str]:
    """(value, gap, comment) of the text after ``key =``; '#' inside strings is not a comment."""
    quote = ""
    for i, ch in enumerate(rest):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            value = rest[:i].rstrip()
            return value, rest[len(value):i], rest[i:]
    value = rest.rstrip()
    return value, rest[len(value):], ""


def _depth(value: str) -> int:
    """Open minus closed brackets and braces outside strings."""
    quote, d = "", 0
    for ch in value:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            d += 1
        elif ch in "]}":
            d -= 1
    return d


def edit_values(text: str, values: Mapping[tuple[str, str], Any], source: str = "<text>") -> str:
    """``text`` with the ``key = value`` line of each (section, key) given a new value.

    Only lines directly inside ``[section]`` (not its sub-tables) are considered; each key must
    occur there exactly once on a single-line assignment. The value is replaced, the trailing
    comment kept at its column when the new value fits, and every other byte is unchanged.

    Raises
    ------
    ValueError
        Naming the section and the key, when a key is found 0 or more than once in its section, or
        its value spans lines; and when the result is not valid TOML with the new values.
    """
    lines = text.splitlines(keepends=True)
    section = ""
    hits: dict[tuple[str, str], list[int]] = {sk: [] for sk in values}
    depth = 0  # open brackets of a multi-line value: its lines are neither headers nor keys
    for i, line in enumerate(lines):
        if depth > 0:
            depth += _depth(_split_comment(line)[0])
            continue
        m = _SECTION_RE.match(line)
        if m:
            section = m.group("name").strip()
            continue
        m = _KEY_RE.match(line)
        if m:
            depth = max(0, _depth(_split_comment(m.group("rest"))[0]))
            if (section, m.group("key")) in hits:
                hits[(section, m.group("key"))].append(i)
    for (sec, key), where in hits.items():
        if len(where) != 1:
            found = "not found" if not where else f"found {len(where)} times (lines {[w + 1 for w in where]})"
            raise ValueError(f"[{sec}] {key}: {found} in {source}; expected exactly one `{key} = ...` line there")
    for (sec, key), (i,) in hits.items():
        m = _KEY_RE.match(lines[i])
        assert m is not None
        old, gap, comment = _split_comment(m.group("rest"))
        if _depth(old) != 0:
            raise ValueError(f"[{sec}] {key}: its value spans several lines in {source}; edit it by hand")
        new = format_value(values[(sec, key)])
        if comment:
            pad = len(old) + len(gap) - len(new)
            gap = " " * (pad if pad >= 1 else max(1, min(len(gap), 2)))
        lines[i] = m.group("head") + new + gap + comment + m.group("eol")
    out = "".join(lines)
    try:
        doc = tomllib.loads(out)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: the edited file is not valid TOML ({exc})") from None
    for (sec, key), v in values.items():
        table: Any = doc
        for part in sec.split("."):
            table = table[part]
        got = table[key]
        want = list(v) if isinstance(v, tuple) else v
        if got != want:
            raise ValueError(f"[{sec}] {key}: wrote {format_value(v)} but the file reads back {got!r}")
    return out


def write_values(path: Path | str, values: Mapping[tuple[str, str], Any],
                 validate: Callable[[str], None] | None = None) -> str:
    """Rewrite the ``key = value`` lines of ``values`` ({(section, key): value}) in the file, atomically.

    See :func:`edit_values`. ``validate(new_text)`` (optional) may raise ValueError to refuse the
    result before anything is written. Returns the new text.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"parameter file {str(path)!r}: cannot be read ({exc.strerror})") from None
    new = edit_values(text, values, str(path))
    if validate is not None:
        validate(new)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)
    return new


# --------------------------------------------------------------------------------------------------
# Candidates, runs and the choice


@dataclass(frozen=True)
class Candidate:
    """One design: estimator kind, w (Q = diag(w^6, w^4, w^2)), q_w or L, gains, rho."""

    kind: str  # "eso" or "levant"
    w: float
    q_w: float
    k1: float
    k2: float
    rho: float
    L: float = 10.0

    @property
    def Q_diag(self) -> tuple[float, float, float]:
        return (self.w**6, self.w**4, self.w**2)

    @property
    def label(self) -> str:
        est = f"q_w={_sci(self.q_w)}" if self.kind == "eso" else f"Levant L={self.L:g}"
        return f"w={self.w:g} {est} k1={self.k1:g} k2={self.k2:g}"


@dataclass(frozen=True)
class Task:
    candidate: Candidate
    plant: str
    scale: float
    duration: float
    seed: int = SEED


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run: error = max abs(sigma) after t_F + 0.1 s [m], tv = TV(u) [V]."""

    error: float
    tv: float
    t_sat: float  # s saturated
    left_stroke: bool
    t_end: float  # s simulated (earlier than the duration when the carriage left the stroke)
    failure: str = ""

    @property
    def ok(self) -> bool:
        return not self.left_stroke and not self.failure and self.t_sat == 0.0 and math.isfinite(self.error)


@dataclass(frozen=True)
class Score:
    """What the choice rule sees of a candidate: worst error [m], worst TV [V], admissible."""

    error: float
    tv: float
    admissible: bool


@dataclass(frozen=True)
class Choice:
    index: int
    best_error: float
    tv_reference: float
    tv_budget: float


def choose(scores: Sequence[Score], err_factor: float = ERR_FACTOR, tv_factor: float = TV_FACTOR) -> Choice:
    """The choice rule of the module docstring on a table of scores (pure)."""
    adm = [i for i, s in enumerate(scores) if s.admissible and math.isfinite(s.error) and math.isfinite(s.tv)]
    if not adm:
        raise ValueError("no admissible candidate: every one left the stroke, saturated, failed eq. (13) "
                         "or underflows float")
    best = min(scores[i].error for i in adm)
    tv_ref = min(scores[i].tv for i in adm if scores[i].error <= err_factor * best)
    budget = tv_factor * tv_ref
    idx = min((i for i in adm if scores[i].tv <= budget), key=lambda i: (scores[i].error, scores[i].tv, i))
    return Choice(index=idx, best_error=best, tv_reference=tv_ref, tv_budget=budget)


@dataclass
class Summary:
    candidate: Candidate
    runs: dict[str, RunResult] = field(default_factory=dict)  # plant -> run at noise scale 1
    float_ok: bool = True  # delta(0) a normal float up to controller.t_F_max (see float_tf_limit)
    more: dict[tuple[str, int], RunResult] = field(default_factory=dict)  # (plant, seed) -> run, finalists only

    @property
    def gains_ok(self) -> bool:
        return observer.check_gains(self.candidate.k1, self.candidate.k2, self.candidate.rho).ok

    @property
    def error(self) -> float:
        errs = [r.error if not r.left_stroke else math.inf for r in self.runs.values()]
        return max(errs) if errs else math.nan

    @property
    def tv(self) -> float:
        tvs = [r.tv for r in self.runs.values()]
        return max(tvs) if tvs else math.nan

    def score_of(self, float_check: bool = True) -> Score:
        ok = bool(self.runs) and all(r.ok for r in self.runs.values()) and self.gains_ok
        return Score(error=self.error, tv=self.tv, admissible=ok and (self.float_ok or not float_check))

    @property
    def score(self) -> Score:
        return self.score_of(True)

    def _all(self) -> list[RunResult]:
        return [*self.runs.values(), *self.more.values()]

    @property
    def final_error(self) -> float:
        """Worst error over the plants and every seed run (the screening seed alone if not a finalist)."""
        errs = [r.error if not r.left_stroke else math.inf for r in self._all()]
        return max(errs) if errs else math.nan

    @property
    def final_tv(self) -> float:
        tvs = [r.tv for r in self._all()]
        return max(tvs) if tvs else math.nan

    def final_score_of(self, float_check: bool = True) -> Score:
        ok = bool(self.runs) and all(r.ok for r in self._all()) and self.gains_ok
        return Score(error=self.final_error, tv=self.final_tv, admissible=ok and (self.float_ok or not float_check))

    def seed_error(self, seed: int) -> float:
        runs = list(self.runs.values()) if seed == SEED else [r for (_, sd), r in self.more.items() if sd == seed]
        errs = [r.error if not r.left_stroke else math.inf for r in runs]
        return max(errs) if errs else math.nan


def design_rho(params: Params, margin: float = RHO_MARGIN) -> tuple[float, float]:
    """(max abs(F_ext'')/M [m/s^4] of the paper's force, rho = margin times it rounded up to 3 digits)."""
    from harness.simulate import PAPER_FORCE

    period = 2 * math.pi / PAPER_FORCE.omega
    t = np.linspace(0.0, 2 * period, 200001)
    raw = observer.measure_rho(t, -PAPER_FORCE.rate(t) / params.plant.M)  # max |Lambda'|, Lambda = -F'/M
    return raw, _round_up(margin * raw, 3)


def _round_up(x: float, digits: int) -> float:
    q = 10.0 ** (math.floor(math.log10(abs(x))) - digits + 1)
    return float(round(math.ceil(x / q - 1e-9) * q, 12))


def gain_pairs(rho: float, current: tuple[float, float] | None = None) -> list[tuple[float, float]]:
    """The (k1, k2) pairs of the grid: Levant's rule (k1 rounded up to 0.1, k2 to 1), FIXED_PAIRS, and the
    parameter file's current pair when it meets eq. (13) for rho."""
    k1, k2 = observer.design_gains(rho, LEVANT_MARGIN)
    levant = (math.ceil(k1 * 10.0) / 10.0, float(round(k2)))
    extra = {current} if current is not None and observer.check_gains(*current, rho).ok else set()
    pairs = sorted({levant, *FIXED_PAIRS, *extra})
    for a, b in pairs:
        chk = observer.check_gains(a, b, rho)
        if not chk.ok:
            raise ValueError(f"grid pair: {chk.message()}")
    return pairs


def grid(rho: float, quick: bool = False, current: tuple[float, float] | None = None) -> list[Candidate]:
    """The ESO candidates (``--quick``: three of them); ``current``: the file's (k1, k2), added to the pairs."""
    pairs = gain_pairs(rho, current)
    if quick:
        lev = next(p for p in gain_pairs(rho) if p not in FIXED_PAIRS)
        return [Candidate("eso", 10.0, 1.0e4, 60.0, 200.0, rho), Candidate("eso", 5.0, 1.0e4, 60.0, 200.0, rho),
                Candidate("eso", 10.0, 1.0e3, *lev, rho)]
    return [Candidate("eso", w, q, k1, k2, rho) for w in W_GRID for q in QW_GRID for k1, k2 in pairs]


def levant_grid(chosen: Candidate, quick: bool = False) -> list[Candidate]:
    return [replace(chosen, kind="levant", L=L) for L in ((10.0,) if quick else L_GRID)]


# Worker side: the base TOML document, and per-process caches of params and controllers.
_BASE: dict[str, Any] = {}


def _init_worker(base: dict[str, Any]) -> None:
    _BASE.clear()
    _BASE.update(base)


def candidate_data(base: dict[str, Any], cand: Candidate, mass_factor: float = 1.0) -> dict[str, Any]:
    """The parameter document with the candidate's values (and the truth mass times ``mass_factor``)."""
    d = copy.deepcopy(base)
    c, e = d["controller"], d["estimator"]
    c["Q_diag"], c["k1"], c["k2"], c["rho"] = list(cand.Q_diag), cand.k1, cand.k2, cand.rho
    e["kind"], e["q_w"], e["L"] = cand.kind, cand.q_w, cand.L
    d["plant"]["M"] = d["plant"]["M"] * mass_factor
    return d


@lru_cache(maxsize=16)
def _params(cand: Candidate, mass_factor: float) -> Params:
    return params_mod.from_dict(candidate_data(_BASE, cand, mass_factor), source="harness.tune")


@lru_cache(maxsize=4)
def _controller(cand: Candidate) -> Any:
    from harness.simulate import SymbolicController

    return SymbolicController(_params(cand, 1.0))


class _LeftStrokeError(Exception):
    def __init__(self, k: int) -> None:
        super().__init__(k)
        self.k = k


def run_task(task: Task) -> RunResult:
    """One closed-loop run of a task (in a worker process after :func:`_init_worker`)."""
    from harness.simulate import PAPER_FORCE, SINE, Sensors, metrics, simulate

    valve, mass = PLANTS[task.plant]
    params = _params(task.candidate, 1.0)
    truth = _params(task.candidate, mass)  # the controller keeps the nominal mass
    ctrl = _controller(task.candidate)
    y_max, Ts = params.domain.y_max, params.controller.Ts

    def watch(k: int, meas: np.ndarray) -> np.ndarray:
        if abs(meas[3]) > y_max:
            raise _LeftStrokeError(k)
        return meas

    try:
        run = simulate(truth, ctrl, t_F=T_F, duration=task.duration, reference=SINE, force=PAPER_FORCE,
                       valve=valve, sensors=Sensors.bench(params, scale=task.scale, seed=task.seed), fault=watch)
    except _LeftStrokeError as exc:
        return RunResult(math.nan, math.nan, math.nan, True, exc.k * Ts)
    except RuntimeError as exc:
        return RunResult(math.nan, math.nan, math.nan, False, math.nan, failure=str(exc).splitlines()[0])
    m = metrics(run, Ts)
    return RunResult(m["max_sigma_after_tF_0.1"], m["total_variation_u"], m["time_saturated"], False, task.duration)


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
            for f in as_completed(futs):
                out[futs[f]] = f.result()
                bar.update()
    return [r for r in out if r is not None]


# --------------------------------------------------------------------------------------------------
# The predefined-time check and reporting


@dataclass(frozen=True)
class PlanCheck:
    name: str
    x0: tuple[float, float, float]
    delta0: np.ndarray
    xs_tF: np.ndarray  # x_s at sample N of the sampled nominal loop run from delta(0)


def plan_checks(Q_diag: Sequence[float], Ts: float, t_F: float = T_F) -> list[PlanCheck]:
    """delta(0) of Q for the paper's initial conditions and x_s(t_F) of the sampled loop it drives."""
    c = nominal.chain(3, np.diag(Q_diag))
    Acl, G, _ = nominal.sampled_loop(c, Ts)
    E = nominal.delta_transition(c, Ts)  # delta_{k+1} = E delta_k, as the embedded step
    N = int(nominal.horizon_samples(t_F, Ts))
    out = []
    for name, x0 in X0S.items():
        d0 = nominal.delta0_sampled(c, t_F, np.array(x0), Ts)
        x, d = np.array(x0, dtype=float), d0.copy()
        for _ in range(N):
            x, d = Acl @ x + G @ d, E @ d
        out.append(PlanCheck(name, x0, d0, x))
    return out


@lru_cache(maxsize=64)
def float_tf_limit(w: float, Ts: float, t_F_hi: float = 10.0) -> float:
    """The largest t_F (on a TF_SCAN grid up to t_F_hi) below which delta(0) of Q = diag(w^6, w^4, w^2)
    for the paper's two x_s(0) stays a normal float in every component [s]; t_F_hi if it never fails."""
    c = nominal.chain(3, np.diag((w**6, w**4, w**2)))
    x0s = np.array(list(X0S.values())).T
    last = 0.0
    for t in np.arange(TF_SCAN, t_F_hi + 1e-9, TF_SCAN):
        if np.min(np.abs(nominal.plan_gain(c, float(t), Ts) @ x0s)) < FLT_MIN:
            return last
        last = float(round(t, 6))
    return last


def poles_nominal(w: float) -> np.ndarray:
    c = nominal.chain(3, np.diag((w**6, w**4, w**2)))
    return np.linalg.eigvals(c.Ac)


def fmt_poles(p: np.ndarray) -> str:
    """Poles as '-a, -b±cj' (3 significant digits), conjugate pairs once, ordered by magnitude."""
    p = np.asarray(p, dtype=complex)
    parts = []
    for z in sorted(p, key=lambda z: (abs(z), -z.imag)):
        if z.imag < -1e-9 * max(1.0, abs(z)):
            continue
        if abs(z.imag) <= 1e-9 * max(1.0, abs(z)):
            parts.append(f"{z.real:.3g}")
        else:
            parts.append(f"{z.real:.3g}±{z.imag:.3g}j")
    return ", ".join(parts)


def _sci(x: float) -> str:
    """1e4-style short form of a power-of-ten-ish number."""
    m, e = f"{x:.2g}".split("e") if "e" in f"{x:.2g}" else (f"{x:g}", "")
    return f"{m}e{int(e)}" if e else m


def _um(x: float) -> str:
    return "left stroke" if x == math.inf else ("-" if not math.isfinite(x) else f"{x * 1e6:.2f}")


def _run_cell(r: RunResult | None) -> tuple[str, str]:
    if r is None:
        return "-", "-"
    if r.left_stroke:
        return f"left stroke ({r.t_end:.2f} s)", "-"
    if r.failure:
        return "failed", "-"
    flag = f" sat {r.t_sat * 1e3:.0f} ms" if r.t_sat > 0 else ""
    return f"{r.error * 1e6:.2f}{flag}", f"{r.tv:.1f}"


@dataclass
class Result:
    """Everything a tuning produces, for the report, the figure and the writer."""

    params_path: Path
    rho_raw: float
    rho: float
    eso: list[Summary]
    levant: list[Summary]
    choice: Choice
    alternative: int
    noise: dict[int, dict[float, dict[str, RunResult]]]  # candidate index -> scale -> plant -> run
    checks: list[PlanCheck]
    gains: observer.GainCheck
    duration: float
    runtime: float
    Ts: float
    est_base: Any
    t_F_max: float
    values: dict[tuple[str, str], Any] = field(default_factory=dict)
    unconstrained: Choice | None = None  # the choice without the float criterion
    scales: tuple[float, ...] = NOISE_SCALES  # noise scales evaluated for the chosen design and the alternative
    current: int | None = None  # the candidate equal to the parameter file's current design, if in the grid
    screen: Choice | None = None  # stage 1: the rule on the screening seed alone
    finalists: list[int] = field(default_factory=list)  # indices into eso re-run with every seed
    seeds: tuple[int, ...] = FINAL_SEEDS

    @property
    def chosen(self) -> Summary:
        return self.eso[self.choice.index]

    def tf_limit(self, w: float) -> float:
        return float_tf_limit(w, self.Ts, max(10.0, self.t_F_max))


def notes(res: Result) -> list[str]:
    """What the reader of the choice should know: the float criterion's effect, grid edges."""
    c = res.chosen.candidate
    out = []
    if res.unconstrained is not None and res.unconstrained.index != res.choice.index:
        u = res.eso[res.unconstrained.index]
        out.append(f"without the float criterion the rule would choose {u.candidate.label} (worst error "
                   f"{u.final_error * 1e6:.2f} um, worst TV {u.final_tv:.2f} V), but delta(0) of w = {u.candidate.w:g} "
                   "leaves "
                   f"the normal floats beyond t_F = {res.tf_limit(u.candidate.w):g} s < t_F_max = {res.t_F_max:g} s")
    ws = sorted({s.candidate.w for s in res.eso})
    ws_ok = [w for w in ws if res.tf_limit(w) >= res.t_F_max]
    if ws_ok and c.w == max(ws_ok) and c.w < max(ws):
        out.append(f"w = {c.w:g} is the largest w of the grid the float criterion admits (t_F limit "
                   f"{res.tf_limit(c.w):g} s >= t_F_max = {res.t_F_max:g} s)")
    elif c.w in (min(ws), max(ws)) and len(ws) > 1:
        out.append(f"w = {c.w:g} is on the edge of the grid {ws}: the optimum may lie beyond it")
    qs = sorted({s.candidate.q_w for s in res.eso})
    if c.q_w in (min(qs), max(qs)) and len(qs) > 1:
        out.append(f"q_w = {_sci(c.q_w)} is on the edge of the grid {[_sci(q) for q in qs]}: the optimum may lie "
                   "beyond it")
    return out


def noise_error(res: Result, idx: int, scale: float) -> float:
    runs = res.eso[idx].runs if scale == 1.0 else res.noise[idx][scale]
    return max((r.error if not r.left_stroke else math.inf) for r in runs.values())


def _eso_poles(res: Result, q_w: float) -> str:
    return fmt_poles(est_mod.eso_poles(replace(res.est_base, q_w=q_w), res.Ts))


def _admissible(s: Summary) -> str:
    if s.score.admissible:
        return "yes"
    why = [w for w, bad in (("stroke", any(r.left_stroke for r in s.runs.values())),
                            ("saturated", any(r.t_sat > 0 for r in s.runs.values() if math.isfinite(r.t_sat))),
                            ("failed", any(r.failure for r in s.runs.values())), ("eq. (13)", not s.gains_ok),
                            ("float", not s.float_ok)) if bad]
    return "no (" + ", ".join(why) + ")"


def _seed_spread(res: Result) -> float:
    """Largest max - min over seeds of a finalist's worst error [m]."""
    spreads = []
    for i in res.finalists:
        e = [res.eso[i].seed_error(sd) for sd in res.seeds]
        if all(math.isfinite(x) for x in e):
            spreads.append(max(e) - min(e))
    return max(spreads) if spreads else math.nan


def markdown(res: Result) -> str:
    ch, c = res.chosen, res.chosen.candidate
    pl = list(PLANTS)
    lines = [
        "# Tuning: nominal weight, super-twisting gains, ESO noise model (`make tune`)",
        "",
        f"Generated by `python -m harness.tune` from `{res.params_path.name}` in {res.runtime:.0f} s "
        f"({WORKERS} worker processes). Each candidate: sine reference, t_F = {T_F:g} s, "
        f"F_ext = 500 sin(0.5 t) N, {res.duration:g} s runs, bench sensors (noise scale 1, seed {SEED}) on three "
        "truth plants: matched (the controller's polynomials), ISO 6358 valve (mismatched) and M x 1.2 "
        "(matched valve, truth mass only). Error = max abs(sigma) after t_F + 0.1 s [um]; TV = total variation "
        "of u [V]; \"sat\" = saturated (the recovery law takes over).",
        "",
        "## Choice rule",
        "",
        "Admissible: every run inside the stroke, never saturated, gains meeting eq. (13), and delta(0) of the "
        f"paper's two initial conditions a normal float (>= {FLT_MIN:.3g}) for every t_F up to t_F_max = "
        f"{res.t_F_max:g} s (single-precision build; delta(0) ~ e^(-w t_F)). Among the admissible "
        f"ESO candidates, with e* the best worst-case error, TV_ref = the smallest worst-case TV among those "
        f"within {ERR_FACTOR:g} e*, budget = {TV_FACTOR:g} TV_ref; the choice is the smallest worst-case error "
        "within the budget. The chosen error is therefore within 1.5 e*, and its TV within twice what that "
        "accuracy needs.",
        "",
        "Two stages: the whole grid is screened with one noise seed; the candidates within "
        f"{ERR_FACTOR:g} e* of the screening (with and without the float criterion) and the parameter file's "
        f"current design are re-run with seeds {', '.join(map(str, res.seeds))}, and the rule is applied to these "
        f"finalists with the worst case over plants and seeds (the worst error of one finalist varies by up to "
        f"{_seed_spread(res) * 1e6:.2f} um from seed to seed here).",
        "",
        f"Here: screening e* = {res.screen.best_error * 1e6:.2f} um -> {len(res.finalists)} finalist(s); "
        f"final e* = {res.choice.best_error * 1e6:.2f} um, TV_ref = {res.choice.tv_reference:.2f} V, "
        f"budget = {res.choice.tv_budget:.2f} V.",
        "",
        *[f"- Note: {n}." for n in notes(res)],
        "",
        "## Chosen design",
        "",
        f"- **w = {c.w:g}**: Q_diag = {format_value(list(c.Q_diag))}, "
        f"nominal poles {fmt_poles(poles_nominal(c.w))} 1/s",
        f"- **q_w = {format_value(c.q_w)}** (m/s^5)^2/Hz: ESO poles {_eso_poles(res, c.q_w)} 1/s",
        f"- **k1 = {c.k1:g}, k2 = {c.k2:g}**, **rho = {res.rho:g}** m/s^4 "
        f"(= {RHO_MARGIN:g} x max abs(F_ext'')/M = {RHO_MARGIN:g} x {res.rho_raw:.4g}, rounded up)",
        f"- eq. (13): {res.gains.message()}",
        f"- worst error {ch.final_error * 1e6:.2f} um, worst TV(u) {ch.final_tv:.2f} V (plants x seeds "
        f"{', '.join(map(str, res.seeds))})",
        *([f"- the parameter file's current design ({res.eso[res.current].candidate.label}, row {res.current}): "
           f"worst error {res.eso[res.current].final_error * 1e6:.2f} um, "
           f"worst TV(u) {res.eso[res.current].final_tv:.2f} V"]
          if res.current is not None else []),
        "",
        "Predefined time, sampled nominal loop (ZOH, Ts = 1 ms) of the chosen Q at t_F = 2 s:",
        "",
        "| x_s(0) | delta(0) [m, m/s, m/s^2] | abs(x_s(t_F)) |",
        "|---|---|---|",
    ]
    for pc in res.checks:
        lines.append(f"| {pc.name} {list(pc.x0)} | [{', '.join(f'{v:.6g}' for v in pc.delta0)}] | "
                     f"{np.linalg.norm(pc.xs_tF):.1e} |")
    lines += ["", "Lines `--write` puts into the parameter file:", "", "```toml"]
    lines += [f"[{s}] {k} = {format_value(v)}" for (s, k), v in res.values.items()]
    lines += ["```", "", "## Nominal loop per w", "",
              "| w | Q_diag | poles [1/s] | delta(0), sine x_s(0), t_F = 2 s "
              "| largest t_F with delta(0) a normal float |",
              "|---|---|---|---|---|"]
    for w in sorted({s.candidate.w for s in res.eso}):
        q = (w**6, w**4, w**2)
        d0 = plan_checks(q, res.Ts)[0].delta0
        lim = res.tf_limit(w)
        flag = "" if lim >= res.t_F_max else " (< t_F_max)"
        lines.append(f"| {w:g} | {format_value(list(q))} | {fmt_poles(poles_nominal(w))} | "
                     f"[{', '.join(f'{v:.3g}' for v in d0)}] | {lim:g} s{flag} |")
    lines += ["", f"## Finalists (worst over the three plants; seeds {', '.join(map(str, res.seeds))})", "",
              "| # | design | " + " | ".join(f"worst error, seed {sd} [um]" for sd in res.seeds)
              + " | worst error [um] | worst TV [V] | admissible |", "|---|---|" + "---|" * (len(res.seeds) + 3)]
    for i in sorted(res.finalists, key=lambda i: (res.eso[i].final_error, i)):
        f = res.eso[i]
        mark = " **chosen**" if i == res.choice.index else (" alternative" if i == res.alternative else "")
        mark += " (current file)" if i == res.current else ""
        adm = f.final_score_of(True).admissible
        lines.append(f"| {i}{mark} | {f.candidate.label} | " + " | ".join(_um(f.seed_error(sd)) for sd in res.seeds)
                     + f" | {_um(f.final_error)} | {f.final_tv:.2f} | {'yes' if adm else 'no (float)'} |")
    lines += ["", f"## Candidates (ESO), screening seed {SEED}", ""]
    head = ("| # | w | q_w | k1 | k2 | nominal poles [1/s] | ESO poles [1/s] | "
            + " | ".join(f"error {p}" for p in pl) + " | worst error [um] | "
            + " | ".join(f"TV {p}" for p in pl) + " | worst TV [V] | admissible |")
    lines += [head, "|" + "---|" * (10 + 2 * len(pl))]
    for i, s in enumerate(res.eso):
        c = s.candidate
        cells = [_run_cell(s.runs.get(p)) for p in pl]
        mark = " **chosen**" if i == res.choice.index else (" alternative" if i == res.alternative else "")
        mark += " (current file)" if i == res.current else ""
        lines.append(f"| {i}{mark} | {c.w:g} | {_sci(c.q_w)} | {c.k1:g} | {c.k2:g} | {fmt_poles(poles_nominal(c.w))} | "
                     f"{_eso_poles(res, c.q_w)} | " + " | ".join(e for e, _ in cells)
                     + f" | {_um(s.error)} | " + " | ".join(t for _, t in cells)
                     + f" | {s.tv:.2f} | {_admissible(s)} |")
    cc = res.chosen.candidate
    lines += ["", f"## Levant differentiator at the chosen w = {cc.w:g}, k1 = {cc.k1:g}, k2 = {cc.k2:g} (side by side)",
              "", "| L [m/s^3] | " + " | ".join(f"error {p}" for p in pl) + " | worst error [um] | "
              + " | ".join(f"TV {p}" for p in pl) + " |", "|---|" + "---|" * (2 * len(pl) + 1)]
    for s in res.levant:
        cells = [_run_cell(s.runs.get(p)) for p in pl]
        lines.append(f"| {s.candidate.L:g} | " + " | ".join(e for e, _ in cells) + f" | {_um(s.error)} | "
                     + " | ".join(t for _, t in cells) + " |")
    alt = res.eso[res.alternative].candidate
    lines += ["", "## Noise level", "", f"Worst error over the three plants [um] at bench noise scale s "
              f"(position and pressure noise times s), seed {SEED}:", "",
              "| design | " + " | ".join(f"s = {s:g}" for s in res.scales) + " |",
              "|---|" + "---|" * len(res.scales)]
    rows = [(res.choice.index, f"chosen ({res.chosen.candidate.label})")]
    rows += [(res.alternative, f"alternative ({alt.label})")] if res.alternative != res.choice.index else []
    for idx, name in rows:
        lines.append(f"| {name} | " + " | ".join(_um(noise_error(res, idx, s)) for s in res.scales) + " |")
    from harness.simulate import PAPER_FORCE, SINE

    window = res.duration - T_F - 0.1
    lines += ["", "## Limits of this evaluation", "",
              f"- The error window (t_F + 0.1 s to {res.duration:g} s, {window:.1f} s) covers "
              f"{window / (2 * math.pi / PAPER_FORCE.omega):.0%} of the force's period "
              f"({2 * math.pi / PAPER_FORCE.omega:.1f} s) and {window / (2 * math.pi / SINE.omega):.0%} of the "
              "reference's: longer runs meet larger peaks (`--duration`), so the errors here rank designs rather "
              "than bound them.",
              f"- One scenario: sine reference, t_F = {T_F:g} s, the paper's force. The constant reference, other t_F, "
              "F_ext = 0 and a measurement delay are not part of the choice; `python -m harness.experiments "
              "--acceptance --params FILE` checks the issue's targets for a written file.",
              "- The ISO valve and M x 1.2 are single spread points, not a campaign (`python -m harness.campaign`).",
              "", "![trade-off](figures/tune_tradeoff.png)", ""]
    return "\n".join(lines)


def plot(res: Result, path: Path) -> None:
    """Accuracy vs TV(u), one marker per candidate; error vs noise scale for the chosen design and one alternative."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    from matplotlib.lines import Line2D

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14, 7.2), gridspec_kw={"width_ratios": [1.6, 1]})
    ws = sorted({s.candidate.w for s in res.eso})
    pairs = sorted({(s.candidate.k1, s.candidate.k2) for s in res.eso})
    qws = sorted({s.candidate.q_w for s in res.eso})
    palette = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#bcbd22")  # no red
    colour = {w: palette[i % len(palette)] for i, w in enumerate(ws)}
    shapes = dict(zip(pairs, "osD^vP", strict=False))
    sizes = {q: 30 + 45 * i for i, q in enumerate(qws)}
    for s in res.eso:
        c = s.candidate
        if not (math.isfinite(s.error) and math.isfinite(s.tv)):
            continue
        ax.scatter(s.tv, s.error * 1e6, s=sizes[c.q_w], marker=shapes[(c.k1, c.k2)], color=colour[c.w],
                   edgecolors="k" if s.score.admissible else "red", linewidths=0.4 if s.score.admissible else 1.5,
                   zorder=3)
    for s in res.levant:
        if not (math.isfinite(s.error) and math.isfinite(s.tv)):
            continue
        ax.scatter(s.tv, s.error * 1e6, marker="x", color="k", s=60, zorder=3)
        ax.annotate(f"Levant L={s.candidate.L:g}", (s.tv, s.error * 1e6), textcoords="offset points",
                    xytext=(6, 4), fontsize=8)
    ch = res.chosen
    ax.scatter(ch.tv, ch.error * 1e6, s=400, facecolors="none", edgecolors="red", linewidths=2, zorder=4)
    ax.annotate("chosen", (ch.tv, ch.error * 1e6), textcoords="offset points", xytext=(12, -14), color="red")
    ax.axvline(res.choice.tv_budget, color="red", ls="--", lw=1)
    ax.text(res.choice.tv_budget, 0.02, " TV budget (finalists)", color="red", fontsize=8, rotation=90, va="bottom",
            transform=ax.get_xaxis_transform())
    if res.screen is not None:
        ax.axhline(ERR_FACTOR * res.screen.best_error * 1e6, color="grey", ls=":", lw=1)
    gone = [s.candidate.label for s in res.eso + res.levant if not math.isfinite(s.tv)]
    if gone:
        ax.text(0.99, 0.99, "left the stroke (not shown):\n" + "\n".join(gone), transform=ax.transAxes,
                ha="right", va="top", fontsize=7, bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "grey"})
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax.xaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}" if v in (5, 20, 30, 40) else ""))
    ax.set_xlabel("worst total variation of u over the plants [V]")
    ax.set_ylabel("worst max abs(sigma) after t_F + 0.1 s [um]")
    ax.set_title(f"Candidates, screening seed {SEED} (noise scale 1; worst of matched, ISO valve, M x 1.2)")
    ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], ls="", marker="o", color=colour[w], label=f"w = {w:g}") for w in ws]
    handles += [Line2D([], [], ls="", marker=shapes[p], color="grey", label=f"k1, k2 = {p[0]:g}, {p[1]:g}")
                for p in pairs]
    handles += [Line2D([], [], ls="", marker="o", color="grey", markersize=math.sqrt(sizes[q]),
                       label=f"q_w = {_sci(q)}") for q in qws]
    handles += [Line2D([], [], ls="", marker="o", mfc="none", mec="red", label="not admissible (e.g. float)"),
                Line2D([], [], ls=":", color="grey", label=f"{ERR_FACTOR:g} x best error (finalists below)")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.1), ncol=5, frameon=False)

    designs = [(res.choice.index, "chosen", "r-o")]
    designs += [(res.alternative, "alternative", "b--s")] if res.alternative != res.choice.index else []
    for idx, name, style in designs:
        errs = [noise_error(res, idx, s) for s in res.scales]
        errs_plot = [e * 1e6 if math.isfinite(e) else np.nan for e in errs]
        bx.plot(res.scales, errs_plot, style, label=f"{name}: {res.eso[idx].candidate.label}")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    bx.yaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    bx.set_xticks(res.scales, [f"{s:g}" for s in res.scales])
    bx.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    bx.set_xlabel("bench noise scale (position and pressure noise x s)")
    bx.set_ylabel("worst max abs(sigma) after t_F + 0.1 s [um]")
    bx.set_title("Error against noise level")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report_text(res: Result) -> str:
    c = res.chosen.candidate
    alt = res.eso[res.alternative]
    lines = [
        f"rho = {RHO_MARGIN:g} x max|F_ext''|/M = {RHO_MARGIN:g} x {res.rho_raw:.4g} -> {res.rho:g} m/s^4",
        f"screening (seed {SEED}): e* = {res.screen.best_error * 1e6:.2f} um -> {len(res.finalists)} finalist(s) "
        f"re-run with seeds {', '.join(map(str, res.seeds))}",
        f"choice rule on the finalists: e* = {res.choice.best_error * 1e6:.2f} um, TV_ref = "
        f"{res.choice.tv_reference:.2f} V, budget {TV_FACTOR:g} x TV_ref = {res.choice.tv_budget:.2f} V",
        f"chosen: {c.label} (of {len(res.eso)} ESO candidates): worst error {res.chosen.final_error * 1e6:.2f} um, "
        f"worst TV(u) {res.chosen.final_tv:.2f} V",
        f"  nominal poles {fmt_poles(poles_nominal(c.w))} 1/s; ESO poles {_eso_poles(res, c.q_w)} 1/s",
        f"alternative: {alt.candidate.label}: worst error {alt.final_error * 1e6:.2f} um, "
        f"worst TV(u) {alt.final_tv:.2f} V",
        *([f"current file: {res.eso[res.current].candidate.label}: worst error "
           f"{res.eso[res.current].final_error * 1e6:.2f} um, worst TV(u) {res.eso[res.current].final_tv:.2f} V"]
          if res.current is not None else []),
        f"eq. (13): {res.gains.message()}",
        *[f"note: {n}" for n in notes(res)],
    ]
    for pc in res.checks:
        lines.append(f"delta(0) for x_s(0) = {list(pc.x0)} ({pc.name}), t_F = {T_F:g} s, sampled: "
                     f"[{', '.join(f'{v:.6g}' for v in pc.delta0)}]; |x_s(t_F)| = {np.linalg.norm(pc.xs_tF):.1e}")
    lines.append("Levant side by side: " + "; ".join(
        f"L={s.candidate.L:g}: {_um(s.error)}" + (" um" if math.isfinite(s.error) else "") for s in res.levant))
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# The tuning run


def tune(params_path: Path, quick: bool = False, workers: int = WORKERS, duration: float | None = None) -> Result:
    """Evaluate the grid, choose, check eq. (13) and the predefined time; nothing is written."""
    if duration is not None and not (math.isfinite(duration) and duration > T_F + 0.2):
        raise ValueError(f"duration = {duration!r} s: allowed range is > t_F + 0.2 = {T_F + 0.2:g} s "
                         "(the error is measured after t_F + 0.1 s)")
    t0 = time.perf_counter()
    params = params_mod.load(params_path)
    base = tomllib.loads(params_path.read_text())
    rho_raw, rho = design_rho(params)
    duration = duration if duration is not None else (QUICK_DURATION if quick else DURATION)
    cp = params.controller
    cands = grid(rho, quick, (cp.k1, cp.k2))
    w_cur = math.sqrt(cp.Q_diag[2])
    current = next((i for i, c in enumerate(cands) if c.Q_diag == tuple(cp.Q_diag) and (c.k1, c.k2) == (cp.k1, cp.k2)
                    and c.q_w == params.estimator.q_w and c.w == w_cur), None)
    Ts, t_F_max = params.controller.Ts, params.controller.t_F_max
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(base,)) as pool:
        tasks = [Task(c, p, 1.0, duration) for c in cands for p in PLANTS]
        results = run_all(tasks, pool, "ESO grid")
        eso = [Summary(c, float_ok=float_tf_limit(c.w, Ts, max(10.0, t_F_max)) >= t_F_max) for c in cands]
        for t, r in zip(tasks, results, strict=True):
            eso[cands.index(t.candidate)].runs[t.plant] = r
        # Stage 1 (screening, one seed) -> finalists within ERR_FACTOR of the best, with and without
        # the float criterion; stage 2 re-runs them with more seeds and applies the rule to them.
        screen = choose([s.score for s in eso])
        finalists = {i for i, s in enumerate(eso) if s.score.admissible and s.error <= ERR_FACTOR * screen.best_error}
        try:
            screen_u = choose([s.score_of(False) for s in eso])
            finalists |= {i for i, s in enumerate(eso)
                          if s.score_of(False).admissible and s.error <= ERR_FACTOR * screen_u.best_error}
        except ValueError:
            pass
        fin = sorted(finalists | ({current} if current is not None else set()))
        seeds = QUICK_SEEDS if quick else FINAL_SEEDS
        tasks_f = [Task(eso[i].candidate, p, 1.0, duration, sd) for i in fin for sd in seeds if sd != SEED
                   for p in PLANTS]
        for t, r in zip(tasks_f, run_all(tasks_f, pool, "finalists"), strict=True):
            eso[cands.index(t.candidate)].more[(t.plant, t.seed)] = r

        def final_choice(float_check: bool) -> Choice:
            local = choose([eso[i].final_score_of(float_check) for i in fin])
            return replace(local, index=fin[local.index])

        choice = final_choice(True)
        try:
            unconstrained: Choice | None = final_choice(False)
        except ValueError:
            unconstrained = None
        chosen = eso[choice.index].candidate
        # Alternative: the most accurate admissible finalist if the TV budget excluded it, else the runner-up.
        adm = sorted((i for i in fin if eso[i].final_score_of(True).admissible), key=lambda i: (eso[i].final_error, i))
        others = [i for i in adm if i != choice.index] or sorted(
            (i for i, s in enumerate(eso) if s.score.admissible and i != choice.index), key=lambda i: (eso[i].error, i))
        alternative = others[0] if others else choice.index
        lev = levant_grid(chosen, quick)
        scales = QUICK_NOISE_SCALES if quick else NOISE_SCALES
        extra = [s for s in scales if s != 1.0]
        noise_idx = sorted({choice.index, alternative})
        tasks2 = [Task(c, p, 1.0, duration) for c in lev for p in PLANTS]
        tasks2 += [Task(eso[i].candidate, p, s, duration) for i in noise_idx for s in extra for p in PLANTS]
        results2 = run_all(tasks2, pool, "Levant + noise")
    levant = [Summary(c) for c in lev]
    noise: dict[int, dict[float, dict[str, RunResult]]] = {i: {s: {} for s in extra} for i in noise_idx}
    for t, r in zip(tasks2, results2, strict=True):
        if t.candidate.kind == "levant":
            levant[lev.index(t.candidate)].runs[t.plant] = r
        else:
            for i in noise_idx:
                if eso[i].candidate == t.candidate:
                    noise[i][t.scale][t.plant] = r
    gains = observer.check_gains(chosen.k1, chosen.k2, rho)
    if not gains.ok:
        raise ValueError(f"chosen design fails eq. (13): {gains.message()}")
    values: dict[tuple[str, str], Any] = {
        ("controller", "Q_diag"): list(chosen.Q_diag), ("controller", "k1"): chosen.k1,
        ("controller", "k2"): chosen.k2, ("controller", "rho"): rho, ("estimator", "q_w"): chosen.q_w}
    return Result(params_path=params_path, rho_raw=rho_raw, rho=rho, eso=eso, levant=levant, choice=choice,
                  alternative=alternative, noise=noise, checks=plan_checks(chosen.Q_diag, Ts), gains=gains,
                  duration=duration, runtime=time.perf_counter() - t0, Ts=Ts, est_base=params.estimator,
                  t_F_max=t_F_max, values=values, unconstrained=unconstrained, scales=tuple(scales),
                  current=current, screen=screen, finalists=fin, seeds=tuple(seeds))


def _validator(source: str) -> Callable[[str], None]:
    def check(text: str) -> None:
        params_mod.from_dict(tomllib.loads(text), source=source)

    return check


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.tune", description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=params_mod.DEFAULT_PATH, help="parameter file (TOML)")
    ap.add_argument("--write", action="store_true", help="write the chosen values into the parameter file")
    ap.add_argument("--quick", action="store_true", help=f"3 candidates, {QUICK_DURATION:g} s runs (for the test)")
    ap.add_argument("--out", type=Path, default=Path("docs"), help="directory for tune.md and figures/")
    ap.add_argument("--duration", type=float, default=None,
                    help=f"seconds per run (default {DURATION:g}, {QUICK_DURATION:g} with --quick)")
    args = ap.parse_args(argv)
    try:
        res = tune(args.params, quick=args.quick, duration=args.duration)
        args.out.mkdir(parents=True, exist_ok=True)
        fig = args.out / "figures" / "tune_tradeoff.png"
        plot(res, fig)
        md = args.out / "tune.md"
        md.write_text(markdown(res))
        print(report_text(res))
        print(f"wrote {md} and {fig}; tuning took {res.runtime:.0f} s")
        lines = "\n".join(f"  [{s}] {k} = {format_value(v)}" for (s, k), v in res.values.items())
        if args.write:
            write_values(args.params, res.values, validate=_validator(str(args.params)))
            print(f"wrote into {args.params}:\n{lines}")
        else:
            print(f"would write into {args.params} (run with --write):\n{lines}")
    except ValueError as exc:
        sys.stderr.write(f"python -m harness.tune: error: {exc}\n")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
