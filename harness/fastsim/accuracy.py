"""The fast simulator against the tight reference (harness.simulate: CVODES, RTOL 1e-10): what sets its sub-steps.

:func:`reference_pair` runs one experiment in both simulators with the same sensors (and noise
stream); :func:`substep_errors` measures max abs(y_fast - y_ref) on the paper experiments of
tests/test_fastsim.py for several sub-step counts, and :func:`choose_substeps` picks the cheapest
count inside the 1 um spec with a factor :data:`MARGIN` to spare (``python -m harness.bench_sim``
prints both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from design.params import Params

from .layout import Config, default_inputs, sensor_inputs
from .loader import FastRun, FastSim

POSITION_SPEC = 1e-6  # m: the required agreement with the reference
MARGIN = 2.0  # the chosen sub-steps keep the measured error <= POSITION_SPEC / MARGIN on every experiment
DURATION = 4.0  # s: proposed controller (tests/test_fastsim.py DURATION)
ISM_DURATION = 1.5  # s: 'ism' agrees only until its switching diverges (see agreement_window)
# 'ism' switches u by ~4 V on sign(s_ism): once the two runs' u differ by more than this they are
# different trajectories of a discontinuous system, and the comparison ends (as at an end-stop contact).
SWITCH_TOL = 1e-3  # V


@dataclass(frozen=True)
class Experiment:
    """One paper experiment: controller, valve, reference and run length [s]."""

    kind: str
    valve: str
    reference: str  # "sine" (0.04 sin t m) or "constant" (0.04 m)
    duration: float  # s


# The experiments tests/test_fastsim.py compares against the reference at 1 um (F_ext = 500 sin(0.5 t) N,
# t_F = 2 s, ideal sensors, matched plant).
REFERENCES = ("sine", "constant")
PAPER_EXPERIMENTS = (tuple(Experiment("proposed", v, r, DURATION) for v in ("poly", "iso") for r in REFERENCES)
                     + tuple(Experiment("ism", "poly", r, ISM_DURATION) for r in REFERENCES))


def reference_run(params: Params, kind: str, valve: str, ref, duration: float, sensors=None, *,
                  spread: dict[str, float] | None = None, friction=None, tunables: dict[str, float] | None = None):
    """One experiment in the reference harness (CVODES; ``harness.simulate.simulate``, t_F = 2 s).

    Parameters
    ----------
    params : Params
        Design and truth-plant parameters.
    kind : str
        Controller, ``"proposed"`` or ``"ism"``.
    valve : str
        Truth valve, ``"poly"`` or ``"iso"``.
    ref : harness.simulate.Reference
        Reference trajectory.
    duration : float
        Run length [s].
    sensors : harness.simulate.Sensors, optional
        Sensors (default: ideal).
    spread : dict of str to float, optional
        Truth-plant spread (``design.plant.truth_rhs``, e.g. the friction F_c, F_s [N], v_s, v_w [m/s]).
    friction : harness.simulate.LuGre, optional
        A LuGre truth in place of the static friction map (its sigma0 [N/m], sigma1 [N s/m]).
    tunables : dict of str to float, optional
        The controller retuned (``design.tunable`` names, e.g. its friction and p_s); default the file's.

    Returns
    -------
    harness.simulate.Run
        Every sample recorded.
    """
    from harness import simulate as sim

    ctrl = sim.SymbolicController(kind, params=params, tunables=tunables)
    return sim.simulate(params, ctrl, t_F=2.0, duration=duration,
                        reference=ref, valve=valve, sensors=sensors or sim.Sensors(), spread=spread,
                        friction=friction)


def fast_run(params: Params, kind: str, valve: str, ref, duration: float, sensors=None, *,
             substeps: int | None = None, spread: dict[str, float] | None = None, friction=None,
             tunables: dict[str, float] | None = None) -> FastRun:
    """The same experiment as :func:`reference_run` in the fast simulator (the same sensor noise stream).

    Parameters
    ----------
    params, kind, valve, ref, duration, sensors, spread, friction, tunables
        As :func:`reference_run` (the LuGre sigmas become the runtime inputs sigma0, sigma1; the tunables
        the controller's ``par``).
    substeps : int, optional
        RK4 steps per sample (default: ``Config``'s).

    Returns
    -------
    FastRun
        Every sample recorded.
    """
    from harness import simulate as sim

    sensors = sensors or sim.Sensors()
    n = int(round(duration / params.controller.Ts))
    kw, noise = sensor_inputs(sensors, n)
    steps = {} if substeps is None else {"substeps": substeps}
    cfg = Config(kind=kind, valve=valve, sensors=sensors.kind, n_samples=n, decimation=1, **steps)
    p = default_inputs(params, t_F=2.0, ref_amp=ref.amp, ref_omega=ref.omega, ref_offset=ref.offset,
                       p0=sim.leak_equilibrium(params, valve, spread), **kw, **(spread or {}),
                       **({} if friction is None else {"sigma0": friction.sigma0, "sigma1": friction.sigma1}))
    fast = FastSim.load(params, cfg)
    return fast.run(p, noise, fast.retuned(params, tunables) if tunables else None)


def reference_pair(params: Params, kind: str, valve: str, ref, duration: float, sensors=None, *,
                   substeps: int | None = None, spread: dict[str, float] | None = None, friction=None,
                   tunables: dict[str, float] | None = None):
    """(:func:`reference_run`, :func:`fast_run`) of one experiment, with the same sensors, truth and controller."""
    return (reference_run(params, kind, valve, ref, duration, sensors, spread=spread, friction=friction,
                          tunables=tunables),
            fast_run(params, kind, valve, ref, duration, sensors, substeps=substeps, spread=spread, friction=friction,
                     tunables=tunables))


def agreement_window(params: Params, run, fast: FastRun) -> int:
    """Samples from the start over which the two runs are the same trajectory.

    Returns
    -------
    int
        Up to the first sample where the runs' u differ by more than :data:`SWITCH_TOL` (a flipped
        switching decision) or either touches an end stop (stiff: the fixed step does not resolve
        it), else the whole run.
    """
    y_stop = params.plant.y_stop
    bad = (np.abs(fast.r("u") - run.u) > SWITCH_TOL) | (np.abs(run.x[:, 3]) > y_stop) | (np.abs(fast.y) > y_stop)
    return int(np.argmax(bad)) if bad.any() else len(run.t)


def substep_errors(params: Params, substeps: tuple[int, ...] = (1, 2, 4),
                   experiments: tuple[Experiment, ...] = PAPER_EXPERIMENTS) -> dict[Experiment, dict[int, float]]:
    """max abs(y_fast - y_ref) per experiment and sub-step count (one reference run per experiment).

    Parameters
    ----------
    params : Params
        Design and truth-plant parameters.
    substeps : tuple of int
        RK4 steps per 1 ms sample to measure (``contact_substeps`` stays 16).
    experiments : tuple of Experiment
        What to run (default: :data:`PAPER_EXPERIMENTS`).

    Returns
    -------
    dict
        Experiment -> {sub-steps -> max position difference [m]}; ``proposed`` over the whole run,
        ``ism`` over its :func:`agreement_window` (the shortest over the sub-step counts).
    """
    from harness import simulate as sim

    out: dict[Experiment, dict[int, float]] = {}
    for e in experiments:
        ref = sim.SINE if e.reference == "sine" else sim.CONSTANT
        run = reference_run(params, e.kind, e.valve, ref, e.duration)
        runs = {n: fast_run(params, e.kind, e.valve, ref, e.duration, substeps=n) for n in substeps}
        k = min(agreement_window(params, run, f) for f in runs.values())
        out[e] = {n: float(np.max(np.abs(f.y[:k] - run.x[:k, 3]))) for n, f in runs.items()}
    return out


def choose_substeps(errors: dict[Experiment, dict[int, float]], bound: float = POSITION_SPEC / MARGIN) -> int | None:
    """The cheapest sub-step count whose error is <= ``bound`` [m] on every experiment (None if none is)."""
    counts = sorted({n for per in errors.values() for n in per})
    return next((n for n in counts if all(per[n] <= bound for per in errors.values())), None)
