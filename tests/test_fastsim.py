"""The compiled fast simulator against the error-controlled CVODES reference (harness.simulate).

Paper experiments (spec section 8): y_ref = 0.04 sin t and 0.04 m, F_ext = 500 sin(0.5 t), t_F = 2 s,
shortened to keep the file well under a minute.
"""

from __future__ import annotations

import numpy as np
import pytest

from design import control_law
from design.params import load
from harness import fastsim as fs
from harness import simulate as sim

# Position agreement with the reference for the continuous 'proposed' controller [m]. The requirement
# is 1 um; measured with substeps = 2 (RK4, h = 0.5 ms): 1.9e-8 m (poly and iso valve, sine and
# constant, 4-5 s), flat from substeps 2 to 8, i.e. at the reference's own RTOL = 1e-10 floor.
POSITION_BOUND = 1e-6
# 'ism' switches u by 2 K_ism / Phi ~ 4 V on sign(s_ism): a 1e-9 m/s^2 difference in s_ism flips a
# decision, after which the two runs are different trajectories of a discontinuous system (measured:
# up to 4 cm apart after 5 s, whatever the sub-step). So the bound holds only up to the first sample
# where the runs' u differ by more than SWITCH_TOL, or the first end-stop contact (stiff: the
# fixed step does not resolve it), whichever is first; that window must be at least ISM_MIN_WINDOW.
SWITCH_TOL = 1e-3  # V: far above the ~1e-6 V integration difference, far below a switching jump
ISM_MIN_WINDOW = 0.3  # s
DURATION = 4.0  # s
ISM_DURATION = 1.5  # s: the agreement window ends near 1 s
# Levant differentiator path with noise: same noise, same Euler steps; the differentiator's sign()
# terms make it switch like ism, so it is compared over a short run only.
LEVANT_DURATION = 1.0  # s


@pytest.fixture(scope="module")
def params():
    return load()


def _pair(params, kind: str, valve: str, ref: sim.Reference, duration: float,
          sensors: sim.Sensors | None = None, noise: np.ndarray | None = None):
    Ts = params.controller.Ts
    n = int(round(duration / Ts))
    run = sim.simulate(params, sim.SymbolicController(params, kind), t_F=2.0, duration=duration, reference=ref,
                       valve=valve, sensors=sensors)
    cfg = fs.Config(kind=kind, valve=valve, sensors="ideal" if sensors is None else "levant", n_samples=n,
                    decimation=1)
    p = fs.default_inputs(params, t_F=2.0, ref_amp=ref.amp, ref_omega=ref.omega, ref_offset=ref.offset,
                          p0=sim.leak_equilibrium(params, valve), L=sensors.L if sensors else 2000.0,
                          y_quant=sensors.y_quant if sensors else 0.0)
    return run, fs.FastSim.load(params, cfg).run(p, noise)


CASES = [("proposed", "poly", "sine"), ("proposed", "poly", "constant"),
         ("proposed", "iso", "sine"), ("proposed", "iso", "constant")]


@pytest.mark.parametrize(("kind", "valve", "refname"), CASES)
def test_proposed_matches_reference(params, kind: str, valve: str, refname: str) -> None:
    ref = sim.SINE if refname == "sine" else sim.CONSTANT
    run, fast = _pair(params, kind, valve, ref, DURATION)
    assert fast.rec.shape == (len(run.t), len(fs.rec_names()))
    np.testing.assert_allclose(fast.t, run.t, atol=1e-12)
    dy = np.max(np.abs(fast.y - run.x[:, 3]))
    assert dy < POSITION_BOUND, f"{kind}/{valve}/{refname}: max |y_fast - y_ref| = {dy:.3g} m"
    # The in-loop metric accumulators equal harness.simulate.metrics on the fast run's own samples,
    # and are close to the reference's.
    m_ref, m_fast = sim.metrics(run, params.controller.Ts), fast.metrics()
    for key, v in m_ref.items():
        assert m_fast[key] == pytest.approx(v, rel=1e-3, abs=1e-6), key
    assert m_fast["n_nonfinite"] == 0


@pytest.mark.parametrize("refname", ["sine", "constant"])
def test_ism_matches_reference_until_switching_diverges(params, refname: str) -> None:
    ref = sim.SINE if refname == "sine" else sim.CONSTANT
    run, fast = _pair(params, "ism", "poly", ref, ISM_DURATION)
    y_stop = params.plant.y_stop
    switched = np.abs(fast.r("u") - run.u) > SWITCH_TOL
    contact = (np.abs(run.x[:, 3]) > y_stop) | (np.abs(fast.y) > y_stop)
    bad = switched | contact
    k_end = int(np.argmax(bad)) if bad.any() else len(run.t)
    assert k_end * params.controller.Ts >= ISM_MIN_WINDOW, f"ism diverged at t = {k_end * 1e-3:.3f} s"
    dy = np.max(np.abs(fast.y[:k_end] - run.x[:k_end, 3]))
    assert dy < POSITION_BOUND, f"ism/{refname}: max |dy| = {dy:.3g} m on [0, {k_end * 1e-3:.3f}) s"


def test_levant_sensors_match_reference(params) -> None:
    """Same noise, same quantisation and Euler steps: equal until a sign()/rounding decision flips."""
    Ts = params.controller.Ts
    n = int(round(LEVANT_DURATION / Ts))
    sensors = sim.Sensors(ideal=False, y_noise=1e-6, y_quant=1e-6, p_noise=100.0, L=2000.0, seed=7)
    noise = fs.harness_noise(n, 7, 1e-6, 100.0)
    run, fast = _pair(params, "proposed", "poly", sim.SINE, LEVANT_DURATION, sensors=sensors, noise=noise)
    i_a = fs.rec_names().index("m_" + control_law.MEAS_NAMES[4])
    a_fast, a_ref = fast.rec[:, i_a], run.meas[:, 4]
    differ = np.abs(a_fast - a_ref) > 1e-6 * (1.0 + np.abs(a_ref))
    k_end = int(np.argmax(differ)) if differ.any() else n
    assert k_end * Ts >= ISM_MIN_WINDOW, f"levant: estimates differ from t = {k_end * Ts:.3f} s"
    dy = np.max(np.abs(fast.y[:k_end] - run.x[:k_end, 3]))
    assert dy < POSITION_BOUND, f"levant: max |dy| = {dy:.3g} m on [0, {k_end * Ts:.3f}) s"


def test_runtime_inputs_change_the_run(params) -> None:
    """One library serves a campaign: spread, t_F and the reference are inputs, not constants."""
    cfg = fs.Config(n_samples=2000, decimation=10)
    fsim = fs.FastSim.load(params, cfg)
    base = fs.default_inputs(params)
    r0 = fsim.run(base)
    r1 = fsim.run(fs.default_inputs(params, M=5.0, t_F=1.0, ref_amp=0.0, ref_offset=0.02, phi_scale=1.1))
    assert r0.rec.shape == (200, len(fs.rec_names()))
    assert not np.allclose(r0.y, r1.y)
    np.testing.assert_array_equal(fsim.run(base).rec, r0.rec)  # deterministic
    with pytest.raises(ValueError, match="spread"):
        fs.default_inputs(params, mass=3.0)
    with pytest.raises(ValueError, match="multiple"):
        fs.Config(n_samples=1001, decimation=10)
