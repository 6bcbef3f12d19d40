"""The recorded controller inputs: SIL runs of the paper experiment, nominal and with a dropped pressure sensor.

The only module of codegen.pil that reaches into the harness (harness.simulate's plant and
harness.sil's controller, imported inside the functions): the PIL closed loop needs them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from codegen.pil.common import T_F
from design.params import Params


@dataclass(frozen=True)
class Trajectory:
    """Recorded controller inputs of a SIL run (harness.sil.CController, host C library)."""

    name: str
    t_F: float
    meas: np.ndarray  # (N, 5)
    ref: np.ndarray  # (N, 4)
    u_sil: np.ndarray  # (N,): u of the SIL run
    y: np.ndarray  # (N,): plant position of the SIL run
    status: np.ndarray  # (N,) status words of the SIL run

    @property
    def n(self) -> int:
        """Number of samples.

        Returns
        -------
        int
        """
        return len(self.u_sil)


def dropped_pressure(start: int, stop: int) -> Callable[[int, np.ndarray], np.ndarray]:
    """A harness fault: p_P reads NaN for samples ``start <= k < stop`` (fallback, then recovery).

    Parameters
    ----------
    start, stop : int
        First sample with the fault and the first one without it again [samples, 1 ms each].

    Returns
    -------
    callable
        ``fault(k, meas) -> meas`` for harness.simulate (meas[5]: Pa, Pa, m/s, m, m/s^2).
    """

    def fault(k: int, meas: np.ndarray) -> np.ndarray:
        """The measurement of sample ``k`` with p_P replaced by NaN inside the window.

        Parameters
        ----------
        k : int
            Sample index.
        meas : numpy.ndarray
            meas[5] of the sample (Pa, Pa, m/s, m, m/s^2).

        Returns
        -------
        numpy.ndarray
            ``meas`` or a faulty copy.
        """
        if start <= k < stop:
            meas = meas.copy()
            meas[1] = np.nan
        return meas

    return fault


def paper_run(params: Params, controller: object, duration: float, fault: Callable | None = None,
              label: str = "") -> object:
    """The paper experiment as the issue states it.

    Sine reference, F_ext = 500 sin 0.5t, t_F = 2 s, bench sensors (seed 1), matched plant
    (harness.simulate defaults).

    Parameters
    ----------
    params : Params
        Loaded parameters.
    controller : object
        Anything with ``init(t_F, meas, ref)`` and ``step(meas, ref)`` (harness.simulate's interface).
    duration : float
        Length of the run [s].
    fault : callable, optional
        ``fault(k, meas) -> meas`` (:func:`dropped_pressure`).
    label : str
        Name of the run.

    Returns
    -------
    harness.simulate's result
        Time, plant state, u [V], diagnostics and the controller inputs per sample.
    """
    from harness import simulate

    return simulate.simulate(params, controller, t_F=T_F, duration=duration, reference=simulate.SINE,
                             force=simulate.PAPER_FORCE, sensors=simulate.Sensors.bench(params, seed=1),
                             fault=fault, label=label)


def record(params: Params, duration: float, fault: Callable | None = None, name: str = "nominal") -> Trajectory:
    """Record the controller inputs of a SIL run of the paper experiment (proposed controller).

    Parameters
    ----------
    params : Params
        Loaded parameters.
    duration : float
        Length of the run [s].
    fault : callable, optional
        ``fault(k, meas) -> meas`` (:func:`dropped_pressure`).
    name : str
        Name of the trajectory in the report.

    Returns
    -------
    Trajectory
        meas[N, 5], ref[N, 4], and the SIL run's u [V], y [m] and status words.
    """
    from harness import sil

    run = paper_run(params, sil.CController("proposed", params=params), duration, fault, label=name)
    return Trajectory(name=name, t_F=T_F, meas=run.meas.copy(), ref=run.ref.copy(), u_sil=run.u.copy(),
                      y=run.x[:, 3].copy(), status=run.diag[:, -1].astype(np.int64))



def host_controller(params: Params, kind: str, precision: str) -> object:
    """The SIL controller the target is compared with: the same C library on the host.

    Parameters
    ----------
    params : Params
        Loaded parameters (checked against the library's digest).
    kind : str
        "proposed" or "ism".
    precision : str
        "double" (``harness.sil.CController``, generated/) or "float" (``codegen.single.controller``,
        build/float/).

    Returns
    -------
    codegen.capi.CController
        With harness.simulate's interface.
    """
    if precision == "double":
        from harness import sil

        return sil.CController(kind, params=params)
    from codegen import single

    return single.controller(kind, params=params, fb=single.emit(params))
