"""The identification acceptance table: ``python -m harness.identify acceptance [--out DIR] [--workers N]``.

What the identified friction block buys in closed loop, on the simulated bench (``harness.simulate``,
CVODES truth; bench sensors ``Sensors.bench``: y at 1 um resolution with 0.5 um rms noise, 500 Pa rms on
each pressure), with the proposed controller of the parameter file, F_ext = 500 sin(0.5 t) N and 10 s runs of
the paper's sine (0.04 sin t m) and constant (0.04 m) references at t_F = 1, 2, 3 s. The figure of a run is
max abs(sigma) after t_F + 0.1 s (``harness.metrics``), the figure of a row the worst of its runs.

1. Static truth (b_v of the file, F_c = 50 N, F_s = 70 N, v_s = 10 mm/s, v_w = 2 mm/s:
   :data:`harness.identify.simlog.TRUTH`): the `reference` excitation's log is simulated on it (sensor noise
   x1), identified (:func:`harness.identify.fit.identify`), and the controller retuned with the identified
   block as ``--write`` would write it (:mod:`.paramfile`: four digits, and the pressure offsets) through
   its run-time parameters (``SymbolicController(..., tunables=...)``). Target: <= 0.1 mm. For comparison
   the same runs with the controller unaware (the file's friction, F_c = F_s = 0) and with the exact truth.
2. The same with the block identified from a log at twice the sensor noise: within 2x of row 1's figure.
3. Dynamic truth: LuGre (``harness.simulate.LuGre``) with row 1's static level, sigma0 = 1e5 N/m and
   sigma1 = 2 x 0.5 sqrt(sigma0 M) (damping ratio 0.5); log, identification (a static block) and runs all on
   the LuGre truth. Target: <= 0.3 mm. Comparisons: unaware, and the truth's static level as the block.
4. Identification accuracy: each identified parameter against the truth, relative error; target within 5 %
   on the static truth (noise x1).

The log's sensor noise has seed :data:`LOG_SEED`; the closed-loop runs seeds 1 .. ``seeds``. The maximum
of abs(sigma) is set by one event (a slip in the Stribeck region shortly after a velocity reversal), so it
moves with the noise realisation: ``--seeds`` takes the worst over several. Logs and runs are spread over
``workers`` processes; the identified rows start as soon as their log is identified.

Measured (design/actuator.toml, seed 1; 3 logs and 42 runs, 259 s on two cores shared with other jobs):
row 1 worst 65.8 um (sine t_F = 1 s; 59.8 and 55.8 um at t_F = 2, 3 s, constant 13-54 um): PASS; unaware
749 um (11x), exact truth 71.5 um. Row 2: 74.4 um, PASS. Row 3: 393 um, FAIL; unaware 559 um, the truth's
static level 257 um. Item 4: every parameter within 1.3 % on the static truth, PASS.

Row 3 is structural: the sine's error peaks after each reversal, while the LuGre bristles (about g / sigma0 =
0.5-0.7 mm) turn over; a static map cannot represent that presliding, and the LuGre log's abs(v) < 10 mm/s samples
are presliding, not on the static level (hence its b_v -20 %, no Stribeck term and v_w 9 mm/s). The maximum of a
row is set by one event (a slip shortly after a velocity reversal), so it moves with the noise realisation:
``--seeds`` takes the worst over several.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from design.params import Params
from design.plant import FRICTION_NAMES
from harness.identify import paramfile
from harness.identify.excitation import design
from harness.identify.fit import FrictionFit, identify
from harness.identify.simlog import TRUTH, bristle_damping, simulate_log

if TYPE_CHECKING:
    from harness.simulate import LuGre

REPORT = "identify_acceptance.md"  # its name in docs/, beside the paper targets' acceptance.md

DURATION = 10.0  # s     length of each closed-loop run
T_FS = (1.0, 2.0, 3.0)  # s     predefined convergence times
REFERENCE_NAMES = ("sine", "constant")  # the paper's references (harness.simulate.SINE, CONSTANT)
FORCE_AMP, FORCE_OMEGA = 500.0, 0.5  # N, rad/s   F_ext = 500 sin(0.5 t)
LOG_SEED = 1  # sensor-noise seed of the identification logs (tests/test_identify.py's)
NOISE_HIGH = 2.0  # row 2: sensor noise factor of its log
SIGMA0 = 1.0e5  # N/m   LuGre bristle stiffness of row 3
BOUND_STATIC = 0.1e-3  # m     row 1
NOISE_GROWTH = 2.0  # row 2: at most this factor on row 1's figure
BOUND_LUGRE = 0.3e-3  # m     row 3
BOUND_PARAMETER = 0.05  # relative error of each identified parameter on the static truth
SETTLE = 0.1  # s     the figure is taken after t_F + SETTLE (harness.metrics.SETTLE)
ITEMS = ("static", "noise", "lugre")  # what :func:`measure` can run; "noise" compares with "static"
UNITS = {"b_v": "N/(m/s)", "F_c": "N", "F_s": "N", "v_s": "m/s", "v_w": "m/s"}


@dataclass(frozen=True)
class LogCase:
    """One identification log: the truth it is simulated on and its sensor-noise factor.

    Attributes
    ----------
    truth : str
        ``"static"`` (the friction map) or ``"lugre"`` (the dynamic model with the same static level).
    noise_scale : float
        Factor on the bench sensors' noise std [1].
    """

    truth: str
    noise_scale: float

    @property
    def label(self) -> str:
        """``static truth, noise x1``-style name."""
        return f"{'LuGre' if self.truth == 'lugre' else 'static'} truth, noise x{self.noise_scale:g}"


LOGS = {"static": LogCase("static", 1.0), "noise": LogCase("static", NOISE_HIGH), "lugre": LogCase("lugre", 1.0)}


@dataclass(frozen=True)
class Row:
    """One row of the closed-loop table: a truth plant and the friction block the controller's model carries.

    Attributes
    ----------
    key : str
        Identifier (``"static/identified"``).
    item : str
        The item of :data:`ITEMS` it belongs to.
    truth : str
        ``"static"`` or ``"lugre"``.
    model : str
        ``"identified"`` (from the log :attr:`log`), ``"file"`` (unaware: the parameter file's friction) or
        ``"truth"`` (the truth's static block).
    log : str or None
        Key of :data:`LOGS` the block is identified from (``model == "identified"``).
    title : str
        What the row is, for the table.
    """

    key: str
    item: str
    truth: str
    model: str
    log: str | None
    title: str


ROWS = (
    Row("static/identified", "static", "static", "identified", "static", "identified from its log (noise x1)"),
    Row("static/file", "static", "static", "file", None, "unaware: the file's friction"),
    Row("static/truth", "static", "static", "truth", None, "the exact truth friction"),
    Row("noise/identified", "noise", "static", "identified", "noise",
        f"identified from a log at noise x{NOISE_HIGH:g}"),
    Row("lugre/identified", "lugre", "lugre", "identified", "lugre", "identified from its log (a static block)"),
    Row("lugre/file", "lugre", "lugre", "file", None, "unaware: the file's friction"),
    Row("lugre/truth", "lugre", "lugre", "truth", None, "the truth's static level (v_w 2 mm/s)"),
)


@dataclass(frozen=True)
class LoopCase:
    """One closed-loop run of a row.

    Attributes
    ----------
    row : str
        :attr:`Row.key`.
    reference : str
        ``"sine"`` or ``"constant"``.
    t_F : float
        Predefined convergence time [s].
    seed : int
        Sensor-noise seed.
    """

    row: str
    reference: str
    t_F: float
    seed: int

    @property
    def label(self) -> str:
        """``static/identified, sine, t_F = 1 s, seed 1``-style name."""
        return f"{self.row}, {self.reference}, t_F = {self.t_F:g} s, seed {self.seed}"


@dataclass
class Results:
    """What :func:`measure` measured.

    Attributes
    ----------
    fits : dict of str to FrictionFit
        Identification of each log (:data:`LOGS` key).
    errors : dict of LoopCase to float
        max abs(sigma) after t_F + 0.1 s of each run [m] (NaN for a run that failed).
    failures : dict of LoopCase to str
        Why a run failed.
    rows : tuple of Row
        The rows run.
    duration : float
        Length of each run [s].
    t_fs : tuple of float
        t_F values [s].
    references : tuple of str
        References run.
    seeds : tuple of int
        Sensor-noise seeds of the runs.
    wall_time : float
        Elapsed time of the whole measurement [s].
    workers : int
        Processes used.
    """

    fits: dict[str, FrictionFit] = field(default_factory=dict)
    errors: dict[LoopCase, float] = field(default_factory=dict)
    failures: dict[LoopCase, str] = field(default_factory=dict)
    rows: tuple[Row, ...] = ()
    duration: float = DURATION
    t_fs: tuple[float, ...] = T_FS
    references: tuple[str, ...] = REFERENCE_NAMES
    seeds: tuple[int, ...] = (1,)
    wall_time: float = 0.0
    workers: int = 1

    def worst(self, row: str) -> float:
        """The row's figure: the largest error of its runs [m] (NaN when a run failed).

        Parameters
        ----------
        row : str
            :attr:`Row.key`.

        Returns
        -------
        float
            max abs(sigma) after t_F + 0.1 s over the row's runs [m].
        """
        values = [e for c, e in self.errors.items() if c.row == row]
        return math.nan if not values or any(math.isnan(e) for e in values) else max(values)

    def cell(self, row: str, reference: str, t_F: float) -> float:
        """The worst over the seeds of one reference and t_F [m].

        Parameters
        ----------
        row : str
            :attr:`Row.key`.
        reference : str
            ``"sine"`` or ``"constant"``.
        t_F : float
            Predefined convergence time [s].

        Returns
        -------
        float
            max abs(sigma) after t_F + 0.1 s [m] (NaN when a run failed).
        """
        values = [e for c, e in self.errors.items() if (c.row, c.reference, c.t_F) == (row, reference, t_F)]
        return math.nan if not values or any(math.isnan(e) for e in values) else max(values)


# --- the truths and the controller's blocks -------------------------------------------------------------------


def truth_friction(params: Params) -> dict[str, float]:
    """The static truth's friction block: the file's b_v and :data:`harness.identify.simlog.TRUTH`.

    Parameters
    ----------
    params : Params
        The parameter file (its ``plant.b_v`` [N/(m/s)]).

    Returns
    -------
    dict of str to float
        b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s].
    """
    return {"b_v": float(params.plant.b_v), **TRUTH}


def lugre_truth(params: Params) -> LuGre:
    """Row 3's LuGre truth: sigma0 = :data:`SIGMA0`, sigma1 at damping ratio 0.5 with the file's mass.

    Parameters
    ----------
    params : Params
        The parameter file (its ``plant.M`` [kg]).

    Returns
    -------
    harness.simulate.LuGre
        sigma0 [N/m], sigma1 [N s/m].
    """
    from harness.simulate import LuGre  # here: the CVODES harness loads only where a run needs it

    return LuGre(sigma0=SIGMA0, sigma1=bristle_damping(SIGMA0, params.plant.M))


def retuning(fit: FrictionFit) -> dict[str, float]:
    """The run-time parameters a bench would set from an identification: what ``friction --write`` writes.

    Parameters
    ----------
    fit : FrictionFit
        The identification.

    Returns
    -------
    dict of str to float
        The friction block to four digits (v_s only when identified: the file's stays otherwise) in
        [plant] units, and ``p_N_offset``, ``p_P_offset`` [Pa].
    """
    return {**paramfile.rounded(fit), **paramfile.offsets(fit)}


# --- the jobs (module level: the worker processes unpickle them by name) ----------------------------------------


def identify_log(params: Params, case: LogCase) -> FrictionFit:
    """Simulate the `reference` excitation's log on a truth and identify the friction block from it.

    Parameters
    ----------
    params : Params
        The parameter file (controller of the log run, plant, sensors).
    case : LogCase
        The truth and the sensor-noise factor.

    Returns
    -------
    FrictionFit
        The identification.
    """
    lugre = lugre_truth(params) if case.truth == "lugre" else None
    friction = truth_friction(params)
    if lugre is not None:
        del friction["v_w"]  # why: LuGre has no smooth-sign width
    log = simulate_log(params, friction, noise_scale=case.noise_scale, seed=LOG_SEED, lugre=lugre)
    return identify(log, params)


def closed_loop_error(params: Params, truth: str, tunables: dict[str, float] | None, reference: str, t_F: float,
                      *, duration: float = DURATION, seed: int = 1) -> float:
    """One closed-loop run on the simulated bench: max abs(sigma) after t_F + 0.1 s.

    Parameters
    ----------
    params : Params
        The parameter file (the proposed controller, sensors).
    truth : str
        ``"static"`` (:func:`truth_friction`) or ``"lugre"`` (:func:`lugre_truth` with that static level).
    tunables : dict of str to float, optional
        Run-time parameters of the controller (its model's friction [plant units], offsets [Pa]); None: the
        file's.
    reference : str
        ``"sine"`` (0.04 sin t m) or ``"constant"`` (0.04 m).
    t_F : float
        Predefined convergence time [s].
    duration : float
        Length of the run [s].
    seed : int
        Sensor-noise seed.

    Returns
    -------
    float
        max abs(y - y_ref) after t_F + 0.1 s [m].
    """
    from harness.simulate import CONSTANT, SINE, Force, Sensors, metrics, simulate
    from harness.symbolic import SymbolicController

    ref = {"sine": SINE, "constant": CONSTANT}[reference]
    lugre = lugre_truth(params) if truth == "lugre" else None
    run = simulate(params, SymbolicController("proposed", params=params, tunables=tunables), t_F=t_F,
                   duration=duration, reference=ref, force=Force(FORCE_AMP, FORCE_OMEGA),
                   sensors=Sensors.bench(params, seed=seed), spread=truth_friction(params), friction=lugre,
                   label=f"{truth}/{reference}/tF={t_F:g}")
    return float(metrics(run, params.controller.Ts)["max_sigma_after_tF_0.1"])


def _log_job(params: Params, case: LogCase) -> tuple[FrictionFit, float]:
    t0 = time.perf_counter()
    return identify_log(params, case), time.perf_counter() - t0


def _loop_job(params: Params, case: LoopCase, truth: str, tunables: dict[str, float] | None,
              duration: float) -> tuple[float, str, float]:
    t0 = time.perf_counter()
    try:
        e, why = closed_loop_error(params, truth, tunables, case.reference, case.t_F, duration=duration,
                                   seed=case.seed), ""
    except RuntimeError as exc:  # a run that leaves the physical domain is a result (FAIL), not a crash
        e, why = math.nan, str(exc)
    return e, why, time.perf_counter() - t0


# --- the measurement ---------------------------------------------------------------------------------------------


def _check(items: Sequence[str], duration: float, t_fs: Sequence[float], references: Sequence[str],
           seeds: int, workers: int) -> None:
    """Raise ValueError naming the first bad argument of :func:`measure`."""
    bad = [i for i in items if i not in ITEMS]
    if bad or not items:
        raise ValueError(f"items = {list(items)!r}: allowed values are {list(ITEMS)} (at least one)")
    if "noise" in items and "static" not in items:
        raise ValueError(f"items = {list(items)!r}: 'noise' is judged against 'static'; add 'static'")
    bad_ref = [r for r in references if r not in REFERENCE_NAMES]
    if bad_ref or not references:
        raise ValueError(f"references = {list(references)!r}: allowed values are {list(REFERENCE_NAMES)}")
    if not t_fs or not all(math.isfinite(t) and t > 0 for t in t_fs):
        raise ValueError(f"t_fs = {list(t_fs)!r} s: each must be in (0, inf) s")
    if not (math.isfinite(duration) and duration > max(t_fs) + SETTLE):
        raise ValueError(f"duration = {duration!r} s: allowed range is (max t_F + {SETTLE:g} s, inf) = "
                         f"({max(t_fs) + SETTLE:g}, inf) s")
    if not (isinstance(seeds, int) and seeds >= 1):
        raise ValueError(f"seeds = {seeds!r}: allowed range is integers >= 1")
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers = {workers!r}: allowed range is integers >= 1")


def measure(params: Params, *, items: Sequence[str] = ITEMS, duration: float = DURATION,
            t_fs: Sequence[float] = T_FS, references: Sequence[str] = REFERENCE_NAMES, seeds: int = 1,
            workers: int = 2, report: Callable[[str], None] = print) -> Results:
    """Simulate and identify the logs, then run every row's closed loops, ``workers`` processes at a time.

    Parameters
    ----------
    params : Params
        The parameter file (controller, plant, sensors).
    items : sequence of str
        Which of :data:`ITEMS` to run ("noise" needs "static").
    duration : float
        Length of each closed-loop run [s], > max(t_fs) + 0.1 s.
    t_fs : sequence of float
        Predefined convergence times [s].
    references : sequence of str
        ``"sine"``, ``"constant"``.
    seeds : int
        Sensor-noise seeds 1 .. seeds of the runs (the row's figure is the worst).
    workers : int
        Worker processes, >= 1.
    report : callable
        Takes one progress line per finished log or run.

    Returns
    -------
    Results
        The identifications and the error of every run.

    Raises
    ------
    ValueError
        For an argument outside its range (named in the message).
    """
    _check(items, duration, t_fs, references, seeds, workers)
    t_start = time.perf_counter()
    rows = tuple(r for r in ROWS if r.item in items)
    res = Results(rows=rows, duration=duration, t_fs=tuple(t_fs), references=tuple(references),
                  seeds=tuple(range(1, seeds + 1)), workers=workers)
    logs = list(dict.fromkeys(r.log for r in rows if r.log is not None))
    cases = {r.key: [LoopCase(r.key, ref, tf, s) for ref in references for tf in t_fs for s in res.seeds] for r in rows}
    total = len(logs) + sum(len(c) for c in cases.values())
    truth = truth_friction(params)
    done = 0
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        pending: dict[Future, tuple[str, object]] = {}

        def submit_rows(model_rows: list[Row], tunables: dict[str, float] | None) -> None:
            for r in model_rows:
                for c in cases[r.key]:
                    pending[pool.submit(_loop_job, params, c, r.truth, tunables, duration)] = ("run", c)

        # the logs first: the identified rows wait for them; the comparison rows fill the workers meanwhile
        for key in logs:
            pending[pool.submit(_log_job, params, LOGS[key])] = ("log", key)
        submit_rows([r for r in rows if r.model == "file"], None)
        submit_rows([r for r in rows if r.model == "truth"], truth)
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                kind, what = pending.pop(fut)
                done += 1
                if kind == "log":
                    key = str(what)
                    fit, seconds = fut.result()
                    res.fits[key] = fit
                    report(f"[{done}/{total}] log {LOGS[key].label}: identified " + ", ".join(
                        f"{n} = {fit.values[n]:.4g}" for n in FRICTION_NAMES) + f" ({seconds:.0f} s)")
                    submit_rows([r for r in rows if r.log == key], retuning(fit))
                else:
                    assert isinstance(what, LoopCase)
                    e, why, seconds = fut.result()
                    res.errors[what] = e
                    if why:
                        res.failures[what] = why
                    figure = f"failed ({why})" if why else f"{1e6 * e:.1f} um"
                    report(f"[{done}/{total}] {what.label}: max |sigma| after t_F + {SETTLE:g} s = {figure} "
                           f"({seconds:.0f} s)")
    finally:  # why cancel: after an error or ^C, the queued runs would otherwise all run before it surfaces
        pool.shutdown(wait=True, cancel_futures=True)
    res.wall_time = time.perf_counter() - t_start
    return res


# --- the table ---------------------------------------------------------------------------------------------------


def _um(x: float) -> str:
    return "failed" if math.isnan(x) else f"{1e6 * x:.1f}"


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "**FAIL**"


def row_target(res: Results, row: Row) -> tuple[str, bool | None]:
    """A row's target as text and whether its figure meets it (None: a comparison row, no target).

    Parameters
    ----------
    res : Results
        The measurement.
    row : Row
        The row.

    Returns
    -------
    text : str
        The bound, in um.
    ok : bool or None
        Whether the row's figure is within it.
    """
    worst = res.worst(row.key)
    if row.key == "static/identified":
        return f"<= {1e6 * BOUND_STATIC:g}", bool(worst <= BOUND_STATIC)
    if row.key == "noise/identified":
        ref = res.worst("static/identified")
        return (f"<= {NOISE_GROWTH:g} x row 1 = {_um(NOISE_GROWTH * ref)}",
                bool(worst <= NOISE_GROWTH * ref))
    if row.key == "lugre/identified":
        return f"<= {1e6 * BOUND_LUGRE:g}", bool(worst <= BOUND_LUGRE)
    return "(comparison)", None


def _parameter_rows(params: Params, res: Results) -> list[str]:
    """Item 4's table: each identified parameter, its relative error to the truth and the verdict."""
    truth = truth_friction(params)
    lines = ["| log | " + " | ".join(f"{n} [{UNITS[n]}] (error)" for n in FRICTION_NAMES)
             + " | o_P - o_N [Pa] (truth 0) | Stribeck LR | target | verdict |",
             "|---|" + "---|" * len(FRICTION_NAMES) + "---|---|---|---|"]
    for key in (k for k in LOGS if k in res.fits):  # the items' order, not the order they finished in
        fit = res.fits[key]
        lugre = LOGS[key].truth == "lugre"
        cells, errors = [], {}
        for n in FRICTION_NAMES:
            value = fit.values[n]
            identified = fit.stribeck or n != "v_s"
            if lugre and n == "v_w":  # LuGre has no smooth-sign width
                cells.append(f"{value:.4g} (no truth)")
                continue
            if not identified:
                cells.append(f"{value:.4g} (not identified: the file's)")
                continue
            errors[n] = value / truth[n] - 1.0
            cells.append(f"{value:.4g} ({100 * errors[n]:+.1f} %)")
        if key == "static":
            bad = [n for n in FRICTION_NAMES if n not in errors or not abs(errors[n]) <= BOUND_PARAMETER]
            target = f"each abs(error) <= {100 * BOUND_PARAMETER:g} %"
            verdict = _verdict(not bad) + (f" ({', '.join(bad)})" if bad else "")
        else:
            target, verdict = "(for reference)", "-"
        lines.append(f"| {LOGS[key].label} | " + " | ".join(cells) + f" | {fit.dp_offset:.3g} | {fit.lr:.3g} | "
                     f"{target} | {verdict} |")
    return lines


def render(params: Params, res: Results) -> str:
    """The acceptance table as Markdown.

    Parameters
    ----------
    params : Params
        The parameter file the runs used (sensors, estimator, for the header).
    res : Results
        The measurement.

    Returns
    -------
    str
        Markdown text (closed-loop table, parameter table, notes), ending in a newline.
    """
    sp, lg = params.sensors, lugre_truth(params)
    truth = truth_friction(params)
    cols = [(ref, tf) for ref in res.references for tf in res.t_fs]
    seeds = (f"seed {res.seeds[0]}" if len(res.seeds) == 1 else
             f"seeds {res.seeds[0]}..{res.seeds[-1]} (each cell the worst)")
    lines = [
        "# Friction identification: acceptance\n",
        f"Proposed controller of the parameter file (estimator `{params.estimator.kind}`, decomposition "
        f"`{params.controller.decomposition}`), CVODES truth (harness.simulate), bench sensors (y at "
        f"{1e6 * sp.y_quant:g} um resolution with {1e6 * sp.y_noise:g} um rms noise, {sp.p_noise:g} Pa rms on each "
        f"pressure), F_ext = {FORCE_AMP:g} sin({FORCE_OMEGA:g} t) N, {res.duration:g} s runs, sensor-noise {seeds}. "
        f"Figure of a run: max abs(sigma) after t_F + {SETTLE:g} s [um]; of a row, the worst of its runs.\n",
        "Static truth: " + ", ".join(f"{n} = {truth[n]:g} {UNITS[n]}" for n in FRICTION_NAMES)
        + f". LuGre truth: that level (b_v, F_c, F_s, v_s), sigma0 = {lg.sigma0:g} N/m, sigma1 = {lg.sigma1:.4g} "
        f"N s/m (damping ratio 0.5 at M = {params.plant.M:g} kg). Identification logs: the `reference` excitation "
        f"({design(params).duration:.2f} s, F_ext = 0), seed {LOG_SEED}; the controller is retuned with the block as "
        "`friction --write` writes it (4 digits, and the pressure offsets) through its run-time parameters.\n",
        "## Closed loop\n",
        "| # | truth | controller's friction | " + " | ".join(f"{ref} t_F = {tf:g} s [um]" for ref, tf in cols)
        + " | worst [um] | target [um] | verdict |",
        "|---|---|---|" + "---|" * len(cols) + "---|---|---|",
    ]
    number = {"static": "1", "noise": "2", "lugre": "3"}
    for row in res.rows:
        text, ok = row_target(res, row)
        worst = res.worst(row.key)
        base = res.worst(f"{row.truth}/identified")
        if ok is None:
            ratio = worst / base if base > 0 and not math.isnan(worst) else math.nan
            verdict = f"({ratio:.3g} x the identified row)" if math.isfinite(ratio) else "-"
        else:
            verdict = _verdict(ok)
        lines.append(f"| {number[row.item]} | {'LuGre' if row.truth == 'lugre' else 'static'} | {row.title} | "
                     + " | ".join(_um(res.cell(row.key, ref, tf)) for ref, tf in cols)
                     + f" | {_um(worst)} | {text} | {verdict} |")
    lines += ["", "## Identification accuracy (item 4)\n", *_parameter_rows(params, res)]
    notes = ["", "## Notes\n",
             "- Relative error = identified / truth - 1. On the LuGre truth the steady-state level has a Gaussian "
             "Stribeck decay exp(-(v/v_s)^2), the identified block the rational 1/(1 + (v/v_s)^2) of "
             "design.plant.friction_force, so its v_s and F_s are those of a different shape; v_w has no LuGre "
             "counterpart.",
             "- The maximum of a run is one event (a slip in the Stribeck region after a velocity reversal) and moves "
             "with the noise realisation; `--seeds N` takes the worst over N seeds.",
             f"- Measured in {res.wall_time:.0f} s wall time on {res.workers} worker process(es)."]
    if res.failures:
        notes += [f"- {c.label}: {why}" for c, why in res.failures.items()]
    return "\n".join(lines + notes) + "\n"


def write(params: Params, res: Results, out: Path, digest: str | None = None) -> tuple[Path, str]:
    """Write :data:`REPORT` into ``out``, stamped with the inputs' digest.

    Parameters
    ----------
    params : Params
        The parameter file the runs used.
    res : Results
        The measurement.
    out : pathlib.Path
        The output folder (created).
    digest : str, optional
        The inputs' digest (default: ``codegen.publish.inputs_digest()`` of the default files).

    Returns
    -------
    path : pathlib.Path
        The file written.
    text : str
        Its Markdown, unstamped.
    """
    from codegen.publish import write_stamped

    text = render(params, res)
    path = write_stamped(Path(out) / REPORT, text, digest)
    return path, text
