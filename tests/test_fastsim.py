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
from harness.fastsim import accuracy

# Position agreement with the reference (CVODES, RTOL 1e-10) for the continuous 'proposed' controller
# [m]: the requirement is 1 um, and the default sub-steps are the cheapest count that keeps a factor
# accuracy.MARGIN = 2 below it on every paper experiment (harness.fastsim.accuracy, `python -m
# harness.bench_sim`). Measured (4 s, poly and iso valve, sine and constant): 1 sub-step 6.6e-10 m,
# 2 sub-steps 5.4e-10 m, 4 sub-steps 5.4e-10 m (the reference's own floor).
POSITION_BOUND = accuracy.POSITION_SPEC
# 'ism' switches u by 2 K_ism / Phi ~ 4 V on sign(s_ism): a 1e-9 m/s^2 difference in s_ism flips a
# decision, after which the two runs are different trajectories of a discontinuous system (measured:
# up to 4 cm apart after 5 s, whatever the sub-step). So the bound holds only up to the first sample
# where the runs' u differ by more than accuracy.SWITCH_TOL, or the first end-stop contact (stiff: the
# fixed step does not resolve it), whichever is first (accuracy.agreement_window); that window must be
# at least ISM_MIN_WINDOW.
ISM_MIN_WINDOW = 0.3  # s
DURATION = accuracy.DURATION  # s
ISM_DURATION = accuracy.ISM_DURATION  # s: the agreement window ends near 1 s
# Bench sensors (noise, 1 um quantisation, offsets, delay), the same noise stream in both simulators:
# equal until a quantisation decision flips (the two y differ by ~1e-10 m, so a flip needs a sample
# within that of a rounding boundary). Measured (seed 7, default estimator 'eso'): with the first bench
# design no flip in 3 s (|dy| <= 3.1e-11 m); with the tuned design (w = 12, k2 = 1500) the delay-0 case
# first flips at 0.33 s. When is chance (about |dy| / y_quant per sample); the test checks that the flip
# is explained by the position difference alone.
BENCH_DURATION = 3.0  # s
BENCH_MIN_WINDOW = 0.05  # s: the runs are compared over at least 50 samples before a flip
BENCH_PRESSURE_BOUND = 1e-2  # Pa: measured pressures agree to (the plant difference) 3e-4 Pa
# End-stop contact (stop spring 1e7 N/m switched on at |y| = y_stop, a discontinuity of the rhs) with
# the 16-step contact integrator: measured 2.7e-7 m against CVODES over 0.45 s of contact (8 steps:
# 7.4e-6 m with the tuned controller, at the first contact sample).
CONTACT_POSITION_BOUND = 5e-6  # m
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def params():
    return load()


_pair = accuracy.reference_pair  # the reference run and the fast run, with the same sensors (and noise stream)
CASES = [(e.kind, e.valve, e.reference) for e in accuracy.PAPER_EXPERIMENTS if e.kind == "proposed"]


@pytest.mark.parametrize(("kind", "valve", "refname"), CASES)
def test_proposed_matches_reference(params, kind: str, valve: str, refname: str) -> None:
    ref = sim.SINE if refname == "sine" else sim.CONSTANT
    run, fast = _pair(params, kind, valve, ref, DURATION)
    assert fast.rec.shape == (len(run.t), len(fs.rec_names()))
    np.testing.assert_allclose(fast.t, run.t, atol=1e-12)
    dy = np.max(np.abs(fast.y - run.x[:, 3]))
    assert dy < POSITION_BOUND, f"{kind}/{valve}/{refname}: max |y_fast - y_ref| = {dy:.3g} m"
    # the margin the default sub-steps were chosen with (re-measure with `python -m harness.bench_sim`)
    assert dy <= POSITION_BOUND / accuracy.MARGIN, f"{kind}/{valve}/{refname}: {dy:.3g} m at {fs.DEFAULT_SUBSTEPS}"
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
    k_end = accuracy.agreement_window(params, run, fast)
    assert k_end * params.controller.Ts >= ISM_MIN_WINDOW, f"ism diverged at t = {k_end * 1e-3:.3f} s"
    dy = np.max(np.abs(fast.y[:k_end] - run.x[:k_end, 3]))
    assert dy < POSITION_BOUND, f"ism/{refname}: max |dy| = {dy:.3g} m on [0, {k_end * 1e-3:.3f}) s"


def test_harness_noise_is_the_sensors_stream() -> None:
    """fs.harness_noise reproduces what Sensors(kind='bench', seed=s) adds, bit for bit."""
    n, seed, y_noise, p_noise = 400, 123, 0.7e-6, 650.0
    sensors = sim.Sensors(kind="bench", y_noise=y_noise, p_noise=p_noise, seed=seed)
    x = np.array([4e5, 5e5, 0.01, 0.02])
    drawn = np.array([sensors.measure(x, 0.0) for _ in range(n)])
    noise = fs.harness_noise(n, seed, y_noise, p_noise)
    assert noise.shape == (n, len(fs.NOISE_NAMES))
    np.testing.assert_array_equal(drawn[:, 3], x[3] + noise[:, 0])
    np.testing.assert_array_equal(drawn[:, 0], x[0] + noise[:, 1])
    np.testing.assert_array_equal(drawn[:, 1], x[1] + noise[:, 2])
    assert np.isnan(drawn[:, 2]).all() and np.isnan(drawn[:, 4]).all()
    assert not np.array_equal(noise, fs.harness_noise(n, seed + 1, y_noise, p_noise))


BENCH_CASES = [  # (delay, noise scale, pressure offset [Pa])
    (0, 1.0, 0.0),
    (1, 2.0, 1500.0),
]


@pytest.mark.parametrize(("delay", "scale", "p_offset"), BENCH_CASES)
def test_bench_sensors_match_reference(params, delay: int, scale: float, p_offset: float) -> None:
    """Matched plant (poly valve, Table I), default controller and estimator, Sensors.bench with the
    same noise stream: the fast simulator reads what the reference reads and the positions agree
    within POSITION_BOUND until a quantisation decision flips (which must not come before
    BENCH_MIN_WINDOW)."""
    assert params.estimator.kind != "measured"  # bench sensors have no v or a
    Ts = params.controller.Ts
    n = int(round(BENCH_DURATION / Ts))
    sensors = sim.Sensors.bench(params, scale=scale, seed=7, delay=delay, p_offset=p_offset)
    assert sensors.y_quant > 0 and sensors.y_noise > 0 and sensors.p_noise > 0
    run, fast = _pair(params, "proposed", "poly", sim.SINE, BENCH_DURATION, sensors=sensors)
    m = {name: fast.r("m_" + name) for name in control_law.MEAS_NAMES}
    assert np.isnan(m["v"]).all() and np.isnan(m["a"]).all()  # no velocity or acceleration sensor
    assert np.isnan(run.meas[:, 2]).all() and np.isnan(run.meas[:, 4]).all()
    iy = control_law.MEAS_NAMES.index("y")
    flip = np.abs(m["y"] - run.meas[:, iy]) > 0.5 * sensors.y_quant
    k_end = int(np.argmax(flip)) if flip.any() else n
    window = k_end * Ts
    assert window >= BENCH_MIN_WINDOW, f"delay {delay}: quantised y differs from t = {window:.3f} s"
    np.testing.assert_array_equal(m["y"][:k_end], run.meas[:k_end, iy])  # same quantisation decisions
    for i in (0, 1):
        dp = np.max(np.abs(m[control_law.MEAS_NAMES[i]][:k_end] - run.meas[:k_end, i]))
        assert dp < BENCH_PRESSURE_BOUND, f"{control_law.MEAS_NAMES[i]}: {dp:.3g} Pa"
    dy = np.max(np.abs(fast.y[:k_end] - run.x[:k_end, 3]))
    assert dy < POSITION_BOUND, f"bench, delay {delay}: max |dy| = {dy:.3g} m on [0, {window:.3f}) s"
    if k_end < n:
        # The flip is explained by the two positions alone: at the sensor sample that flipped, the
        # reference's unquantised reading lies within their difference of a quantisation boundary.
        # (How soon that happens is chance: about |dy| / y_quant per sample.)
        ks = max(k_end - delay, 0)
        noise_y = fs.harness_noise(n, 7, sensors.y_noise, sensors.p_noise)[ks, 0]
        pre = (run.x[ks, 3] + noise_y) / sensors.y_quant
        to_boundary = abs(abs(pre - np.floor(pre)) - 0.5) * sensors.y_quant
        assert to_boundary <= abs(fast.y[ks] - run.x[ks, 3]) + 1e-15, (to_boundary, fast.y[ks] - run.x[ks, 3])
    assert not fast.sim_failed


def test_delay_line_reads_the_sample_of_k_minus_delay(params) -> None:
    """The controller at sample k reads the sensor sample of k - delay (the first one until then),
    checked on the fast run's own records: bench (quantised y, offset pressures) and ideal sensors."""
    Ts = params.controller.Ts
    n = int(round(BENCH_DURATION / Ts))
    sensors = sim.Sensors.bench(params, scale=1.0, seed=3, delay=1, p_offset=2000.0)
    kw, noise = fs.sensor_inputs(sensors, n)
    fsim = fs.FastSim.load(params, fs.Config(sensors="bench", valve="poly", n_samples=n, decimation=1))
    p0 = sim.leak_equilibrium(params, "poly")
    r = fsim.run(fs.default_inputs(params, p0=p0, **kw), noise)
    q, off = sensors.y_quant, sensors.p_offset
    y_s = q * np.round((r.y + noise[:, 0]) / q)  # the sensor samples
    pN_s, pP_s = r.r("p_N") + noise[:, 1] - off, r.r("p_P") + noise[:, 2] + off
    for name, sample in (("y", y_s), ("p_N", pN_s), ("p_P", pP_s)):
        got = r.r("m_" + name)
        np.testing.assert_allclose(got[1:], sample[:-1], rtol=0, atol=1e-9 if name != "y" else 0.0, err_msg=name)
        assert got[0] == pytest.approx(sample[0], abs=1e-9), name  # the first sample, repeated
    r0 = fsim.run(fs.default_inputs(params, p0=p0, **{**kw, "delay": 0}), noise)
    np.testing.assert_array_equal(r0.r("m_y"), q * np.round((r0.y + noise[:, 0]) / q))
    assert not np.array_equal(r0.y, r.y)  # the delay changes the closed loop
    n_ideal = int(round(DURATION / Ts))  # the library of test_proposed_matches_reference
    ideal = fs.FastSim.load(params, fs.Config(sensors="ideal", valve="poly", n_samples=n_ideal, decimation=1))
    ri = ideal.run(fs.default_inputs(params, p0=p0, delay=1))
    for name in ("p_N", "p_P", "v", "y"):
        got = ri.r("m_" + name)
        np.testing.assert_array_equal(got[1:], ri.r(name)[:-1], err_msg=name)
        assert got[0] == ri.r(name)[0]
    with pytest.raises(ValueError, match="delay"):
        fsim.run(fs.default_inputs(params, delay=2), noise)  # beyond Config.max_delay = 1
    with pytest.raises(ValueError, match="delay"):
        fsim.run(fs.default_inputs(params, delay=0.5), noise)


def test_sensor_kinds_are_those_of_the_reference(params) -> None:
    assert fs.SENSOR_KINDS == sim.SENSOR_KINDS
    for old in ("noisy", "levant"):
        with pytest.raises(ValueError, match="sensors"):
            fs.Config(sensors=old)
    measured = dataclasses.replace(params, estimator=dataclasses.replace(params.estimator, kind="measured"))
    with pytest.raises(ValueError, match="measured"):
        fs.build(measured, fs.Config(sensors="bench", n_samples=10, decimation=1))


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
    """The compiled source's fmax/fmin helpers are byte-for-byte what CasADi emits for the controller; no
    flag that changes floating-point semantics. The default build binds the libm names to INLINE_MINMAX
    (tested below against libm), the other build calls libm. The shipped kernels (codegen.emit) write the
    same result inline: tests/test_emit.py holds them bit for bit against CasADi's C with libm."""
    cfg = fs.Config(n_samples=2000, decimation=10)
    lib = fs.compile_library(params, cfg)
    src = (lib.parent / "fastsim_run.c").read_text()
    cg = ca.CodeGenerator("ctrl.c", {"with_header": False})
    cg.add(control_law.build(params, "proposed").step)
    cg.generate(str(tmp_path) + "/")
    emitted = (tmp_path / "ctrl.c").read_text()
    for name, libm in (("fmax", "return fmax(x, y);"), ("fmin", "return fmin(x, y);")):
        body = _c_helper(src, name)
        assert libm in body
        assert body == _c_helper(emitted, name)
    assert src.count("x != x") == 0  # the old NaN-propagating patch
    assert src.startswith("/* harness.fastsim") and fs.cache.INLINE_MINMAX in src
    flags = " ".join(fs.DEFAULT_FLAGS)
    for bad in ("-ffast-math", "-ffinite-math-only", "-Ofast", "-std=c89", "-ansi"):
        assert bad not in flags  # c89 would select CasADi's pre-C99 branch (x > y ? x : y)
    if shutil.which("nm"):
        def libm_calls(path: Path) -> set[str]:
            out = subprocess.run(["nm", "-D", "--undefined-only", str(path)], capture_output=True, text=True,
                                 check=True).stdout.split()
            return {u.split("@")[0] for u in out} & {"fmax", "fmin"}

        assert libm_calls(lib) == set()
        assert libm_calls(fs.compile_library(params, cfg, inline_minmax=False)) == {"fmax", "fmin"}


MINMAX_CHECK = r"""
#include <stdio.h>
#include <string.h>
#include <stdint.h>
static uint64_t bits(double v) { uint64_t b; memcpy(&b, &v, 8); return b; }
int main(void) {
    double v[] = {0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-310, 2.2250738585072014e-308, 1.7976931348623157e308,
                  -1.7976931348623157e308, INFINITY, -INFINITY, NAN, -NAN, 2.5, 2.5000000000000004};
    double (*volatile lmin)(double, double) = LIBM_FMIN;  /* the library's functions, not the macros */
    double (*volatile lmax)(double, double) = LIBM_FMAX;
    int n = (int)(sizeof v / sizeof v[0]), bad = 0, i, j;
    for (i = 0; i < n; ++i) for (j = 0; j < n; ++j) {
        int both_nan = v[i] != v[i] && v[j] != v[j];  /* any NaN is right; payloads may differ */
        if (!both_nan && bits(lmin(v[i], v[j])) != bits(fastsim_fmin(v[i], v[j]))) bad++;
        if (!both_nan && bits(lmax(v[i], v[j])) != bits(fastsim_fmax(v[i], v[j]))) bad++;
    }
    printf("%d %d\n", bad, 2 * n * n);
    return 0;
}
"""


def test_inline_minmax_is_this_libms_fmin_fmax_bit_for_bit(tmp_path) -> None:
    # Reference: this machine's libm, called through function pointers taken before the macros exist.
    src = tmp_path / "minmax.c"
    src.write_text("#include <math.h>\nstatic double (*const LIBM_FMIN)(double, double) = fmin;\n"
                   "static double (*const LIBM_FMAX)(double, double) = fmax;\n" + fs.cache.INLINE_MINMAX
                   + MINMAX_CHECK)
    exe = tmp_path / "minmax"
    subprocess.run(["gcc", "-std=c99", *fs.DEFAULT_FLAGS, str(src), "-lm", "-o", str(exe)], check=True)
    bad, total = (int(v) for v in subprocess.run([str(exe)], capture_output=True, text=True,
                                                   check=True).stdout.split())
    assert total == 2 * 16 * 16 and bad == 0


def test_inline_minmax_leaves_every_record_bit_for_bit(params) -> None:
    # Bench sensors and the ISO valve: saturation-free paper run, both builds of the same source.
    cfg = fs.Config(kind="proposed", valve="iso", sensors="bench", n_samples=3000, decimation=1)
    kw, noise = fs.sensor_inputs(sim.Sensors.bench(params, seed=3), cfg.n_samples)
    p = fs.default_inputs(params, t_F=2.0, **kw)
    runs = [fs.FastSim(fs.compile_library(params, cfg, inline_minmax=flag)).run(p, noise) for flag in (True, False)]
    assert np.array_equal(runs[0].rec.view(np.uint64), runs[1].rec.view(np.uint64))
    assert np.array_equal(runs[0].final.view(np.uint64), runs[1].final.view(np.uint64))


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
    # A controller that lets the 6 kN push drive the carriage onto the stop (contact from ~0.15 s): the gains of
    # softer gains (w = 12, k1 = 300, k2 = 1500, q_w = 1e5); the file's design holds it off the stop.
    soft = dataclasses.replace(params.controller, Q_diag=(12.0**6, 12.0**4, 12.0**2), k1=300.0, k2=1500.0)
    light = dataclasses.replace(params, plant=dataclasses.replace(params.plant, M=0.8 * params.plant.M),
                                controller=soft, estimator=dataclasses.replace(params.estimator, q_w=1.0e5))
    duration = 0.6
    ref = sim.Reference(0.0, 1.0, 0.0)
    run = sim.simulate(light, sim.SymbolicController("proposed", params=light), t_F=2.0, duration=duration,
                       reference=ref, force=sim.Force(6000.0, 1.0), valve="iso")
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


def test_decimated_records_are_every_kth_sample_bit_for_bit(params) -> None:
    # A block runs its first sample with the record and the others without it (model.build): the kept
    # records and the final state must be exactly those of the undecimated run.
    kw, noise = fs.sensor_inputs(sim.Sensors.bench(params, seed=5), 1500)
    p = fs.default_inputs(params, t_F=1.0, **kw)
    full, dec = (fs.FastSim.load(params, fs.Config(sensors="bench", n_samples=1500, decimation=d)).run(p, noise)
                 for d in (1, 5))
    assert dec.rec.shape[0] == 300
    assert np.array_equal(dec.rec.view(np.uint64), full.rec[::5].view(np.uint64))
    assert np.array_equal(dec.final.view(np.uint64), full.final.view(np.uint64))


# --- Seal friction in the truth (tests/test_friction_truth.py compares the runs with CVODES) -----------

FRICTION_CASES = [  # b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s]
    (50.0, 0.0, 0.0, 0.01, 2e-3),
    (50.0, 20.0, 20.0, 0.01, 2e-3),
    (50.0, 50.0, 70.0, 0.01, 2e-3),
    (65.0, 80.0, 130.0, 2e-3, 1e-3),
    (40.0, 60.0, 30.0, 5e-3, 3e-3),  # F_s < F_c: the Stribeck term rises with |v|
]


@pytest.mark.parametrize(("b_v", "F_c", "F_s", "v_s", "v_w"), FRICTION_CASES)
def test_friction_slope_bounds_the_static_map(b_v: float, F_c: float, F_s: float, v_s: float, v_w: float) -> None:
    """simfail.friction_slope bounds |dF_f/dv| of design.plant.friction_force over every velocity; when
    F_s >= F_c the steepest slope is b_v + F_s / v_w, at v = 0."""
    from design.plant import friction_force

    v = ca.SX.sym("v")
    dF = ca.Function("dF", [v], [ca.jacobian(friction_force(v, b_v, F_c, F_s, v_s, v_w), v)])
    grid = np.concatenate([-np.logspace(-7, 0, 3000)[::-1], [0.0], np.logspace(-7, 0, 3000)])
    slope = np.abs(np.asarray(dF(grid.reshape(1, -1))).ravel())
    P = {"b_v": b_v, "F_c": F_c, "F_s": F_s, "v_s": v_s, "v_w": v_w, "M": 3.4}
    bound = float(ca.evalf(fs.friction_slope(P)))
    assert slope.max() <= bound * (1 + 1e-12)
    assert bound == pytest.approx(b_v + max(F_c, F_s) / v_w + fs.simfail.STRIBECK_SLOPE * abs(F_s - F_c) / v_s,
                                  rel=1e-12)
    if F_s >= F_c:
        assert slope.max() == pytest.approx(b_v + F_s / v_w, rel=1e-9)
        assert float(dF(0.0)) == pytest.approx(b_v + F_s / v_w, rel=1e-12)
    assert float(ca.evalf(fs.friction_rate(P))) == pytest.approx((bound - b_v) / 3.4, rel=1e-12)


def test_substep_level_follows_the_friction_slope(params) -> None:
    """The sample's RK4 count: 1 off the stops and 16 near one without seal friction (the counts of
    before), the smallest level with h x friction_rate <= FRICTION_H_RATE with it."""
    from harness.fastsim.model import _substep_level

    cfg = fs.Config()
    assert fs.substep_levels(cfg) == (1, 2, 4, 8, 16, 32, 64)
    Ts = params.controller.Ts
    levels = fs.substep_levels(cfg)
    base = {"M": params.plant.M, "b_v": params.plant.b_v, "v_s": 0.01, "v_w": 2e-3, "sigma0": 0.0, "sigma1": 0.0}
    for (F_c, F_s), near, expect in [((0.0, 0.0), 0.0, 1), ((0.0, 0.0), 1.0, 16), ((20.0, 20.0), 0.0, 2),
                                     ((50.0, 70.0), 0.0, 8), ((50.0, 70.0), 1.0, 16)]:
        P = {**base, "F_c": F_c, "F_s": F_s}
        index, h = (float(ca.evalf(e)) for e in _substep_level(params, cfg, P, ca.SX(near), 0.05))
        assert levels[int(index)] == expect and h == Ts / expect, (F_c, F_s, near)
        rate = float(ca.evalf(fs.friction_rate(P)))
        assert h * rate <= fs.FRICTION_H_RATE
    # A LuGre truth: the LuGre integrators (indices after the static ones), more sub-steps the faster it slides.
    P = {**base, "F_c": 10.0, "F_s": 20.0, "sigma0": 1e6, "sigma1": 2000.0}
    counts = []
    for v in (0.0, 0.05, 0.2):
        index, h = (float(ca.evalf(e)) for e in _substep_level(params, cfg, P, ca.SX(0.0), v))
        assert index >= len(levels) and h == Ts / levels[int(index) - len(levels)]
        assert h * float(ca.evalf(fs.lugre_rate(P, ca.SX(2 * v + fs.LUGRE_V_MARGIN)))) <= fs.FRICTION_H_RATE
        counts.append(levels[int(index) - len(levels)])
    assert counts == sorted(counts) and counts[-1] > counts[0], counts


def test_friction_beyond_max_substeps_is_a_simulator_failure(params) -> None:
    """A friction slope no level resolves (130 N over v_w = 0.1 mm/s: 192 sub-steps) fails at t = 0 with
    its own reason, not as a blown-up or silently inaccurate run; the campaign's steepest corner runs."""
    sim_ = fs.FastSim.load(params, fs.Config(n_samples=2000, decimation=10))  # max_substeps 64
    m = sim_.run(fs.default_inputs(params, F_c=80.0, F_s=130.0, v_w=1e-4)).metrics()
    assert m["sim_failure"] == 1.0 and _bits(m) & fs.SIM_FAIL_FRICTION and m["t_sim_fail"] == 0.0
    assert "friction too steep for max_substeps" in fs.describe_sim_fail(m["sim_fail_bits"])
    assert np.isnan(m["max_sigma_after_tF"])
    ok = sim_.run(fs.default_inputs(params, t_F=1.0, F_c=80.0, F_s=130.0, v_s=2e-3, v_w=1e-3)).metrics()
    assert ok["sim_failure"] == 0.0 and np.isfinite(ok["max_sigma_after_tF"])
