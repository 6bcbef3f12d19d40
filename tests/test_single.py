"""Single-precision build (codegen.single): clean float C under strict flags, and what float costs in closed loop."""

from __future__ import annotations

import re
import shutil

import pytest

from codegen import build, single
from codegen.generate import TARGETS
from harness import precision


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


@pytest.mark.parametrize("cc", [c for c in build.COMPILERS if shutil.which(c)])
def test_float_compiles_with_double_promotion_checks(fb: single.FloatBuild, cc: str) -> None:
    cmds = single.compile_check(fb.src, cc)
    assert all("-Wdouble-promotion" in c and "-Wfloat-conversion" in c and "-Werror" in c for c in cmds)


def test_float_closed_loop_accuracy(fb: single.FloatBuild) -> None:
    """Paper experiment, 3 s (the report's figures are for 6 s; see docs/target_report.md).

    Measured (6 s): max |du| 2.5e-4 V of max |u| 0.79 V, max |dy| 1.6e-5 m, max |sigma| after
    t_F + 0.1 s 4.1e-4 m (float) vs 4.0e-4 m (double). The bounds leave ~6-40x margin for
    compiler/libm and control-law changes while still failing if float broke the loop.
    """
    acc = precision.compare(duration=3.0)
    assert acc.max_du > 0.0  # really a different (float) computation
    assert acc.max_du < 1e-2  # V: ~1 % of max |u|
    assert acc.max_dy < 1e-4  # m
    assert acc.sigma_ok and acc.max_sigma_float < 1e-3
    assert abs(acc.max_sigma_float - acc.max_sigma_double) < 1e-4
