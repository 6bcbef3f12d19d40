"""Single-precision build (codegen.single): clean float C under strict flags, and what float costs in closed loop."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from codegen import build, single
from codegen.generate import API_NAMES, TARGETS
from design import control_law as cl
from harness import precision, sil


@pytest.fixture(scope="module")
def fb() -> single.FloatBuild:
    return single.emit()


def test_to_float_source_rewrites() -> None:
    src = ("#include <math.h>\n/* CasADi 3.8.2 */\nw[1]=1.5e+00*w[2]+2.;\nw[3]=sqrt(w[1]);\n"
           "w[4]=casadi_fabs(w[3]);\ndouble x[10];\nw[5]=(w[4]?w[5]:0);\nw[6]=(!w[6]);\n"
           "w[7]=(w[7]&&w[8]);\nw[9]=(fabs(w[9])<=1.6999999999999999e+308);\nint k=12;\n")
    out = single.to_float_source(src)
    assert "1.5e+00f*w[2]+2.f" in out
    assert "sqrtf(w[1])" in out and "casadi_fabs(w[3])" in out and "fabsf(w[9])" in out
    assert "float x[10]" in out and "double" not in out
    assert "((w[4]!=0.0f)?w[5]:0)" in out and "(w[6]==0.0f)" in out and "((w[7]!=0.0f)&&(w[8]!=0.0f))" in out
    assert "3.40282347e+38f" in out  # the guard's finiteness bound, in float
    assert "CasADi 3.8.2" in out and "int k=12;" in out  # versions and integers untouched
    with pytest.raises(ValueError, match="smallest normal float"):
        single.to_float_source("w[0]=1e-40;")


def test_float_sources_are_float_only(fb: single.FloatBuild) -> None:
    for t in TARGETS:
        for name in (f"{t.prefix}.c", f"{t.prefix}.h", f"{t.prefix}_kernel.inc"):
            code = re.sub(r"/\*.*?\*/", "", (fb.src / name).read_text(), flags=re.S)
            assert not re.search(r"\bdouble\b", code), name
            lits = re.findall(r"(?<![\w.])(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?(?![\w.])", code)
            assert not lits, (name, lits[:5])  # every floating literal carries the f suffix
            assert not re.search(r"(?<![\w.])(sqrt|fabs|fmax|fmin)\s*\(", code), name
        assert "#define casadi_real float" in (fb.src / f"{t.prefix}_kernel.inc").read_text()


# One defect per flag of FLOAT_FLAGS that only that flag rejects, planted in one translation unit each:
# a float promoted to double (-Wdouble-promotion) and a float truncated to an integer (-Wfloat-conversion;
# clang's -Wfloat-conversion does not cover double -> float, gcc's does).
PLANTED = (("pt3sm.c", "double-promotion", "double probe_promote(float x) { return x * 1.5; }\n"),
           ("ism3.c", "float-conversion", "int probe_truncate(float x) { return x; }\n"))


@pytest.mark.parametrize("cc", [c for c in build.COMPILERS if shutil.which(c)])
def test_float_compiles_with_double_promotion_checks(fb: single.FloatBuild, cc: str, tmp_path: Path) -> None:
    single.compile_check(fb.src, cc)  # the float sources pass
    for unit, flag, probe in PLANTED:
        for name in (n for n in fb.src.iterdir() if n.suffix in (".c", ".h", ".inc")):
            shutil.copyfile(name, tmp_path / name.name)
        (tmp_path / unit).write_text((tmp_path / unit).read_text() + probe)
        with pytest.raises(RuntimeError) as err:
            single.compile_check(tmp_path, cc)
        # The compiler's own diagnostic names the flag (gcc "[-Werror=X]", clang "[-Werror,-WX]"), not the command.
        assert re.search(rf"\[-Werror(=|,-W){flag}\]", str(err.value)), str(err.value)[-800:]
        assert "probe_" in str(err.value).split("failed", 1)[1]


def test_float_library_is_single_precision(fb: single.FloatBuild) -> None:
    """The compiled float library: its own symbols, a 4-byte real in its state, float rounding in its result."""
    syms = build.exported_symbols(fb.shared)
    for t in TARGETS:
        assert {f"{t.prefix}_f32_{n}" for n in API_NAMES} <= syms  # linkable only as the float build
        assert not {f"{t.prefix}_{n}" for n in API_NAMES} & syms
    f, d = single.controller(fb=fb), sil.CController("proposed")
    # sizeof(P_state) as compiled into P_identify: the state's reals are 4 bytes, not 8 (IEEE 754 binary32 /
    # binary64), its integers 4 in both; then a pointer (8 B here) and the ready word, padded to 8 (C99 6.7.2.1).
    n_int = len(cl.STATE_INTEGERS)
    n_real = len(cl.STATE_NAMES) - n_int

    def state_bytes(real_bytes: int) -> int:
        x = -(-(real_bytes * n_real + 4 * n_int) // 8) * 8
        return x + 8 + 8

    assert d.api.identify().contents.state_bytes == state_bytes(8) == 136
    assert f.api.identify().contents.state_bytes == state_bytes(4) == 80
    assert f.api.identify().contents.real_bits == 32
    m0, ref = np.array([5.3e5, 5.3e5, 0.0, 0.0, 0.0]), np.array([0.0, 0.04, 0.0, -0.04])
    assert f.init(2.0, m0, ref) == 0 and d.init(2.0, m0, ref) == 0
    du, u_max = 0.0, 0.0
    for k in range(20):
        m = np.array([5.31e5 + 1e3 * k, 5.29e5, 0.01, 1e-4 * k, 0.0])
        uf, ud = f.step(m, ref)[0], d.step(m, ref)[0]
        du, u_max = max(du, abs(uf - ud)), max(u_max, abs(ud))
    # Float rounding (2^-24 = 6e-8 relative per operation), amplified by the step: measured
    # max |du| / max |u| = 2.6e-6 over these 20 samples (gcc -O2). 0 would be a double computation
    # in disguise; the bound, 3x the figure, fails for a coarser type or a broken float kernel.
    assert 0.0 < du <= 8e-6 * u_max, (du, u_max)


def test_float_closed_loop_accuracy(fb: single.FloatBuild) -> None:
    """Paper experiment, 3 s, float controller against double on the same truth plant.

    Measured on the default design (3 s): max |du| 2.6e-4 V, max |dy| 6.6e-7 m, max |sigma| after t_F + 0.1 s
    4.2e-7 m (float) and 5.5e-7 m (double). The bounds are about 3x those figures: a float that broke the
    loop's accuracy, or a float build that was really double (du = 0), fails.
    """
    acc = precision.compare(duration=3.0)
    assert acc.max_du > 0.0  # really a different (float) computation
    assert acc.max_du < 1e-3  # V
    assert acc.max_dy < 2e-6  # m
    assert acc.sigma_ok and acc.max_sigma_float < 1.5e-6  # m
    assert abs(acc.max_sigma_float - acc.max_sigma_double) < 5e-7  # m
