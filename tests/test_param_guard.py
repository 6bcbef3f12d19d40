"""Parameters that cannot blow the state up: the cross-field orders in C and Python, and the finite-state guard.

References: the parameter file's relations (``design.params_schema.RELATIONS``, declared once; the loader's
checks, an independent path to the same declarations), the header's documented behaviour, and a sweep
driver (tests/fuzz/sweep.c) that counts what the header promises never happens.
"""

from __future__ import annotations

import ctypes
import dataclasses
import re
import shutil
import subprocess

import numpy as np
import pytest

from codegen import build, capi
from codegen.generate import GENERATED, ROOT, TARGETS
from design import params, tunable
from harness import sil

P = params.load()
KINDS = [t.kind for t in TARGETS]
PREFIX = {t.kind: t.prefix for t in TARGETS}
GOOD_STEPS = 3000  # tests/fuzz/sweep.c: good samples after each accepted set
SWEEP_VALUES = 10  # tests/fuzz/sweep.c: 5 factors of the default and 5 absolute values per field


def header_bit(kind: str, name: str) -> int:
    m = re.search(rf"#define {PREFIX[kind].upper()}_STATUS_{name}\s+UINT32_C\((0x[0-9a-f]+)\)",
                  (GENERATED / f"{PREFIX[kind]}.h").read_text())
    assert m is not None, name
    return int(m.group(1), 16)


@pytest.fixture(scope="module")
def dll() -> ctypes.CDLL:
    return sil.load()[0]


def _copy(api: capi.CApi, src: ctypes.Structure) -> ctypes.Structure:
    dst = api.Params()
    ctypes.memmove(ctypes.byref(dst), ctypes.byref(src), ctypes.sizeof(dst))
    return dst


def _start(api: capi.CApi, par: ctypes.Structure) -> tuple[ctypes.Structure, int]:
    st, m, r = api.State(), api.Meas(), api.Ref()
    m.p_N = m.p_P = 5.3e5
    return st, api.init(ctypes.byref(st), ctypes.byref(par), 2.0, ctypes.byref(m), ctypes.byref(r))


# --- the cross-field orders ---------------------------------------------------------------------------


def test_loader_refuses_each_relation_naming_both_fields() -> None:
    cases = {"guard.p_lo": dataclasses.replace(P, guard=dataclasses.replace(P.guard, p_lo=P.guard.p_hi)),
             "recovery.k_p": dataclasses.replace(P, recovery=dataclasses.replace(P.recovery, k_a=P.recovery.k_p))}
    for lo, q in cases.items():
        rel = next(r for r in params.RELATIONS if r.lo == lo)
        with pytest.raises(ValueError, match=rf"{re.escape(rel.lo)} = .*must be below {re.escape(rel.hi)} = "):
            params._cross_checks(q)


@pytest.mark.parametrize("kind", KINDS)
def test_set_params_rejects_inverted_guard_band_and_unstable_recovery(dll: ctypes.CDLL, kind: str) -> None:
    api = capi.CApi(dll, P, kind)
    invalid = header_bit(kind, "PARAM_INVALID")
    st, s0 = _start(api, api.params_default)
    assert s0 == 0
    bad = [("guard_p_lo", P.guard.p_hi * 1.01), ("guard_p_lo", P.guard.p_hi)]  # strict: equal is refused too
    if kind == "proposed":
        bad += [("rec_k_a", P.recovery.k_p), ("rec_k_a", 0.5 * P.recovery.k_p),
                ("rec_y_contact", np.nextafter(P.plant.y_stop, 1.0))]
    for name, value in bad:
        par = _copy(api, api.params_default)
        setattr(par, name, value)
        kept = ctypes.cast(st.par, ctypes.c_void_p).value
        assert api.params_check(ctypes.byref(par)) == invalid, (name, value)
        assert api.set_params(ctypes.byref(st), ctypes.byref(par)) == invalid
        assert ctypes.cast(st.par, ctypes.c_void_p).value == kept  # a rejected set changes nothing
        assert _start(api, par)[1] == invalid
    if kind == "proposed":  # the boundary of a non-strict order is admitted
        par = _copy(api, api.params_default)
        par.rec_y_contact = P.plant.y_stop
        assert api.params_check(ctypes.byref(par)) == 0


@pytest.mark.parametrize("kind", KINDS)
def test_c_and_python_agree_on_random_sets(dll: ctypes.CDLL, kind: str) -> None:
    """C's params_check against design.tunable.replaced (ranges and orders) on 400 random sets of the
    fields that appear in an order, each drawn over [0.5, 2] times its default."""
    api = capi.CApi(dll, P, kind)
    entries, base = tunable.table(P, kind), tunable.vector(P, kind)
    ords = tunable.orders(P, kind)
    names = sorted({x for o in ords for x in (o.lo, o.hi) if isinstance(x, str)})
    assert "guard_p_lo" in names
    default = dict(zip([t.name for t in entries if t.size == 1], [getattr(api.params_default, t.name)
                                                                  for t in entries if t.size == 1], strict=True))
    rng = np.random.default_rng(7)
    verdicts = []
    for _ in range(400):
        new = {n: default[n] * float(rng.uniform(0.5, 2.0)) for n in names}
        par = _copy(api, api.params_default)
        for n, v in new.items():
            setattr(par, n, v)
        c_ok = api.params_check(ctypes.byref(par)) == 0
        try:
            tunable.replaced(entries, base, new, ords)
            py_ok = True
        except ValueError:
            py_ok = False
        assert c_ok == py_ok, new
        verdicts.append(c_ok)
    assert 0.05 < np.mean(verdicts) < 0.95  # both outcomes were exercised


# --- the finite-state guard -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_diverging_gain_keeps_the_last_finite_state(dll: ctypes.CDLL, kind: str) -> None:
    """L_eso[0] at 10x its default passes the range checks and makes the estimator diverge: the step that would
    make the state non-finite keeps the old state, outputs 0 V and sets NONFINITE (a FAULT bit)."""
    api = capi.CApi(dll, P, kind)
    nonfinite, fault_mask = header_bit(kind, "NONFINITE"), header_bit(kind, "FAULT_MASK")
    assert nonfinite & fault_mask
    par = _copy(api, api.params_default)
    par.L_eso[0] = 10.0 * par.L_eso[0]
    st, s0 = _start(api, par)
    assert s0 & fault_mask == 0
    m, r, out = api.Meas(), api.Ref(), api.Output()
    m.p_N = m.p_P = 5.3e5
    hit = None
    for k in range(20000):
        m.y = 1e-6 * np.sin(0.37 * k)
        before = bytes(st)
        s = api.step(ctypes.byref(st), ctypes.byref(m), ctypes.byref(r), ctypes.byref(out))
        x = np.frombuffer(bytes(st.x), dtype=np.float64)
        assert np.isfinite(x).all() and np.isfinite(out.u) and abs(out.u) <= P.domain.u_max, k
        if s & nonfinite:
            hit = k
            assert bytes(st) == before and out.u == 0.0 and out.status == s
            break
    assert hit is not None, "the 10x estimator gain did not diverge within 20 s"


@pytest.mark.parametrize("kind", KINDS)
def test_init_with_a_non_finite_result_is_not_ready(dll: ctypes.CDLL, kind: str) -> None:
    """A_cl[0] at 1e300 (finite, accepted by the range checks) makes init's plan overflow: NONFINITE, not ready."""
    api = capi.CApi(dll, P, kind)
    par = _copy(api, api.params_default)
    par.A_cl[0] = 1e300
    assert api.params_check(ctypes.byref(par)) == 0
    st, s = _start(api, par)
    assert s == header_bit(kind, "NONFINITE") and st.ready == 0
    m, r, out = api.Meas(), api.Ref(), api.Output()
    assert api.step(ctypes.byref(st), ctypes.byref(m), ctypes.byref(r), ctypes.byref(out)) \
        == header_bit(kind, "NOT_READY")


# --- the sweep --------------------------------------------------------------------------------------------


def test_parameter_sweep_never_leaves_an_unflagged_non_finite_state(tmp_path) -> None:
    """Every real of each parameter struct alone at -1, 1e-6, 1e3, 1e6, 1e12 times its default and at +-1e300,
    DBL_MAX, 5e-324 and 0, through init and through set_params, then 3000 good samples: no non-finite state on a
    step without a FAULT bit, no non-finite output, |u| <= U_MAX."""
    cc = shutil.which("gcc")
    if cc is None:
        pytest.skip("gcc not installed")
    exe = tmp_path / "sweep"
    build.run([cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", f"-I{GENERATED}",
               ROOT / "tests" / "fuzz" / "sweep.c", GENERATED / "pt3sm.c", GENERATED / "ism3.c", "-lm", "-o", exe])
    text = subprocess.run([str(exe)], capture_output=True, text=True, timeout=600, check=True).stdout
    for kind in KINDS:
        line = next(ln for ln in text.splitlines() if ln.startswith(PREFIX[kind] + " "))
        c = dict(zip(line.split()[1::2], (int(v) for v in line.split()[2::2]), strict=True))
        n_reals = sum(t.size for t in tunable.table(P, kind))
        assert c["sets"] == 2 * SWEEP_VALUES * n_reals, line
        assert c["nonfinite_state_unflagged"] == 0 and c["nonfinite_output"] == 0 and c["u_beyond_max"] == 0, line
        assert c["steps"] >= GOOD_STEPS * c["accepted"], line
        # The sweep does reach the guard: some accepted sets diverge and are caught.
        assert c["nonfinite_flagged"] > 0 and c["init_rejected_nonfinite"] > 0, line
