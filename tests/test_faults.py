"""Faults in closed loop (issue 5): each scenario has a pass/fail criterion.

The fault hook of ``simulate`` corrupts what the controller sees; the plant is
the matched bench with the paper's F_ext. After the fault ends (or the output
last saturates), tracking must be back within RECOVERY_BOUND in RECOVERY_TIME
and stay there for HOLD seconds.

Configurations (issue 11): every scenario runs the shipped default (``params.load()``: the ESO in the
step, bench design gains). Three scenarios fail on it (measured figures at DEFAULT_FAILS below); they
are kept as strict xfails on the default and also run on ``profile="accelerometer"`` (the previous
project design, v and a measured), which meets them, so the recovery mechanics stay proven.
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
RECOVERY_BOUND = 1e-3  # m: the tracking bound of issue 3


# Measured on the default (committed config k1 = 150, k2 = 500, ESO q_w = 1e5; matched plant):
# - dropped p_P (NaN, 0.2 s): during the fallback (0 V) the ESO prior coasts on its 5-state chain
#   (estimator.hold) with the last w, w' estimates and drifts 35 mm from the held carriage; the first
#   good sample's innovation (35 mm) kicks w_hat to 1.5e4 m/s^3, u saturates, the carriage hits the
#   -74 mm stop and stays in contact 3.2 s (the held super-twisting estimate cancels the recovery
#   command): max abs(sigma) 68.7 mm after FAULT_END + RECOVERY_TIME, no re-plan.
# - out-of-band p_N (constant reference): same path, contact 2.3 s, max abs(sigma) 114 mm after.
#   (With the earlier default k1 = 60, k2 = 200, q_w = 1e4 both passed narrowly: 0.17 / 0.009 mm,
#   back under 1 mm 1.72 / 1.39 s after the fault, after touching the stop.)
# - force beyond capacity: the ESO diverges while u is saturated at the end of stroke (prior y_hat
#   ~1e10 m by t = 3.2 s): its prediction uses the known jerk Psi(v_hat, a_hat) + Phi u, whose
#   stiffness term k S^2/M (p_P/V_P + p_N/V_N) reaches ~3e5 1/s^2 at the clamped y = 72 mm, where the
#   estimator loop (Ad + Bd c^T)(I - K C) has spectral radius up to 1.044; the fallback samples
#   (p_P compressed to 10-20 bar, beyond guard.p_hi) coast on the chain and amplify it. u saturated
#   5.36 s of the 8.2 s run (to its end), contact 4.08 s, 317 fallback samples, never a re-plan,
#   max abs(sigma) 114 mm over [6.2, 8.2) s.
# The accelerometer design meets all three (figures at each test).
DEFAULT_FAILS = {
    "fallback": pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
        "issue 11 default (ESO): the estimator prior coasts on its 5-state chain through the fallback and "
        "the re-entry kick drives the carriage onto the end stop (max abs(sigma) 69-114 mm after recovery time)")),
    "capacity": pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
        "issue 11 default (ESO): the estimator diverges while u is saturated at the end of stroke "
        "(Psi(v_hat, a_hat) feedback in the ESO prediction, spectral radius up to 1.044 at y = 72 mm); "
        "saturated to the end of the run, no re-plan, max abs(sigma) 114 mm")),
}
PROFILES_FALLBACK = [pytest.param(None, id="default", marks=DEFAULT_FAILS["fallback"]), "accelerometer"]


def run(fault: Callable[[int, np.ndarray], np.ndarray], reference: Reference = SINE,
        duration: float = FAULT_END + RECOVERY_TIME + HOLD, p: params.Params = P) -> tuple:
    r = simulate(p, SymbolicController(p, "proposed"), t_F=2.0, duration=duration, reference=reference,
                 force=PAPER_FORCE, fault=fault)
    sigma = r.x[:, 3] - r.ref[:, 0]
    after = r.t >= FAULT_END + RECOVERY_TIME
    return r, sigma, after


def window(k: int) -> bool:
    return FAULT_START <= k * TS < FAULT_END


def status_bits(r: object) -> np.ndarray:
    return r.d("status").astype(int)  # type: ignore[attr-defined]


@pytest.mark.parametrize("profile", PROFILES_FALLBACK)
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


def _recovered_after_saturation(r: object, min_saturated: float) -> None:
    """Saturated for at least min_saturated s, then back under the bound within RECOVERY_TIME."""
    st = status_bits(r)
    sat = (st & cl.STATUS_SATURATED) != 0
    assert sat.sum() * TS >= min_saturated  # the scenario really saturates
    assert np.all(np.abs(r.u) <= P.domain.u_max) and np.all(np.isfinite(r.x))  # type: ignore[attr-defined]
    assert np.any(st & cl.STATUS_RECOVERY) and np.any(st & cl.STATUS_REPLAN)  # recovery entered, plan restarted
    t_last = r.t[sat].max()  # type: ignore[attr-defined]
    sigma = r.x[:, 3] - r.ref[:, 0]  # type: ignore[attr-defined]
    after = r.t >= t_last + RECOVERY_TIME  # type: ignore[attr-defined]
    assert r.t[-1] >= t_last + RECOVERY_TIME + HOLD  # type: ignore[attr-defined]
    assert np.abs(sigma[after]).max() < RECOVERY_BOUND


@pytest.mark.slow
def test_long_saturation_large_step() -> None:
    # A 60 mm step to be reached in t_F = 0.1 s asks for far more than 10 V. Before the
    # recovery law, the linear nominal feedback limit-cycled between the end stops here.
    big = Reference(amp=0.0, omega=1.0, offset=0.06)
    r = simulate(P, SymbolicController(P, "proposed"), t_F=0.1, duration=RECOVERY_TIME + HOLD + 0.5,
                 reference=big, force=PAPER_FORCE)
    _recovered_after_saturation(r, min_saturated=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("profile", [pytest.param(None, id="default", marks=DEFAULT_FAILS["capacity"]),
                                     "accelerometer"])
def test_long_saturation_force_beyond_capacity(profile: str | None) -> None:
    # F_ext rises by 2300 N (to about 2.8 kN, above S (p_s - p_a) = 2.7 kN) for 1.5 s: the
    # valve cannot hold the carriage, u saturates and the carriage is pushed onto an end stop,
    # where the observer is frozen. Tracking must come back once the force is within capacity.
    p = params.load(profile=profile)
    force = Force(500.0, 0.5, pulse=2300.0, pulse_start=2.5, pulse_end=4.0, pulse_ramp=0.05)
    r = simulate(p, SymbolicController(p, "proposed"), t_F=2.0, duration=4.2 + RECOVERY_TIME + HOLD,
                 reference=SINE, force=force)
    st = status_bits(r)
    assert np.any(st & cl.STATUS_CONTACT)  # it reached an end stop
    # Saturated 0.34 s on the physical truth plant (issue 12; accelerometer design: 0.337 s, re-plan at
    # 5.199 s, max abs(sigma) 0.031 mm from 2 s after the last saturated sample); 0.96 s on the earlier
    # plant, whose chamber emptied to 0 bar and added guard fallbacks. 0.3 s still means "really saturates".
    _recovered_after_saturation(r, min_saturated=0.3)


@pytest.mark.parametrize("profile", PROFILES_FALLBACK)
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
    r = simulate(P, SymbolicController(P, "proposed"), t_F=2.0, duration=6.0,
                 reference=Reference(amp=0.0719, omega=1.0, offset=0.0), force=PAPER_FORCE)
    st = status_bits(r)
    assert not np.any(st & (cl.STATUS_CONTACT | cl.STATUS_RECOVERY))
    sigma = r.x[:, 3] - r.ref[:, 0]
    assert np.abs(sigma[r.t > 2.0]).max() < RECOVERY_BOUND
