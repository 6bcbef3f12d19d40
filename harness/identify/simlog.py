"""A bench log from the simulated bench, for users without a bench and for the tests."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from design.params import Params
from design.plant import FRICTION_NAMES
from harness.identify.excitation import design
from harness.identify.logfile import Log, log_from_run

# The truth friction of `simulate-log` when not given (b_v: the parameter file's).
TRUTH = {"F_c": 50.0, "F_s": 70.0, "v_s": 0.01, "v_w": 2.0e-3}


def simulate_log(params: Params, friction: Mapping[str, float], *,
                 reference: Callable[[float], np.ndarray] | None = None, duration: float | None = None,
                 noise_scale: float = 1.0, p_offset: float | None = None, seed: int = 0, valve: str = "poly",
                 progress: bool = False) -> Log:
    """Run the excitation on the simulated bench with a known truth friction and record its log.

    The controller is the proposed one of ``params`` (``harness.symbolic.SymbolicController``, whose model
    carries the file's friction); the truth plant (``harness.simulate``, CVODES) takes ``friction`` as its
    spread; F_ext = 0; bench sensors (``Sensors.bench``).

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
    progress : bool
        Show a progress bar.

    Returns
    -------
    Log
        What the bench records: t [s], u [V], y [m], p_N, p_P [Pa].

    Raises
    ------
    ValueError
        For an unknown friction name or a duration the reference does not cover.
    """
    from harness.simulate import NO_FORCE, Sensors, simulate
    from harness.symbolic import SymbolicController

    unknown = sorted(set(friction) - set(FRICTION_NAMES))
    if unknown:
        raise ValueError(f"friction[{unknown[0]!r}]: unknown; allowed are {', '.join(FRICTION_NAMES)}")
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
                   spread={k: float(v) for k, v in friction.items()}, progress=progress, label="identify")
    return log_from_run(run)
