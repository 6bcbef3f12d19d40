"""Property-based fuzzing of the compiled C step.

Hypothesis draws batches of records (random, extreme, NaN/Inf, denormals, and
sequences with bad samples between good ones); a small C driver replays each
batch through ``pt3sm_step``/``ism3_step``, built twice: normally and with
AddressSanitizer + UndefinedBehaviorSanitizer (any report aborts the driver).
The oracle for the status bits is written here from the parameter file's
[guard] limits, independently of the code under test, for the fields the configuration
reads (``control_law.measured_fields``): the shipped default estimates v and a (ESO on
y and the pressures), so it reads p_N, p_P, y only, and bad v or a must not raise a fault.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from codegen import build
from design import control_law as cl
from design import params

ROOT = Path(__file__).resolve().parents[1]
P = params.load()
G = P.guard
NX = len(cl.STATE_NAMES)
_I = {n: i for i, n in enumerate(cl.STATE_NAMES)}
HELD = [_I["s_mem"], _I["v1"], _I["z_prev"], _I["y_ref_prev"]]
EST = slice(_I["y_hat"], _I["dw_hat"] + 1)  # the estimator's prior: held in a fallback
READ = cl.measured_fields(P)  # indices into MEAS_NAMES the configured step reads
U_PREV, MODE = _I["u_prev"], _I["mode"]
BATCH = 1000  # records per hypothesis example
EXAMPLES = 110  # x BATCH >= 100,000 inputs per build
SANITIZE = ("-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")
FAULT_BITS = (cl.STATUS_MEAS_NONFINITE | cl.STATUS_PRESSURE_BAND | cl.STATUS_STROKE | cl.STATUS_MEAS_RANGE
              | cl.STATUS_REF_INVALID | cl.STATUS_FALLBACK)
# The wrapper's bit for a NULL argument, from the header (the generated code's own statement).
NULL_ARG = int(re.search(r"#define PT3SM_STATUS_NULL_ARG\s+UINT32_C\((0x[0-9a-f]+)\)",
                         (ROOT / "generated" / "pt3sm.h").read_text()).group(1), 16)
NAN_MEAS, NAN_REF = np.full(len(cl.MEAS_NAMES), np.nan), np.full(len(cl.REF_NAMES), np.nan)
SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
           -1.7976931348623157e308, 1e300, -1e300]


def _driver(sanitize: bool) -> Path:
    cc = "gcc"
    if shutil.which(cc) is None:
        pytest.skip("gcc not installed")
    out = ROOT / "build" / "fuzz" / ("driver_asan" if sanitize else "driver")
    out.parent.mkdir(parents=True, exist_ok=True)
    gen = ROOT / "generated"
    flags = SANITIZE if sanitize else ("-O2",)
    srcs = [ROOT / "tests" / "fuzz" / "driver.c", gen / "pt3sm.c", gen / "ism3.c"]
    build.run([cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", *flags, f"-I{gen}", *srcs, "-lm", "-o", out])
    return out


@pytest.fixture(scope="module", params=[False, True], ids=["normal", "asan-ubsan"])
def driver(request: pytest.FixtureRequest) -> Path:
    return _driver(request.param)


def replay(exe: Path, records: np.ndarray) -> np.ndarray:
    proc = subprocess.run([str(exe)], input=records.astype("<f8").tobytes(), capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()[-3000:]
    return np.frombuffer(proc.stdout, dtype="<f8").reshape(-1, 2 + NX)


def expected_faults(meas: np.ndarray, ref: np.ndarray) -> int:
    """Fault bits the guard must raise for one sample (from the [guard] table, on the fields the step reads)."""
    bits = 0
    read = {name: meas[cl.MEAS_NAMES.index(name)] for name in cl.MEAS_NAMES if cl.MEAS_NAMES.index(name) in READ}
    if not all(np.isfinite(v) for v in read.values()):
        bits |= cl.STATUS_MEAS_NONFINITE
    else:
        if not (G.p_lo <= read["p_N"] <= G.p_hi and G.p_lo <= read["p_P"] <= G.p_hi):
            bits |= cl.STATUS_PRESSURE_BAND
        if not abs(read["y"]) <= G.y_abs:
            bits |= cl.STATUS_STROKE
        if "v" in read and not (abs(read["v"]) <= G.v_abs and abs(read["a"]) <= G.a_abs):
            bits |= cl.STATUS_MEAS_RANGE
    lim = (G.y_ref_abs, G.dy_ref_abs, G.ddy_ref_abs, G.dddy_ref_abs)
    if not all(abs(r) <= m for r, m in zip(ref, lim, strict=True)):
        bits |= cl.STATUS_REF_INVALID
    if bits:
        bits |= cl.STATUS_FALLBACK
    return bits




def good_sample(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    meas = np.array([rng.uniform(1.2e5, 6.8e5), rng.uniform(1.2e5, 6.8e5), rng.uniform(-0.5, 0.5),
                     rng.uniform(-0.06, 0.06), rng.uniform(-50, 50)])
    w = 1.0
    t = rng.uniform(0, 10)
    ref = 0.04 * np.array([np.sin(w * t), w * np.cos(w * t), -(w**2) * np.sin(w * t), -(w**3) * np.cos(w * t)])
    return meas, ref


bad_value = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))


@st.composite
def batches(draw: st.DrawFn) -> np.ndarray:
    """BATCH records: init, then steps mixing good samples with corrupted fields."""
    seed = draw(st.integers(0, 2**32 - 1))
    ism = draw(st.booleans())
    n_bad = draw(st.integers(0, 40))
    corrupt = draw(st.lists(st.tuples(st.integers(1, BATCH - 1), st.integers(0, 8), bad_value),
                            min_size=n_bad, max_size=n_bad))
    t_F = draw(st.one_of(st.floats(0.05, 10.0), st.sampled_from([np.nan, np.inf, -1.0, 0.0, 100.0])))
    clamp_at = draw(st.one_of(st.none(), st.integers(1, BATCH - 1)))
    null_at = draw(st.lists(st.tuples(st.integers(1, BATCH - 1), st.sampled_from([3, 4])), max_size=5))
    rng = np.random.default_rng(seed)
    rec = np.zeros((BATCH, 11))
    for k in range(BATCH):
        meas, ref = good_sample(rng)
        rec[k] = [10 * ism + (0 if k == 0 else 1), t_F, *meas, *ref]
    # Fully random samples (uniform over huge ranges) in between as well.
    wild = rng.integers(1, BATCH, size=20)
    rec[wild, 2:] = rng.standard_normal((20, 9)) * 10.0 ** rng.integers(-3, 7, size=(20, 9))
    for k, field, value in corrupt:
        rec[k, 2 + field] = value
    for k, op in null_at:  # a NULL meas or ref pointer: a missing sample
        rec[k, 0] = 10 * ism + op
    if clamp_at is not None:  # push the sample counter to its bound: it must saturate, not overflow
        rec[clamp_at, 0] = 10 * ism + 2
        rec[clamp_at, 1] = cl.K_CLAMP - 3.0
    return rec


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.data_too_large])
@given(rec=batches())
def test_fuzz_step(driver: Path, rec: np.ndarray) -> None:
    out = replay(driver, rec)
    assert out.shape == (BATCH, 2 + NX)
    u, status, x = out[:, 0], out[:, 1].astype(np.int64), out[:, 2:]
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= P.domain.u_max)
    assert np.all(np.isfinite(x)), "controller state took a non-finite value"
    for k in range(1, BATCH):
        op = int(rec[k, 0]) % 10
        if op not in (1, 3, 4):
            continue
        # A NULL meas or ref is the missing sample the header defines: NaN in every field.
        meas, ref = (NAN_MEAS if op == 3 else rec[k, 2:7]), (NAN_REF if op == 4 else rec[k, 7:11])
        assert bool(int(status[k]) & NULL_ARG) == (op != 1), (k, op, int(status[k]))
        want = expected_faults(meas, ref)
        ism = int(rec[k, 0]) // 10 == 1
        assert int(status[k]) & FAULT_BITS == want, (k, meas, ref, int(status[k]))
        contact = want == 0 and not ism and abs(meas[3]) > P.recovery.y_contact
        assert bool(int(status[k]) & cl.STATUS_CONTACT) == contact, (k, meas, int(status[k]))
        assert x[k, MODE] in (0.0, 1.0, 2.0)
        if ism:
            assert x[k, MODE] == 0.0 and not int(status[k]) & (cl.STATUS_RECOVERY | cl.STATUS_REPLAN)
        if want:
            assert u[k] == 0.0
            prev = x[k - 1]
            np.testing.assert_array_equal(x[k, HELD], prev[HELD])  # observer and y_ref held
            np.testing.assert_array_equal(x[k, EST], prev[EST])  # the estimator's prior is held in a fallback
            assert x[k, U_PREV] == 0.0
            assert x[k, MODE] == (0.0 if ism else 2.0)  # the proposed law resumes in recovery
        assert x[k, 0] <= cl.K_CLAMP and x[k, 0] == np.floor(x[k, 0])  # an integer count
    # Recovery: every good sample after a bad one is served by the law again.
    good = [k for k in range(1, BATCH) if int(rec[k, 0]) % 10 == 1 and expected_faults(rec[k, 2:7], rec[k, 7:11]) == 0]
    assert good, "no good sample in the batch"
    assert all(int(status[k]) & cl.STATUS_FALLBACK == 0 for k in good)


def test_time_counter_clamps(driver: Path) -> None:
    rng = np.random.default_rng(3)
    rec = np.zeros((10, 11))
    for k in range(10):
        meas, ref = good_sample(rng)
        rec[k] = [0 if k == 0 else 1, 2.0, *meas, *ref]
    rec[1, :2] = [2, cl.K_CLAMP - 3.0]
    out = replay(driver, rec)
    t = out[:, 2]
    assert t[-1] == cl.K_CLAMP
    assert int(out[-1, 1]) & cl.STATUS_TIME_CLAMP


def test_unread_fields_raise_no_fault(driver: Path) -> None:
    # Good p_N, p_P, y with NaN, Inf, huge or denormal v and a: the default config does not read them,
    # so no fault bit, no fallback, a finite u, and the very same output as with v = a = 0 (bit for bit).
    rng = np.random.default_rng(9)
    junk = [np.nan, np.inf, -np.inf, 1e300, -1.7976931348623157e308, 5e-324, 6.0, -3000.0]
    for ism in (0, 1):
        rec = np.zeros((200, 11))
        for k in range(200):
            meas, ref = good_sample(rng)
            rec[k] = [10 * ism + (0 if k == 0 else 1), 1.0, *meas, *ref]
        clean = rec.copy()
        clean[:, 2 + cl.MEAS_NAMES.index("v")] = clean[:, 2 + cl.MEAS_NAMES.index("a")] = 0.0
        rec[:, 2 + cl.MEAS_NAMES.index("v")] = [junk[k % len(junk)] for k in range(200)]
        rec[:, 2 + cl.MEAS_NAMES.index("a")] = [junk[(3 * k + 1) % len(junk)] for k in range(200)]
        assert all(expected_faults(r[2:7], r[7:11]) == 0 for r in rec)  # the oracle agrees: nothing read is bad
        out, ref_out = replay(driver, rec), replay(driver, clean)
        status = out[:, 1].astype(np.int64)
        assert np.all(status & FAULT_BITS == 0), sorted(set(status.tolist()))
        assert np.all(np.isfinite(out[:, 0])) and np.all(np.abs(out[:, 0]) <= P.domain.u_max)
        assert np.all(np.isfinite(out[:, 2:]))
        np.testing.assert_array_equal(out, ref_out)
