"""Faults in closed loop: each scenario has a pass/fail criterion.

The fault hook of ``simulate`` corrupts what the controller sees; the plant is
the matched bench with the paper's F_ext. After the fault ends (or the output
last saturates), tracking must be back within RECOVERY_BOUND (TRACKING_AFTER for the
stuck, noisy and stale sensor) in RECOVERY_TIME and stay there for HOLD seconds. Each
scenario also checks that its fault reached the controller.

Configurations: every scenario runs the shipped default (``params.load()``: the ESO in the
step, bench design gains); the dropped sensor, the force beyond capacity and the constant
reference also run the ``accelerometer`` profile (the previous design, v and a measured).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from design import control_law as cl
from design import params
from harness.simulate import CONSTANT, PAPER_FORCE, SINE, Force, Reference, SymbolicController, simulate

P = params.load()
TS = P.controller.Ts
FAULT_START, FAULT_END = 2.5, 2.7  # s: after t_F = 2 s, while F_ext is near its largest slope
# s after the fault ends. A fallback hands the loop to the recovery law (design.recovery),
# which re-plans once x_s is back in its exit box. Measured (matched plant, this file's
# scenarios, the accelerometer design): back under 1 mm 0.62 s after a dropped sensor, 0.98 s after
# the last saturated sample of the 60 mm step (default: 0.96 s), 1.05 s after that of the
# over-capacity force pulse.
RECOVERY_TIME = 2.0
HOLD = 2.0  # s: the bound must then hold this long
RECOVERY_BOUND = 1e-3  # m: the tracking bound after a fault


# Two defects of the first estimator design failed three scenarios here: the ESO's
# prediction held the pneumatic-spring part of the known jerk explicitly (it diverged with u
# saturated on an end stop), and the fallback coasted the estimator on a stale acceleration (35 mm
# of drift in 0.2 s). design/estimator.py now takes that part implicitly and holds the estimate
# in a fallback, restarting it from the measurement; the scenarios below pass on both designs.
PROFILES = [pytest.param(None, id="default"), "accelerometer"]


def run(fault: Callable[[int, np.ndarray], np.ndarray], reference: Reference = SINE,
        duration: float = FAULT_END + RECOVERY_TIME + HOLD, p: params.Params = P) -> tuple:
    r = simulate(p, SymbolicController("proposed", params=p), t_F=2.0, duration=duration, reference=reference,
                 force=PAPER_FORCE, fault=fault)
    sigma = r.x[:, 3] - r.ref[:, 0]
    after = r.t >= FAULT_END + RECOVERY_TIME
    return r, sigma, after


def window(k: int) -> bool:
    return FAULT_START <= k * TS < FAULT_END


def status_bits(r: object) -> np.ndarray:
    return r.d("status").astype(int)  # type: ignore[attr-defined]


@pytest.mark.parametrize("profile", PROFILES)
def test_dropped_pressure_sensor_nan(profile: str | None) -> None:
    # Accelerometer design: back under 1 mm 0.62 s after the fault, max abs(sigma) 0.15 mm after.
    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[1] = np.nan
        return m

    r, sigma, after = run(fault, p=params.load(profile=profile))
    bad = np.array([window(k) for k in range(len(r.t))])
    assert np.all(status_bits(r)[bad] & cl.STATUS_MEAS_NONFINITE)
    assert np.all(r.u[bad] == 0.0)  # documented fallback
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


# The three scenarios below (default profile, SINE, matched plant, ideal sensors): measured max abs(sigma)
# after FAULT_END + RECOVERY_TIME is 1.0 um in each, as in the fault-free run; each is held to 3 um (3x).
TRACKING_AFTER = 3e-6  # m


@pytest.fixture(scope="module")
def fault_free() -> tuple:
    """The same run without a fault: what each fault's run must differ from."""
    return run(lambda k, m: m)


def in_window(r: object) -> np.ndarray:
    return np.array([window(k) for k in range(len(r.t))])  # type: ignore[attr-defined]


def test_stuck_pressure_sensor(fault_free: tuple) -> None:
    # p_P freezes at its last value: plausible, so undetectable by the guard; the observer
    # absorbs the model error.
    held: dict[str, float] = {}

    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[1] = held.setdefault("p", m[1])
        return m

    r, sigma, after = run(fault)
    r0 = fault_free[0]
    bad = in_window(r)
    seen, true = r.meas[bad, 1], r.x[bad, 1]
    assert np.all(seen == seen[0]) and np.ptp(true) > 1e3  # the controller read a frozen p_P while p_P moved
    assert not np.any(status_bits(r)[bad] & cl.FAULT_MASK)  # in band: the guard cannot see it
    # Measured: max abs(u - u_fault_free) 1.0e-3 V, max abs(sigma) from FAULT_START 2.2 um.
    assert np.abs(r.u - r0.u).max() > 3e-4
    assert np.abs(sigma[r.t >= FAULT_START]).max() < 5e-6
    assert np.abs(sigma[after]).max() < TRACKING_AFTER


def test_position_noise_burst(fault_free: tuple) -> None:
    rng = np.random.default_rng(7)

    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[3] += 2e-3 * rng.standard_normal()  # 2 mm rms burst on the position sensor
        return m

    r, sigma, after = run(fault)
    bad = in_window(r)
    # Ideal sensors: what the controller read minus the true y is the burst, the same seed's draws.
    burst = 2e-3 * np.random.default_rng(7).standard_normal(int(bad.sum()))
    np.testing.assert_allclose(r.meas[bad, 3] - r.x[bad, 3], burst, rtol=0, atol=1e-15)  # 1e-15: y's rounding
    st = status_bits(r)
    # The burst drives u into saturation, which hands the loop to the recovery law.
    assert np.any(st[bad] & cl.STATUS_SATURATED) and np.any(st & cl.STATUS_RECOVERY)
    assert not np.any(status_bits(fault_free[0]) & (cl.STATUS_SATURATED | cl.STATUS_RECOVERY))
    assert np.all(np.isfinite(r.u))
    # Measured: max abs(sigma) from FAULT_START 3.8 mm (the carriage follows the noise while saturated).
    assert np.abs(sigma[r.t >= FAULT_START]).max() < 1e-2
    assert np.abs(sigma[after]).max() < TRACKING_AFTER


def test_late_sample_stale_measurement(fault_free: tuple) -> None:
    # Every 4th sample in the window the step gets the previous measurement again.
    last: dict[str, np.ndarray] = {}

    def fault(k: int, m: np.ndarray) -> np.ndarray:
        stale = window(k) and k % 4 == 0 and "m" in last
        out = last["m"] if stale else m
        last["m"] = m.copy()
        return out.copy()

    r, sigma, after = run(fault)
    r0 = fault_free[0]
    ks = np.arange(len(r.t))
    repeat = np.all(r.meas[1:] == r.meas[:-1], axis=1)  # sample k + 1 read what sample k read
    assert np.array_equal(ks[1:][repeat], ks[in_window(r) & (ks % 4 == 0)])
    # Measured: max abs(u - u_fault_free) 0.33 V, max abs(sigma) from FAULT_START 42 um.
    assert np.abs(r.u - r0.u).max() > 0.1
    assert np.abs(sigma[r.t >= FAULT_START]).max() < 1e-4
    assert np.abs(sigma[after]).max() < TRACKING_AFTER


def _recovered_after_saturation(r: object, min_abnormal: float) -> None:
    """Saturated, in fallback or on an end stop for at least min_abnormal s, then back under the
    bound within RECOVERY_TIME of the last such sample, and held there."""
    st = status_bits(r)
    abnormal = (st & (cl.STATUS_SATURATED | cl.STATUS_FALLBACK | cl.STATUS_CONTACT)) != 0
    assert np.any(st & cl.STATUS_SATURATED)  # the scenario really saturates
    assert abnormal.sum() * TS >= min_abnormal
    assert np.all(np.abs(r.u) <= P.domain.u_max) and np.all(np.isfinite(r.x))  # type: ignore[attr-defined]
    assert np.any(st & cl.STATUS_RECOVERY) and np.any(st & cl.STATUS_REPLAN)  # recovery entered, plan restarted
    t_last = r.t[abnormal].max()  # type: ignore[attr-defined]
    sigma = r.x[:, 3] - r.ref[:, 0]  # type: ignore[attr-defined]
    after = r.t >= t_last + RECOVERY_TIME  # type: ignore[attr-defined]
    assert r.t[-1] >= t_last + RECOVERY_TIME + HOLD  # type: ignore[attr-defined]
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


@pytest.mark.slow
def test_long_saturation_large_step() -> None:
    # A 60 mm step to be reached in t_F = 0.1 s asks for far more than 10 V. Before the
    # recovery law, the linear nominal feedback limit-cycled between the end stops here.
    big = Reference(amp=0.0, omega=1.0, offset=0.06)
    r = simulate(P, SymbolicController("proposed", params=P), t_F=0.1, duration=RECOVERY_TIME + HOLD + 0.5,
                 reference=big, force=PAPER_FORCE)
    _recovered_after_saturation(r, min_abnormal=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("profile", PROFILES)
def test_long_saturation_force_beyond_capacity(profile: str | None) -> None:
    # F_ext rises by 2300 N (to about 2.8 kN, above S (p_s - p_a) = 2.7 kN) for 1.5 s: the
    # valve cannot hold the carriage, u saturates and the carriage is pushed onto an end stop,
    # where the observer is frozen. Tracking must come back once the force is within capacity.
    p = params.load(profile=profile)
    force = Force(500.0, 0.5, pulse=2300.0, pulse_start=2.5, pulse_end=4.0, pulse_ramp=0.05)
    r = simulate(p, SymbolicController("proposed", params=p), t_F=2.0, duration=4.5 + RECOVERY_TIME + HOLD,
                 reference=SINE, force=force)
    st = status_bits(r)
    assert np.any(st & cl.STATUS_CONTACT)  # it reached an end stop
    # Measured: default 0.25 s saturated, 0.10 s fallback (p_P compressed beyond guard.p_hi = 9 bar),
    # 0.04 s on the stop, back under 1 mm 1.36 s after the last of them; accelerometer design 0.34 /
    # 0.32 / 0.83 s, 1.05 s. 0.25 s of the three still means the valve could not hold the carriage.
    _recovered_after_saturation(r, min_abnormal=0.25)


@pytest.mark.parametrize("profile", PROFILES)
def test_constant_reference_after_fault(profile: str | None) -> None:
    # Accelerometer design: no saturation, max abs(sigma) 0.74 mm after FAULT_END + RECOVERY_TIME.
    def fault(k: int, m: np.ndarray) -> np.ndarray:
        m = m.copy()
        if window(k):
            m[0] = -1.0  # negative pressure reading: out of band
        return m

    r, sigma, after = run(fault, CONSTANT, p=params.load(profile=profile))
    bad = np.array([window(k) for k in range(len(r.t))])
    assert np.all(status_bits(r)[bad] & cl.STATUS_PRESSURE_BAND)
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


def test_reference_at_the_stroke_limit_is_not_contact() -> None:
    # A legal sine reaching 71.9 mm (guard.y_ref_abs = 72 mm): tracking errors near the edge
    # must not read as end-stop contact (an earlier threshold at 72 mm pinned the carriage
    # on the stop with 146 mm error at 71.5 mm amplitude).
    r = simulate(P, SymbolicController("proposed", params=P), t_F=2.0, duration=6.0,
                 reference=Reference(amp=0.0719, omega=1.0, offset=0.0), force=PAPER_FORCE)
    st = status_bits(r)
    assert not np.any(st & (cl.STATUS_CONTACT | cl.STATUS_RECOVERY))
    sigma = r.x[:, 3] - r.ref[:, 0]
    assert np.abs(sigma[r.t > 2.0]).max() < RECOVERY_BOUND
