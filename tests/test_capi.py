"""The C library as an integrator uses it: run-time parameters, the normal path, NULL
arguments, an uninitialised state, the status masks, the identity query and the float/double link guard.

References for the expected values: the header's own text (the documented behaviour), the
parameter file through ``design.tunable`` (independent of the C), and a second library
regenerated from other parameter values.
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib.metadata
import re
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from codegen import build, capi, single
from codegen.generate import GENERATED, TARGETS, params_digest, render, write_tree
from design import control_law as cl
from design import params, tunable
from harness import sil

P = params.load()
KINDS = [t.kind for t in TARGETS]
PREFIX = {t.kind: t.prefix for t in TARGETS}
HEADER = {t.kind: (GENERATED / f"{t.prefix}.h").read_text() for t in TARGETS}


def header_bit(kind: str, name: str) -> int:
    """A status constant as the generated header defines it."""
    m = re.search(rf"#define {PREFIX[kind].upper()}_STATUS_{name}\s+UINT32_C\((0x[0-9a-f]+)\)", HEADER[kind])
    assert m is not None, name
    return int(m.group(1), 16)


NULL_ARG, PARAM_INVALID, NOT_READY, NONFINITE = (header_bit("proposed", n)
                                                 for n in ("NULL_ARG", "PARAM_INVALID", "NOT_READY", "NONFINITE"))


def bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(np.asarray(a, np.float64).view(np.uint64), np.asarray(b, np.float64).view(np.uint64))


def samples(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Inputs that visit every path: the plan (first half), then faults, end-stop contact, saturation, recovery."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = k * P.controller.Ts
        ref = 0.04 * np.array([np.sin(t), np.cos(t), -np.sin(t), -np.cos(t)])
        y = ref[0] + rng.normal(0.0, 1e-5)  # a carriage that tracks: mostly the normal path
        meas = np.array([4e5 + rng.normal(0, 300.0), 4e5 + rng.normal(0, 300.0), 0.0, y, 0.0])
        if k < n // 2:
            out.append((meas, ref))
            continue
        if k % 37 == 13:
            meas[rng.integers(0, 5)] = np.nan  # a fault, unless it hits v or a, which the default does not read
        if n // 2 + 100 <= k < n // 2 + 120:
            meas[3] = 0.0738  # on the end stop: contact handling
        if k % 331 == 100:
            meas[3] += 0.03  # a jump: saturation, then recovery
        out.append((meas, ref))
    return out


def run(c: capi.CController, seq: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """u, diag (status last) and x after every step, one row per sample."""
    rows = []
    for meas, ref in seq:
        u, d = c.step(meas, ref)
        rows.append(np.concatenate([[u], d, c.x]))
    return np.array(rows)


@pytest.fixture(scope="module")
def dll() -> ctypes.CDLL:
    return sil.load()[0]


@pytest.fixture(scope="module")
def retuned(tmp_path_factory: pytest.TempPathFactory) -> tuple[params.Params, ctypes.CDLL]:
    """Other values of every kind of tunable (gains, Q, the ESO's q_w, guard, recovery, friction), regenerated and
    built."""
    cp, ep = P.controller, P.estimator
    q = dataclasses.replace(
        P, controller=dataclasses.replace(cp, k1=350.0, k2=1800.0, z_extrapolation=0.8, phi_floor=40.0,
                                          Q_diag=(1e6, 1e4, 1e2), K_ism=120.0, p_N_offset=-2e3, p_P_offset=3e3),
        estimator=dataclasses.replace(ep, q_w=3e5), guard=dataclasses.replace(P.guard, ref_jump=0.004),
        recovery=dataclasses.replace(P.recovery, k_p=4.0, t_replan=1.5, y_contact=0.0733),
        plant=dataclasses.replace(P.plant, b_v=60.0, F_c=40.0, F_s=60.0, v_s=0.02, v_w=3e-3))
    d = tmp_path_factory.mktemp("retuned")
    write_tree(render(q).files, d / "generated")
    lib = build.build_library("gcc", d / "generated", d / "build")
    return q, ctypes.CDLL(str(lib.shared))


def struct_values(api: capi.CApi, s: ctypes.Structure) -> dict[str, np.ndarray]:
    return {f.name: np.array(getattr(s, f.name)[:] if f.size > 1 else [getattr(s, f.name)]) for f in api.layout.par}


@pytest.mark.parametrize("kind", KINDS)
def test_retuned_library_matches_a_regenerated_one_bit_for_bit(dll: ctypes.CDLL, kind: str,
                                                                retuned: tuple[params.Params, ctypes.CDLL]) -> None:
    q, dll_q = retuned
    body = {n: render(x).files[f"{PREFIX[kind]}_kernel.inc"].split(b"*/", 1)[1] for n, x in (("p", P), ("q", q))}
    assert body["p"] == body["q"]  # nothing tunable is baked into the kernels
    regenerated = capi.CController(dll_q, kind, params=q)
    shipped, untouched = capi.CController(dll, kind, params=P), capi.CController(dll, kind, params=P)
    # The regenerated library's defaults, as its own ctypes struct holds them, are design.tunable's values for q.
    new = struct_values(regenerated.api, regenerated.api.params_default)
    for name, v in tunable.values(q, kind).items():
        assert bits_equal(new[name], v), name
    assert shipped.retune(new) == 0
    seq = samples(3000, seed=5)
    for c in (shipped, regenerated, untouched):
        assert c.init(P.controller.t_F, *seq[0]) & ~cl.INFO_MASK == 0
    a, b, c0 = run(shipped, seq), run(regenerated, seq), run(untouched, seq)
    assert bits_equal(a, b)
    assert not np.array_equal(a, c0)  # the retune changed the arithmetic: the comparison has teeth
    status = b[:, len(cl.DIAG_NAMES)].astype(np.int64)
    want = [cl.STATUS_FALLBACK, cl.STATUS_SATURATED] + ([cl.STATUS_RECOVERY, cl.STATUS_CONTACT]
                                                       if kind == "proposed" else [])
    for bit in want:
        assert np.any(status & bit), f"the sequence never reached status bit {bit:#x}"


@pytest.mark.parametrize("kind", KINDS)
def test_c_step_is_the_full_step_bit_for_bit(dll: ctypes.CDLL, kind: str) -> None:
    # The C picks the normal-path kernel when the verdict says so; the CasADi VM evaluates the
    # full step on every sample. Same IEEE operations in the same order: equal to the last bit.
    ctrl = cl.build(P, kind)
    c = capi.CController(dll, kind, params=P)
    seq = samples(2000, seed=8)
    c.init(P.controller.t_F, *seq[0])
    x = np.array(ctrl.init_p(P.controller.t_F, seq[0][0], seq[0][1], ctrl.par)[0]).ravel()
    assert bits_equal(c.x, x)
    n_normal = 0
    for meas, ref in seq:
        n_normal += int(float(ctrl.verdict_p(x, meas, ref, ctrl.par)))
        u, x_next, diag = (np.array(v).ravel() for v in ctrl.step_p(x, meas, ref, ctrl.par))
        uc, dc = c.step(meas, ref)
        assert bits_equal([uc], u) and bits_equal(dc, diag) and bits_equal(c.x, x_next)
        x = x_next
    assert n_normal > 0.4 * len(seq) and len(seq) - n_normal >= 15  # both kernels ran


def test_plan_kernel_equals_the_full_step_where_the_verdict_holds() -> None:
    rng = np.random.default_rng(4)
    for kind in KINDS:
        ctrl = cl.build(P, kind)
        hits = 0
        for meas, ref in samples(400, seed=9):
            x = np.array(ctrl.init_p(2.0, meas, ref, ctrl.par)[0]).ravel()
            x[0] = float(rng.integers(0, 3000))
            x[4:6] += rng.normal(0.0, [1.0, 50.0])
            x[11:16] += rng.normal(0.0, [1e-4, 1e-2, 0.1, 1.0, 10.0])
            if not float(ctrl.verdict_p(x, meas, ref, ctrl.par)):
                continue
            hits += 1
            full = ctrl.step_p(x, meas, ref, ctrl.par)
            plan = ctrl.plan_p(x, meas, ref, ctrl.par)
            for f, g in zip(full, plan, strict=True):
                assert bits_equal(np.array(f), np.array(g))
        assert hits > 200
        # The normal path leaves out what it does not need (the figures of generated/SUMMARY.txt): the guard's
        # stand-ins, the fallback, the contact handling (and for the proposed law the recovery law) are more than
        # 100 instructions in either kernel; the law, the model and the estimator are common to both paths.
        assert ctrl.plan_p.n_instructions() < ctrl.step_p.n_instructions() - 100


def _zero_fields(out: ctypes.Structure) -> list[float]:
    return [getattr(out, n) for n, _ in out._fields_ if n != "status"]


@pytest.mark.parametrize("kind", KINDS)
def test_null_arguments_are_defined(dll: ctypes.CDLL, kind: str) -> None:
    api = capi.CApi(dll, P, kind)
    st, out, m, r = api.State(), api.Output(), api.Meas(), api.Ref()
    m.p_N = m.p_P = 4e5
    par = ctypes.byref(api.params_default)
    ref_ = ctypes.byref
    assert api.init(None, par, 2.0, ref_(m), ref_(r)) == NULL_ARG
    for args in ((None, ref_(m), ref_(r)), (par, None, ref_(r)), (par, ref_(m), None)):
        st.ready = 1
        assert api.init(ref_(st), args[0], 2.0, args[1], args[2]) == NULL_ARG
        assert st.ready == 0  # a refused init leaves a state the step refuses too
    assert api.init(ref_(st), par, 2.0, ref_(m), ref_(r)) == 0
    before = bytes(st)
    out.u, out.status = 7.0, 0
    assert api.step(None, ref_(m), ref_(r), ref_(out)) == NULL_ARG
    assert out.u == 0.0 and out.status == NULL_ARG and all(v == 0.0 for v in _zero_fields(out))
    assert api.step(ref_(st), ref_(m), ref_(r), None) == NULL_ARG
    assert bytes(st) == before  # nothing happened
    # A NULL meas is a missing sample: exactly a NaN sample, plus the NULL_ARG bit.
    twin = api.State()
    ctypes.memmove(ref_(twin), ref_(st), ctypes.sizeof(st))
    nan_m, out2 = api.Meas(), api.Output()
    for n, _ in nan_m._fields_:
        setattr(nan_m, n, float("nan"))
    s1 = api.step(ref_(st), None, ref_(r), ref_(out))
    s2 = api.step(ref_(twin), ref_(nan_m), ref_(r), ref_(out2))
    assert s1 == s2 | NULL_ARG and s2 & cl.STATUS_MEAS_NONFINITE and s2 & cl.STATUS_FALLBACK
    assert out.u == 0.0 and bytes(st.x) == bytes(twin.x)
    s3 = api.step(ref_(st), ref_(m), None, ref_(out))
    assert s3 & NULL_ARG and s3 & cl.STATUS_REF_INVALID and out.u == 0.0
    assert api.set_params(None, par) == NULL_ARG and api.set_params(ref_(st), None) == NULL_ARG
    assert api.params_check(None) == NULL_ARG


@pytest.mark.parametrize("kind", KINDS)
def test_a_state_init_did_not_accept_gives_0_V(dll: ctypes.CDLL, kind: str) -> None:
    api = capi.CApi(dll, P, kind)
    m, r, out = api.Meas(), api.Ref(), api.Output()
    m.p_N = m.p_P = 4e5
    for ready in (0, 0x12345678):  # zeroed memory, and a stray word
        st = api.State()
        st.ready = ready
        st.x.k = 5
        before = bytes(st)
        out.u = 3.0
        assert api.step(ctypes.byref(st), ctypes.byref(m), ctypes.byref(r), ctypes.byref(out)) == NOT_READY
        assert out.u == 0.0 and bytes(st) == before


@pytest.mark.parametrize("kind", KINDS)
def test_bad_parameters_are_refused_field_by_field(dll: ctypes.CDLL, kind: str) -> None:
    api = capi.CApi(dll, P, kind)
    good = api.params_default
    assert api.params_check(ctypes.byref(good)) == 0
    m, r = api.Meas(), api.Ref()
    m.p_N = m.p_P = 4e5
    st = api.State()
    assert api.init(ctypes.byref(st), ctypes.byref(good), 2.0, ctypes.byref(m), ctypes.byref(r)) == 0
    for t in tunable.table(P, kind):
        bad_values = [float("nan"), float("inf"), -float("inf")]
        if np.isfinite(t.lo):
            bad_values.append(t.lo if t.lo_open else np.nextafter(t.lo, -np.inf))
        if np.isfinite(t.hi):
            bad_values.append(np.nextafter(t.hi, np.inf))
        for v in bad_values:
            bad = api.Params()
            ctypes.memmove(ctypes.byref(bad), ctypes.byref(good), ctypes.sizeof(bad))
            if t.size == 1:
                setattr(bad, t.name, v)
            else:
                getattr(bad, t.name)[t.size - 1] = v
            assert api.params_check(ctypes.byref(bad)) == PARAM_INVALID, (t.name, v)
            kept = ctypes.cast(st.par, ctypes.c_void_p).value
            assert api.set_params(ctypes.byref(st), ctypes.byref(bad)) == PARAM_INVALID
            assert ctypes.cast(st.par, ctypes.c_void_p).value == kept  # a rejected set changes nothing
            fresh = api.State()
            assert api.init(ctypes.byref(fresh), ctypes.byref(bad), 2.0, ctypes.byref(m), ctypes.byref(r)) \
                == PARAM_INVALID
            assert fresh.ready == 0


@pytest.mark.parametrize("kind", KINDS)
def test_fault_and_info_masks_split_every_bit(kind: str) -> None:
    bits = {n: int(v, 16) for n, v in re.findall(
        rf"#define {PREFIX[kind].upper()}_STATUS_(\w+)\s+UINT32_C\((0x[0-9a-f]+)\)", HEADER[kind])}
    fault, info, kernel = bits.pop("FAULT_MASK"), bits.pop("INFO_MASK"), bits.pop("KERNEL_MASK")
    every = 0
    for n, v in bits.items():
        assert v > 0 and v & (v - 1) == 0, n
        assert bool(v & fault) != bool(v & info), n  # in exactly one
        every |= v
    assert fault | info == every and fault & info == 0
    assert kernel == every & ~(NULL_ARG | PARAM_INVALID | NOT_READY | NONFINITE)
    assert fault & cl.FAULT_MASK == cl.FAULT_MASK  # every input fault of design.control_law is a fault


@pytest.mark.parametrize("kind", KINDS)
def test_identity_names_the_generator_casadi_and_parameters(dll: ctypes.CDLL, kind: str) -> None:
    api = capi.CApi(dll, P, kind)
    ident = api.identify().contents
    code = next(c for c in render(P).controllers if c.target.kind == kind)
    assert ident.generator_version.decode() == importlib.metadata.version("pneumatic-3smc")
    assert ident.casadi_version.decode() == ca.__version__
    assert ident.params_digest.decode() == params_digest(P)
    assert ident.real_bits == 64 and ident.state_bytes == ctypes.sizeof(api.State)
    assert (ident.ops_normal, ident.ops_full) == (code.ops_normal, code.ops_full)
    PU = PREFIX[kind].upper()
    for macro, value in (("GENERATOR_VERSION", ident.generator_version), ("CASADI_VERSION", ident.casadi_version),
                         ("PARAMS_DIGEST", ident.params_digest)):
        assert f'#define {PU}_{macro} "{value.decode()}"' in HEADER[kind]
    # the persistent state: 13 doubles, then k, N_F and mode as uint32_t, padded to 8 (C99 6.7.2.1)
    n_int = len(cl.STATE_INTEGERS)
    assert (len(cl.STATE_NAMES), n_int) == (16, 3)
    assert ctypes.sizeof(api.X) == 8 * 13 + 4 * 3 + 4 and ctypes.sizeof(api.State) <= 256


def test_float_and_double_objects_do_not_link_together(tmp_path: Path) -> None:
    fb = single.emit()
    caller = tmp_path / "caller.c"
    caller.write_text('#include "pt3sm.h"\nint main(void) { return (int)pt3sm_step(0, 0, 0, 0); }\n')
    objs = {}
    for real, src in (("double", GENERATED), ("float", fb.src)):
        objs[real] = tmp_path / f"pt3sm_{real}.o"
        build.run(["gcc", *build.STRICT_FLAGS, f"-I{src}", "-c", str(src / "pt3sm.c"), "-o", str(objs[real])])
    for header, obj, missing in (("float", "double", "pt3sm_f32_step"), ("double", "float", "pt3sm_step")):
        inc = fb.src if header == "float" else GENERATED
        r = subprocess.run(["gcc", *build.STRICT_FLAGS, f"-I{inc}", str(caller), str(objs[obj]), "-lm",
                            "-o", str(tmp_path / "a.out")], capture_output=True, text=True)
        assert r.returncode != 0 and missing in r.stderr, r.stderr
        ok = subprocess.run(["gcc", *build.STRICT_FLAGS, f"-I{inc}", str(caller), str(objs[header]), "-lm",
                             "-o", str(tmp_path / "b.out")], capture_output=True, text=True)
        assert ok.returncode == 0, ok.stderr  # the matching pair links
