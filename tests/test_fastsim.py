"""The compiled fast simulator against the error-controlled CVODES reference (harness.simulate).

Paper experiments (spec section 8): y_ref = 0.04 sin t and 0.04 m, F_ext = 500 sin(0.5 t), t_F = 2 s,
shortened to keep the file well under a minute.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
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
# End-stop contact (stop spring 1e7 N/m switched on at |y| = y_stop, a discontinuity of the rhs) with
# the 8-step contact integrator: measured 1.5e-6 m against CVODES over 0.45 s of contact.
CONTACT_POSITION_BOUND = 5e-6  # m
ROOT = Path(__file__).resolve().parents[1]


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
    assert m_fast["n_nonfinite"] == 0 and m_fast["sim_failure"] == 0.0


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


# --- The shipped controller, unpatched ---------------------------------------------------------------

def _c_helper(src: str, name: str) -> str:
    """Body of CasADi's generated helper ``casadi_<name>`` in C source ``src`` (static or not)."""
    m = re.search(r"casadi_real casadi_" + name + r"\(casadi_real x, casadi_real y\) \{\n(.*?)\n\}", src, re.S)
    assert m, f"casadi_{name} not found"
    return m.group(1)


def test_simulator_compiles_casadis_own_fmax_fmin(params, tmp_path) -> None:
    """The compiled source's fmax/fmin are byte-for-byte what CasADi emits for the controller (libm
    semantics: NaN dropped), as in generated/; no flag that changes floating-point semantics."""
    cfg = fs.Config(n_samples=2000, decimation=10)
    lib = fs.compile_library(params, cfg)
    src = (lib.parent / "fastsim_run.c").read_text()
    cg = ca.CodeGenerator("ctrl.c", {"with_header": False})
    cg.add(control_law.build(params, "proposed").step)
    cg.generate(str(tmp_path) + "/")
    emitted = (tmp_path / "ctrl.c").read_text()
    shipped = [p.read_text() for p in sorted((ROOT / "generated").glob("*_kernel.inc"))]
    for name, libm in (("fmax", "return fmax(x, y);"), ("fmin", "return fmin(x, y);")):
        body = _c_helper(src, name)
        assert libm in body
        assert body == _c_helper(emitted, name)
        for text in shipped:
            assert body == _c_helper(text, name)
    assert src.count("x != x") == 0  # the old NaN-propagating patch
    flags = " ".join(fs.DEFAULT_FLAGS)
    for bad in ("-ffast-math", "-ffinite-math-only", "-Ofast", "-std=c89", "-ansi"):
        assert bad not in flags  # c89 would select CasADi's pre-C99 branch (x > y ? x : y)
    if shutil.which("nm"):
        undefined = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True,
                                   check=True).stdout.split()
        symbols = {u.split("@")[0] for u in undefined}
        assert {"fmax", "fmin"} <= symbols  # the calls go to libm


# --- Simulator failures ------------------------------------------------------------------------------

def _bits(m: dict) -> int:
    return int(m["sim_fail_bits"])


# Injections whose failure does not depend on what the controller does (the lead changes it): the
# state at t = 0, a mechanism RK4 cannot integrate at h = 0.5 ms, or a valve 1e4 times too strong,
# whose flow stiffness (not part of the mechanical stability check) blows the integration up within
# milliseconds and is caught by its consequences.
ANY_BIT = sum(bit for bit, _ in fs.SIM_FAIL_CRITERIA)


@pytest.mark.parametrize(("case", "kw", "bit", "t_max"), [
    ("negative initial pressure", {"p0": -1e5}, fs.SIM_FAIL_PRESSURE, 0.0),
    ("NaN initial pressure", {"p0": float("nan")}, fs.SIM_FAIL_NONFINITE, 0.0),
    ("zero chamber volume", {"V0": 0.0}, fs.SIM_FAIL_VOLUME, 0.0),
    ("1 g carriage: pneumatic spring beyond RK4's stability", {"M": 1e-3}, fs.SIM_FAIL_STIFF, 0.0),
    ("valve gain 1e4 times the fit", {"psi_scale": 1e4}, ANY_BIT, 0.05),
])
def test_broken_integration_is_a_simulator_failure(params, case: str, kw: dict, bit: int, t_max: float) -> None:
    """An injected absurd state or spread is caught in the loop; the run's figures become NaN."""
    sim_ = fs.FastSim.load(params, fs.Config(n_samples=2000, decimation=10))
    r = sim_.run(fs.default_inputs(params, **kw))
    m = r.metrics()
    assert r.sim_failed and m["sim_failure"] == 1.0, case
    assert _bits(m) & bit, f"{case}: {fs.describe_sim_fail(m['sim_fail_bits'])}"
    assert 0.0 <= m["t_sim_fail"] <= t_max and m["n_sim_fail"] >= 1, f"{case}: t = {m['t_sim_fail']}"
    for key in ("y_absmax", "max_sigma", "p_min", "energy_u2", "max_sigma_after_tF", "sigma_tF"):
        assert np.isnan(m[key]), f"{case}: {key} = {m[key]} kept"
    nominal = sim_.run(fs.default_inputs(params)).metrics()
    assert nominal["sim_failure"] == 0.0 and nominal["n_sim_fail"] == 0 and np.isnan(nominal["t_sim_fail"])
    assert np.isfinite(nominal["y_absmax"]) and nominal["n_nonfinite"] == 0


def test_end_stop_contact_integrates_or_is_flagged(params) -> None:
    """The campaign's lightest carriage (0.8 M) pushed into the stop: h = 0.5 ms is outside RK4's
    stability interval there (h |lambda| = 3.4); the contact integrator matches CVODES, and without it
    the run is a simulator failure (RK4 step unstable), not a blown-up 'beyond stroke'."""
    light = dataclasses.replace(params, plant=dataclasses.replace(params.plant, M=0.8 * params.plant.M))
    duration = 0.6  # contact from ~0.15 s on
    ref = sim.Reference(0.0, 1.0, 0.0)
    run = sim.simulate(light, sim.SymbolicController(light, "proposed"), t_F=2.0, duration=duration, reference=ref,
                       force=sim.Force(6000.0, 1.0), valve="iso")
    contact = np.abs(run.x[:, 3]) > params.plant.y_stop
    assert contact.sum() > 100  # the scenario does rest on the stop
    n = int(round(duration / params.controller.Ts))
    p = fs.default_inputs(light, F_amp=6000.0, F_omega=1.0, ref_amp=0.0, ref_offset=0.0,
                          p0=sim.leak_equilibrium(light, "iso"))
    fast = fs.FastSim.load(light, fs.Config(valve="iso", n_samples=n, decimation=1)).run(p)
    assert not fast.sim_failed
    dy = np.max(np.abs(fast.y - run.x[:, 3]))
    assert dy < CONTACT_POSITION_BOUND, f"in contact: max |dy| = {dy:.3g} m"
    coarse = fs.FastSim.load(light, fs.Config(valve="iso", n_samples=n, decimation=1, contact_substeps=2)).run(p)
    m = coarse.metrics()
    assert m["sim_failure"] == 1.0 and _bits(m) & fs.SIM_FAIL_STIFF
    k = int(round(m["t_sim_fail"] / params.controller.Ts))
    assert k <= int(np.argmax(contact)) + 1  # flagged when the stop is reached, before it blows up
    assert np.max(np.abs(coarse.y[:k] - run.x[:k, 3])) < POSITION_BOUND
