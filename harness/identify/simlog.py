"""A bench log from the simulated bench, for users without a bench and for the tests."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from design.params import Params
from design.plant import FRICTION_NAMES
from harness.identify.excitation import design
from harness.identify.logfile import Log, log_from_run

if TYPE_CHECKING:
    from harness.simulate import LuGre

# The truth friction of `simulate-log` when not given (b_v: the parameter file's).
TRUTH = {"F_c": 50.0, "F_s": 70.0, "v_s": 0.01, "v_w": 2.0e-3}
# Bristle damping of a LuGre truth when only its stiffness is given: this ratio of the critical damping
# 2 sqrt(sigma0 M) of the bristle-mass oscillator (a presliding step then overshoots by 16 %).
DAMPING_RATIO = 0.5


def bristle_damping(sigma0: float, M: float, ratio: float = DAMPING_RATIO) -> float:
    """LuGre bristle damping sigma1 for a damping ratio of the bristle-mass oscillator.

    At rest the carriage of mass M on bristles of stiffness sigma0 is a spring-mass oscillator
    (sqrt(sigma0 / M) rad/s); sigma1 = 2 ratio sqrt(sigma0 M) damps it with that ratio.

    Parameters
    ----------
    sigma0 : float
        Bristle stiffness [N/m], > 0.
    M : float
        Moving mass [kg], > 0.
    ratio : float
        Damping ratio [1], >= 0.

    Returns
    -------
    float
        sigma1 [N s/m].

    Raises
    ------
    ValueError
        For a non-finite or out-of-range argument.
    """
    for name, value, ok, allowed in (("sigma0", sigma0, sigma0 > 0, "(0, inf) N/m"), ("M", M, M > 0, "(0, inf) kg"),
                                     ("ratio", ratio, ratio >= 0, "[0, inf)")):
        if not (math.isfinite(value) and ok):
            raise ValueError(f"{name} = {value!r}: allowed range is {allowed}")
    return 2.0 * ratio * math.sqrt(sigma0 * M)


def simulate_log(params: Params, friction: Mapping[str, float], *,
                 reference: Callable[[float], np.ndarray] | None = None, duration: float | None = None,
                 noise_scale: float = 1.0, p_offset: float | None = None, seed: int = 0, valve: str = "poly",
                 lugre: LuGre | None = None, progress: bool = False) -> Log:
    """Run the excitation on the simulated bench with a known truth friction and record its log.

    The controller is the proposed one of ``params`` (``harness.symbolic.SymbolicController``, whose model
    carries the file's friction); the truth plant (``harness.simulate``, CVODES) takes ``friction`` as its
    spread; F_ext = 0; bench sensors (``Sensors.bench``). With ``lugre`` the truth friction is dynamic
    (``harness.simulate.LuGre``): its steady state is the static level of ``friction``'s b_v, F_c, F_s,
    v_s (with LuGre's Gaussian Stribeck decay), v_w unused.

    Parameters
    ----------
    params : Params
        The parameter file (controller, sensors, t_F).
    friction : mapping of str to float
        Truth friction, any of b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s]; the others are the file's.
    reference : callable, optional
        ``t -> [y, y', y'', y''']`` [m, m/s, m/s^2, m/s^3]; default: the excitation
        :func:`harness.identify.excitation.design` ``(params, duration)``.
    duration : float, optional
        Simulated time [s]: with ``reference``, how long to run it (default: its ``duration`` plus one
        sample); without, the designed excitation's duration.
    noise_scale : float
        Factor on the sensors' noise std (y_noise, p_noise) [1].
    p_offset : float, optional
        Pressure calibration offset [Pa] (p_P reads +p_offset, p_N -p_offset); default: ``[sensors]``.
    seed : int
        Seed of the sensor noise.
    valve : str
        Truth valve, ``"poly"`` (matched) or ``"iso"`` (ISO 6358 bench valve).
    lugre : harness.simulate.LuGre, optional
        A LuGre truth (bristle stiffness sigma0 [N/m], damping sigma1 [N s/m]) in place of the static map.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Log
        What the bench records: t [s], u [V], y [m], p_N, p_P [Pa].

    Raises
    ------
    ValueError
        For an unknown friction name, a duration the reference does not cover, or a LuGre truth whose
        F_c or F_s is not > 0.
    """
    from harness.simulate import NO_FORCE, Sensors, simulate
    from harness.symbolic import SymbolicController

    unknown = sorted(set(friction) - set(FRICTION_NAMES))
    if unknown:
        raise ValueError(f"friction[{unknown[0]!r}]: unknown; allowed are {', '.join(FRICTION_NAMES)}")
    if lugre is not None:
        for n in ("F_c", "F_s"):  # why: LuGre's g(v) divides, between F_c and F_s
            value = float(friction.get(n, getattr(params.plant, n)))
            if not value > 0:
                raise ValueError(f"{n} = {value:g} N: a LuGre truth needs F_c, F_s in (0, inf) N (its g(v) divides)")
    if reference is None:  # the designed excitation, stretched to `duration` if given
        reference = design(params, duration)
        duration = None
    if duration is None:
        ref_duration = getattr(reference, "duration", None)
        if ref_duration is None:
            raise ValueError("duration = None: the reference has no duration; give one")
        duration = float(ref_duration) + params.controller.Ts
    run = simulate(params, SymbolicController("proposed", params=params), t_F=params.controller.t_F,
                   duration=duration, reference=reference, force=NO_FORCE, valve=valve,
                   sensors=Sensors.bench(params, scale=noise_scale, seed=seed, p_offset=p_offset),
                   spread={k: float(v) for k, v in friction.items()}, friction=lugre, progress=progress,
                   label="identify")
    return log_from_run(run)
