"""Faults in closed loop (issue 5): each scenario has a pass/fail criterion.

The fault hook of ``simulate`` corrupts what the controller sees; the plant is
the matched bench with the paper's F_ext. After the fault ends, tracking must
be back within RECOVERY_BOUND in RECOVERY_TIME.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from design import control_law as cl
from design import params
from harness.simulate import CONSTANT, PAPER_FORCE, SINE, Reference, SymbolicController, simulate

P = params.load()
TS = P.controller.Ts
FAULT_START, FAULT_END = 2.5, 2.7  # s: after t_F = 2 s, while F_ext is near its largest slope
# s after the fault ends. The nominal loop (Q = I, as in the paper) has its poles near 1 rad/s,
# so a 0.2 s fallback that lets F_ext push the carriage some 30 mm takes seconds to undo
# (measured: back under 1 mm 5.0 s after the fault for a dropped sensor).
RECOVERY_TIME = 5.5
RECOVERY_BOUND = 1e-3  # m: the tracking bound of issue 3


def run(fault: Callable[[int, np.ndarray], np.ndarray], reference: Reference = SINE,
        duration: float = FAULT_END + RECOVERY_TIME + 0.3) -> tuple:
    r = simulate(P, SymbolicController(P, "proposed"), t_F=2.0, duration=duration, reference=reference,
                 force=PAPER_FORCE, fault=fault)
    sigma = r.x[:, 3] - r.ref[:, 0]
    after = r.t >= FAULT_END + RECOVERY_TIME
    return r, sigma, after


def window(k: int) -> bool:
    return FAULT_START <= k * TS < FAULT_END


def status_bits(r: object) -> np.ndarray:
    return r.d("status").astype(int)  # type: ignore[attr-defined]


def test_dropped_pressure_sensor_nan() -> None:
    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[1] = np.nan
        return m

    r, sigma, after = run(fault)
    bad = np.array([window(k) for k in range(len(r.t))])
    assert np.all(status_bits(r)[bad] & cl.STATUS_MEAS_NONFINITE)
    assert np.all(r.u[bad] == 0.0)  # documented fallback
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


def test_stuck_pressure_sensor() -> None:
    # p_P freezes at its last value: plausible, so undetectable by the guard; the observer
    # absorbs the model error. Criterion: bounded output during, recovery after.
    held: dict[str, float] = {}

    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[1] = held.setdefault("p", m[1])
        return m

    r, sigma, after = run(fault)
    assert np.all(np.abs(r.u) <= P.domain.u_max)
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


def test_position_noise_burst() -> None:
    rng = np.random.default_rng(7)

    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[3] += 2e-3 * rng.standard_normal()  # 2 mm rms burst on the position sensor
        return m

    r, sigma, after = run(fault)
    assert np.all(np.isfinite(r.u))
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


def test_late_sample_stale_measurement() -> None:
    # Every 4th sample in the window the step gets the previous measurement again.
    last: dict[str, np.ndarray] = {}

    def fault(k: int, m: np.ndarray) -> np.ndarray:
        stale = window(k) and k % 4 == 0 and "m" in last
        out = last["m"] if stale else m
        last["m"] = m.copy()
        return out.copy()

    r, sigma, after = run(fault)
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known failure, reported in the README: once a plan beyond the valve's "
                   "authority saturates u, the linear nominal feedback on the triple integrator limit-cycles (no "
                   "saturated linear feedback stabilises a chain of 3 integrators globally) and the carriage hits "
                   "an end stop; sigma is not back under 1 mm within 5.5 s")
def test_long_saturation_large_step() -> None:
    # A 60 mm step to be reached in t_F = 0.1 s asks for far more than 10 V: the valve
    # saturates. The observer is fed the applied virtual control, so it does not wind up.
    big = Reference(amp=0.0, omega=1.0, offset=0.06)
    r = simulate(P, SymbolicController(P, "proposed"), t_F=0.1, duration=7.0, reference=big, force=PAPER_FORCE)
    sat = (status_bits(r) & cl.STATUS_SATURATED) != 0
    assert sat.sum() * TS > 0.02  # it really saturates
    assert np.all(np.abs(r.u) <= P.domain.u_max) and np.all(np.isfinite(r.x))
    sigma = r.x[:, 3] - r.ref[:, 0]
    assert np.abs(sigma[r.t > r.t[sat].max() + RECOVERY_TIME]).max() < RECOVERY_BOUND


def test_constant_reference_after_fault() -> None:
    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[0] = -1.0  # negative pressure reading: out of band
        return m

    r, sigma, after = run(fault, CONSTANT)
    bad = np.array([window(k) for k in range(len(r.t))])
    assert np.all(status_bits(r)[bad] & cl.STATUS_PRESSURE_BAND)
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND
