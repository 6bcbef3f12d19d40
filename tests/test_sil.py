"""Lockstep SIL: the compiled C controllers (ctypes) against the CasADi Functions they came from."""

from __future__ import annotations

import ctypes
import dataclasses
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from codegen import build
from codegen.__main__ import stale_diff
from codegen.generate import GENERATED, TARGETS, render
from design import control_law as cl
from design import params
from harness import simulate as sim
from harness.sil import CController, SymbolicController

# The C kernel and the CasADi SX virtual machine execute the same IEEE-754 operations in
# the same order (no -ffast-math, no FMA contraction under -std=c99), so they agree to
# the last bit; 1e-12 leaves room only for a one-ulp libm difference (sqrt/pow), far below
# anything that would be a real discrepancy. Used for u, every diag entry and the state.
RTOL = 1e-12

P = params.load()
CP, DOM = P.controller, P.domain
KINDS = ("proposed", "ism")
IDX = {n: i for i, n in enumerate(cl.STATE_NAMES)}
EST = slice(IDX["y_hat"], IDX["dw_hat"] + 1)  # the estimator's prior (design.estimator)
STATUS = cl.DIAG_NAMES.index("status")


def _bit(diag: np.ndarray, bit: int) -> bool:
    return bool(int(diag[STATUS]) & bit)


@pytest.fixture(scope="module", autouse=True)
def generated_is_fresh() -> None:
    if stale_diff(render(P), GENERATED):
        pytest.fail("generated/ is stale against design/: run `make codegen` (tests/test_codegen.py shows the diff)",
                    pytrace=False)


@pytest.fixture(params=build.COMPILERS)
def cc(request: pytest.FixtureRequest) -> str:
    if request.param not in build.available_compilers():
        pytest.skip(f"{request.param} not installed (CI installs gcc and clang with apt)")
    return str(request.param)


@pytest.fixture(params=KINDS)
def pair(request: pytest.FixtureRequest, cc: str) -> tuple[CController, SymbolicController]:
    c, s = CController(request.param, cc=cc), SymbolicController(request.param, params=P)
    # An initialised state, so tests may then overwrite x (the C refuses a state init did not accept).
    m0, r0 = np.array([DOM.p_min, DOM.p_max, 0.0, 0.0, 0.0]), np.zeros(len(cl.REF_NAMES))
    assert c.init(CP.t_F, m0, r0) == s.init(CP.t_F, m0, r0) == 0
    return c, s


def close(c: np.ndarray | float, s: np.ndarray | float, what: str) -> None:
    np.testing.assert_allclose(c, s, rtol=RTOL, atol=0, err_msg=what)


def lockstep(c: CController, s: SymbolicController, seq: Iterator[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """Step both on the same inputs, comparing u, diag and the next state at every sample."""
    diags = []
    for k, (meas, ref) in enumerate(seq):
        uc, dc = c.step(meas, ref)
        us, ds = s.step(meas, ref)
        close(uc, us, f"u at sample {k}")
        close(dc, ds, f"diag at sample {k} ({cl.DIAG_NAMES})")
        close(c.x, s.x, f"state after sample {k} ({cl.STATE_NAMES})")
        assert isinstance(uc, float) and dc.shape == (len(cl.DIAG_NAMES),)
        diags.append(dc)
    return diags


def random_meas(rng: np.random.Generator) -> np.ndarray:
    """A point of the operating domain: 1..7 bar, |y| < 72 mm, |v| < 1 m/s, |a| < 50 m/s^2."""
    return np.array([rng.uniform(DOM.p_min, DOM.p_max), rng.uniform(DOM.p_min, DOM.p_max),
                     rng.uniform(-DOM.v_max, DOM.v_max), rng.uniform(-DOM.y_max, DOM.y_max), rng.uniform(-50, 50)])


def random_ref(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.5, 0.5), rng.uniform(-5, 5), rng.uniform(-50, 50)])


def sine_ref(t: float, amp: float = 0.04) -> np.ndarray:
    return amp * np.array([np.sin(t), np.cos(t), -np.sin(t), -np.cos(t)])


def test_init_matches_and_clamps_t_F(pair: tuple[CController, SymbolicController]) -> None:
    c, s = pair
    rng = np.random.default_rng(1)
    clamped = 0
    for t_F in [*rng.uniform(0.5 * CP.t_F_min, 1.5 * CP.t_F_max, 40), CP.t_F_min, CP.t_F_max, 0.0, -1.0]:
        meas, ref = random_meas(rng), random_ref(rng)
        st_c, st_s = c.init(t_F, meas, ref), s.init(t_F, meas, ref)
        assert st_c == st_s
        close(c.x, s.x, f"state after init(t_F = {t_F})")
        out_of_range = not CP.t_F_min <= t_F <= CP.t_F_max
        assert bool(st_c & cl.STATUS_TF_CLAMP) == out_of_range
        clamped += out_of_range
        # N_F is the plan's horizon in samples, round(t_F / Ts) of the clamped t_F: an integer.
        n_f = c.x[IDX["N_F"]]
        assert round(CP.t_F_min / CP.Ts) <= n_f <= round(CP.t_F_max / CP.Ts) and n_f == np.floor(n_f)
    assert clamped >= 3


def test_trajectory_across_t_F_with_both_signs_and_saturation(pair: tuple[CController, SymbolicController]) -> None:
    c, s = pair
    t_F = 0.05  # t_F_min: the nominal term switches off after 50 samples
    Ts, n = CP.Ts, 250

    def seq() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for k in range(n):
            t = k * Ts
            # A far start (60 mm error) saturates; the chamber pressures swing so u changes sign.
            y = 0.06 * np.cos(20 * t)
            meas = np.array([4e5 + 2.5e5 * np.sin(30 * t), 4e5 - 2.5e5 * np.sin(30 * t), -1.2 * np.sin(20 * t),
                             y, -24 * np.cos(20 * t)])
            yield meas, sine_ref(t)

    first = next(seq())
    assert c.init(t_F, *first) == s.init(t_F, *first)
    diags = np.array(lockstep(c, s, seq()))
    off = np.array([_bit(d, cl.STATUS_NOMINAL_OFF) for d in diags])
    rec = np.array([_bit(d, cl.STATUS_RECOVERY) for d in diags])
    assert not any(_bit(d, cl.STATUS_REPLAN) for d in diags)  # far from the reference throughout
    # delta is applied on samples k < t_F / Ts, unless the recovery law has the loop (proposed,
    # entered at the first saturated sample).
    by_time = np.arange(n) >= round(t_F / Ts)
    np.testing.assert_array_equal(off, by_time | rec)
    assert rec.any() == (c.kind == "proposed")
    if rec.any():  # entered at the first saturated sample's successor, and kept (never in the exit box)
        sat = np.array([_bit(d, cl.STATUS_SATURATED) for d in diags])
        k_rec = int(np.argmax(rec))
        assert k_rec == int(np.argmax(sat)) + 1 and rec[k_rec:].all()
    u = np.array([d[cl.DIAG_NAMES.index("u_raw")] for d in diags])
    assert (u > 0).any() and (u < 0).any(), "both signs of u"
    assert any(_bit(d, cl.STATUS_SATURATED) for d in diags), "saturation"
    if P.estimator.kind != "measured":  # the default: x_s comes from the estimator, not from meas v, a
        seq_in = list(seq())
        v_meas = np.array([m[2] - r[1] for m, r in seq_in])
        dsigma = diags[:, cl.DIAG_NAMES.index("dsigma")]
        assert np.all(np.isfinite(c.x[EST])) and np.any(c.x[EST] != 0.0)
        assert np.abs(dsigma - v_meas).max() > 1e-3  # the measured v (not read) is not what the law used


@pytest.fixture(scope="module")
def bench_run() -> sim.Run:
    """A closed loop of the default (symbolic) controller on the bench's sensors: its inputs, to replay."""
    assert P.estimator.kind != "measured"
    return sim.simulate(P, SymbolicController("proposed", params=P), t_F=BENCH_TF, duration=0.6,
                        force=sim.PAPER_FORCE, sensors=sim.Sensors.bench(P, seed=1))


BENCH_TF = 1.0  # s


def test_bench_closed_loop_in_lockstep(pair: tuple[CController, SymbolicController], bench_run: sim.Run) -> None:
    # The shipped default runs its estimator on what the bench gives: y and the pressures (noisy,
    # quantised), v and a NaN. Replayed sample by sample, the C follows the CasADi step bit for bit.
    c, s = pair
    seq = list(zip(bench_run.meas, bench_run.ref, strict=True))
    assert np.all(np.isnan(bench_run.meas[:, 2])) and np.all(np.isnan(bench_run.meas[:, 4]))
    assert c.init(BENCH_TF, *seq[0]) == s.init(BENCH_TF, *seq[0]) == 0  # NaN v, a: not read, no fault
    close(c.x, s.x, "state after init")
    diags = np.array(lockstep(c, s, iter(seq)))
    assert not np.any(diags[:, STATUS].astype(int) & cl.FAULT_MASK)
    x_est = diags[:, :3] + bench_run.ref[:, :3]  # the estimate of [y, v, a] the law used: x_s + y_ref
    assert np.all(np.isfinite(x_est))
    if c.kind == "proposed":
        # The replay is the recorded loop itself, so the estimator ran on it: its y and v follow the
        # truth (measured: 4.9 um and 2.1 mm/s at worst; sensor noise 0.5 um rms, 1 um quantisation).
        np.testing.assert_allclose(diags, bench_run.diag, rtol=RTOL, atol=0)
        assert np.abs(x_est[:, 0] - bench_run.x[:, 3]).max() < 20e-6
        assert np.abs(x_est[:, 1] - bench_run.x[:, 2]).max() < 5e-3
        assert np.abs(bench_run.x[:, 2]).max() > 0.02  # the carriage moves: v_hat is not trivially 0


def test_random_states_and_domain_points(pair: tuple[CController, SymbolicController]) -> None:
    c, s = pair
    rng = np.random.default_rng(2)
    spans = {"k": 3000.0, "delta_1": 2.0, "delta_2": 2.0, "delta_3": 2.0, "s_mem": 50.0, "v1": 2000.0,
             "u_prev": DOM.u_max, "z_prev": 2000.0}  # other (new) states: +-1
    seen = {"u>0": 0, "u<0": 0, "saturated": 0, "nominal on": 0, "nominal off": 0}
    for _ in range(150):
        x = np.array([rng.uniform(-spans.get(n, 1.0), spans.get(n, 1.0)) for n in cl.STATE_NAMES])
        x[IDX["k"]] = float(rng.integers(0, 3000))
        x[IDX["N_F"]] = float(rng.integers(round(CP.t_F_min / CP.Ts), round(CP.t_F_max / CP.Ts / 4)))
        x[IDX["mode"]] = float(rng.integers(0, 3))
        c.x, s.x = x, x
        for d in lockstep(c, s, ((random_meas(rng), random_ref(rng)) for _ in range(3))):
            u = d[cl.DIAG_NAMES.index("u_raw")]
            seen["u>0"] += u > 0
            seen["u<0"] += u < 0
            seen["saturated"] += _bit(d, cl.STATUS_SATURATED)
            seen["nominal off"] += _bit(d, cl.STATUS_NOMINAL_OFF)
            seen["nominal on"] += not _bit(d, cl.STATUS_NOMINAL_OFF)
    assert all(v > 0 for v in seen.values()), seen


def test_recovery_branches_in_lockstep(pair: tuple[CController, SymbolicController]) -> None:
    # States in each mode with measurements in the exit box, on the end-stop band or far
    # off: the C takes the same mode branches (re-plan, contact freeze, observer restart).
    c, s = pair
    rng = np.random.default_rng(11)
    rp = P.recovery
    box = np.array([rp.exit_sigma, rp.exit_dsigma, rp.exit_ddsigma])
    seen = {"recovery": 0, "replan": 0, "contact": 0}
    for i in range(120):
        ref = random_ref(rng) * 0.5
        where = i % 3
        xs = rng.uniform(-0.9, 0.9, 3) * box * (1.0 if where == 0 else 50.0)
        meas = random_meas(rng)
        meas[2], meas[3], meas[4] = ref[1] + xs[1], ref[0] + xs[0], ref[2] + xs[2]
        if where == 2:
            meas[3] = np.sign(rng.standard_normal()) * rng.uniform(P.recovery.y_contact, P.guard.y_abs)
        x = np.zeros(len(cl.STATE_NAMES))
        x[IDX["k"]], x[IDX["N_F"]] = float(rng.integers(0, 3000)), float(rng.integers(round(CP.t_F_min / CP.Ts), 3000))
        x[IDX["v1"]] = x[IDX["z_prev"]] = rng.uniform(-3000.0, 3000.0)
        x[IDX["s_mem"]] = meas[4]  # on the sliding set (e = 0)
        if P.estimator.kind != "measured":
            # The default's ESO reads y only: a prior at the true y, v, a (no innovation) makes the
            # estimate, and so x_s, what the measurement above describes; v and a are then not read.
            x[EST] = [meas[3], meas[2], meas[4], 0.0, 0.0]
            meas[2] = meas[4] = np.nan
        x[IDX["y_ref_prev"]] = ref[0] - CP.Ts * ref[1]
        x[IDX["mode"]] = float(rng.integers(0, 3))
        c.x, s.x = x, x
        for d in lockstep(c, s, iter([(meas, ref), (meas, ref)])):
            seen["recovery"] += _bit(d, cl.STATUS_RECOVERY)
            seen["replan"] += _bit(d, cl.STATUS_REPLAN)
            seen["contact"] += _bit(d, cl.STATUS_CONTACT)
    if c.kind == "proposed":
        assert all(v > 0 for v in seen.values()), seen
    else:
        assert seen["recovery"] == seen["replan"] == 0, seen


def test_faulty_inputs_in_lockstep(pair: tuple[CController, SymbolicController]) -> None:
    # NaN/Inf and out-of-range fields: the C must take the same guard branches as the
    # CasADi VM (C99 comparisons, fmin/fmax and the ternary with NaN), bit for bit.
    c, s = pair
    rng = np.random.default_rng(5)
    bad = [np.nan, np.inf, -np.inf, 0.0, -1e5, 9e5, 1e300]
    for t_F in (np.nan, np.inf, -np.inf, CP.t_F):
        meas, ref = random_meas(rng), random_ref(rng)
        assert c.init(t_F, meas, ref) == s.init(t_F, meas, ref)
        close(c.x, s.x, f"state after init(t_F = {t_F})")
    seq = []
    for vec, n in ((0, len(cl.MEAS_NAMES)), (1, len(cl.REF_NAMES))):
        for i in range(n):
            for v in bad:
                pair_in = [random_meas(rng), random_ref(rng)]
                pair_in[vec][i] = v
                seq += [tuple(pair_in), (random_meas(rng), random_ref(rng))]  # a good sample between faults
    diags = lockstep(c, s, iter(seq))
    assert np.all(np.isfinite(c.x)) and all(np.isfinite(d[cl.DIAG_NAMES.index("u_raw")]) for d in diags)
    assert any(int(d[STATUS]) & ~int(cl.STATUS_NOMINAL_OFF) for d in diags)


def test_time_counter_clamp(pair: tuple[CController, SymbolicController]) -> None:
    c, s = pair
    rng = np.random.default_rng(3)
    x = np.zeros(len(cl.STATE_NAMES))
    x[IDX["k"]], x[IDX["N_F"]] = cl.K_CLAMP - 2.0, round(CP.t_F / CP.Ts)
    c.x, s.x = x, x
    diags = lockstep(c, s, ((random_meas(rng), random_ref(rng)) for _ in range(4)))
    assert [_bit(d, cl.STATUS_TIME_CLAMP) for d in diags] == [False, True, True, True]
    assert c.x[IDX["k"]] == cl.K_CLAMP


def test_ctypes_mirrors_match_the_c_layout(cc: str, tmp_path: Path) -> None:
    lib = build.ensure_built(cc)
    lines, expect = ["#include <stddef.h>", "#include <stdio.h>"], []
    for t in TARGETS:
        api = CController(t.kind, cc=cc).api
        lines.append(f'#include "{t.prefix}.h"')
        for ctype, struct in (("meas", api.Meas), ("ref", api.Ref), ("state", api.State), ("output", api.Output)):
            name = f"{t.prefix}_{ctype}"
            expect.append(f"{name} {ctypes.sizeof(struct)}")
            expect += [f"{name}.{f} {getattr(struct, f).offset}" for f, _ in struct._fields_]
    body = [f'    printf("{e.split()[0]} %lu\\n", (unsigned long)' + (
        f"offsetof({e.split()[0].split('.')[0]}, {e.split()[0].split('.')[1]}));" if "." in e.split()[0]
        else f"sizeof({e.split()[0]}));") for e in expect]
    src = tmp_path / "layout.c"
    src.write_text("\n".join([*lines, "int main(void)", "{", *body, "    return 0;", "}", ""]))
    exe = build.compile_program(cc, src, tmp_path / "layout", lib)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split("\n")[:-1]
    assert out == expect


def test_symbolic_twin_is_the_casadi_function() -> None:
    # SymbolicController evaluates through bound buffers; it must be Function.call exactly.
    rng = np.random.default_rng(4)
    for kind in KINDS:
        s = SymbolicController(kind, params=P)
        meas, ref = random_meas(rng), random_ref(rng)
        s.init(CP.t_F, meas, ref)
        x0, st0 = (np.asarray(v).ravel() for v in s.ctrl.init.call([CP.t_F, meas, ref]))
        assert np.array_equal(s.x, x0)
        for _ in range(5):
            meas, ref = random_meas(rng), random_ref(rng)
            u, nxt, diag = (np.asarray(v).ravel() for v in s.ctrl.step.call([s.x, meas, ref]))
            us, ds = s.step(meas, ref)
            assert us == u[0] and np.array_equal(ds, diag) and np.array_equal(s.x, nxt)


def test_interface_rejects_bad_shapes(cc: str) -> None:
    for ctrl in (CController("proposed", cc=cc), SymbolicController("proposed", params=P)):
        with pytest.raises(ValueError, match="meas: expected 5 numbers"):
            ctrl.init(CP.t_F, np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match="allowed values"):
        CController("pid", cc=cc)
    CController("proposed", cc=cc, params=P)  # the baked-in parameters: accepted
    other = dataclasses.replace(P, controller=dataclasses.replace(CP, k1=2 * CP.k1))
    with pytest.raises(ValueError, match="python -m codegen --params"):
        CController("proposed", cc=cc, params=other)


@pytest.mark.parametrize("sensors", ["ideal", "bench"])
def test_closed_loop_c_matches_symbolic(sensors: str) -> None:
    # Identical controller outputs give CVODES identical inputs; allow 10x the integrator
    # tolerances (relative RTOL, absolute ATOL per SI state) for any reordering inside it.
    # "bench": the default's ESO on noisy y and pressures, v and a NaN (not read); same noise seed.
    rtol, atol = 10 * sim.RTOL, 10 * sim.ATOL
    for kind in KINDS:
        runs = [sim.simulate(P, ctrl, t_F=0.1, duration=0.25, label=kind,
                             sensors=sim.Sensors.bench(P, seed=3) if sensors == "bench" else None)
                for ctrl in (CController(kind), SymbolicController(kind, params=P))]
        np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=rtol, atol=atol, err_msg=kind)
        np.testing.assert_allclose(runs[0].u, runs[1].u, rtol=rtol, atol=DOM.u_max * rtol, err_msg=kind)
        np.testing.assert_allclose(runs[0].diag, runs[1].diag, rtol=rtol, atol=atol, err_msg=kind)
