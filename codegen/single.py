"""Single-precision build of the controllers: ``python -m codegen.single`` -> build/float/.

The float sources are rendered by :func:`codegen.generate.render_controller` with
``real = "float"`` and post-processed so they compile cleanly under
``-Wdouble-promotion -Wfloat-conversion -Werror``: the wrapper's templates (and CasADi's C, the tests'
cross-check build) hold double literals (``1.5e+00``) and double math calls (``sqrt``, ``fabs``, ``fmax``,
``fmin``); the emitted kernels are float text already.

The source API is unchanged (``pt3sm_init``, ``pt3sm_step``, ...: macros of the header), but
the exported symbols are ``pt3sm_f32_init``, ...: a float object cannot be linked where a double
one is expected. It never touches generated/. :func:`controller` loads the compiled float
library through ``codegen.capi`` with float fields. The float-against-double closed loop is
``python -m harness.precision``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from codegen import build, capi
from codegen import generate as gen
from codegen.cli import Parser, output_dir
from design import params as params_mod
from design.params import Params

FLOAT_DIR = build.BUILD / "float"
LIB_NAME = "pneu3smc_float"
# The strict flags plus the two that catch any double left in the float code.
FLOAT_FLAGS = (*build.STRICT_FLAGS, "-Wdouble-promotion", "-Wfloat-conversion")
FLT_MAX = 3.4028234663852886e38
FLT_MIN = 1.1754943508222875e-38  # smallest normal float
# C99 <math.h> functions whose float twin is the name + "f". Only called names are rewritten.
MATH_FUNCTIONS = ("sqrt", "fabs", "fmax", "fmin", "pow", "exp", "log", "sin", "cos", "tan", "atan", "atan2",
                  "asin", "acos", "sinh", "cosh", "tanh", "floor", "ceil", "fmod", "erf", "log10", "cbrt",
                  "hypot", "round", "trunc", "copysign", "expm1", "log1p")

# A decimal floating literal without suffix: needs a '.' or an exponent (integers stay integers).
# The look-arounds keep identifiers (w12), version strings (3.8.2) and hex out.
_FLOAT_LITERAL = re.compile(
    r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_MATH_CALL = re.compile(r"(?<![\w.>])(" + "|".join(MATH_FUNCTIONS) + r")\s*\(")
_DOUBLE = re.compile(r"\bdouble\b")
# CasADi's logic ops use a real as a truth value (w[3]?a:b, !w[3], w[1]&&w[2]); clang's
# -Wfloat-conversion rejects float -> _Bool, so make the test explicit (same result, NaN included).
_W = r"(w\[\d+\]|a\d+)"
_TRUTH = (
    (re.compile(r"\(" + _W + r"\?"), r"((\1!=0.0f)?"),
    (re.compile(r"\(!" + _W + r"\)"), r"(\1==0.0f)"),
    (re.compile(r"\(" + _W + r"(&&|\|\|)" + _W + r"\)"), r"((\1!=0.0f)\2(\3!=0.0f))"),
)


def _float_literal(m: re.Match[str]) -> str:
    text = m.group(1)
    v = float(text)
    if v != 0.0 and abs(v) < FLT_MIN:
        raise ValueError(f"literal {text}: below the smallest normal float, would lose precision")
    if abs(v) > FLT_MAX:
        # Only the guard's "is finite" bound (|x| <= 1.7e308) exceeds float; in float the
        # same test is |x| <= FLT_MAX (Inf fails it, NaN fails every comparison).
        return "3.40282347e+38f"
    return text + "f"


def to_float_source(code: str) -> str:
    """Rewrite C source emitted for double into clean float C.

    Floating literals get an ``f`` suffix (literals beyond FLT_MAX become FLT_MAX),
    calls of C99 math functions become their float versions and the keyword
    ``double`` becomes ``float``, and a real used as a truth value is compared with
    0 explicitly. Comments are rewritten too, which is harmless.

    Parameters
    ----------
    code : str
        C source (kernel, wrapper or header) as generated.

    Returns
    -------
    str
        The float source.
    """
    code = _FLOAT_LITERAL.sub(_float_literal, code)
    code = _MATH_CALL.sub(lambda m: f"{m.group(1)}f(", code)
    for pattern, repl in _TRUTH:
        code = pattern.sub(repl, code)
    return _DOUBLE.sub("float", code)


@dataclass(frozen=True)
class FloatBuild:
    """Paths of the float build."""

    src: Path
    shared: Path
    include: Path


def render_float(params: Params) -> dict[str, bytes]:
    """The float sources of every target of codegen.generate, in memory.

    :func:`codegen.generate.render_controller` with ``real = "float"`` (the same templates,
    checks and banners as generated/), post-processed by :func:`to_float_source`.

    Parameters
    ----------
    params : Params
        As for :func:`codegen.generate.render`: the values baked into every float target.

    Returns
    -------
    dict of str to bytes
        File name -> contents: ``P.h``, ``P.c`` and ``P_kernel.inc`` of each target.

    Raises
    ------
    ValueError
        If a literal is a nonzero value below the smallest normal float, or from
        :func:`codegen.generate.render_controller`.
    """
    digest, source = gen.params_digest(params), gen.source_name(params)
    files: dict[str, bytes] = {}
    note = "/* Single-precision variant: post-processed by codegen/single.py (python -m codegen.single). */\n"
    for t in gen.TARGETS:
        _, fs = gen.render_controller(params, t, digest, source, real="float")
        for name, text in fs.items():
            files[name] = (note + to_float_source(text)).encode()
    return files


def _digest(files: dict[str, bytes]) -> str:
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode())
        h.update(files[name])
    h.update(" ".join(FLOAT_FLAGS).encode())
    return h.hexdigest()


def emit(params: Params | None = None, out: Path = FLOAT_DIR, cc: str | None = None) -> FloatBuild:
    """Write the float sources to ``out`` and compile them with ``FLOAT_FLAGS`` into a shared library.

    Layout: ``out/*.c, *.h, *_kernel.inc`` (sources), ``out/include/`` (headers),
    ``out/lib<LIB_NAME>.so``. Rebuilt only when the sources or flags change.

    Parameters
    ----------
    params : Params, optional
        Parameter set (default: design/actuator.toml).
    out : Path
        Output directory (never generated/).
    cc : str, optional
        Host C compiler (default: the first of codegen.build.COMPILERS found).

    Returns
    -------
    FloatBuild
    """
    params = params if params is not None else params_mod.load()
    out = Path(out)
    if out.resolve() == gen.GENERATED.resolve():
        raise ValueError("the float build must not overwrite generated/")
    files = render_float(params)
    cc = cc or build.default_compiler()
    stamp = _digest(files) + build.compiler_version(cc)
    fb = FloatBuild(src=out, shared=out / f"lib{LIB_NAME}.so", include=out / "include")
    if (out / "stamp").exists() and (out / "stamp").read_text() == stamp and fb.shared.exists():
        return fb
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (out / name).write_bytes(data)
    with tempfile.TemporaryDirectory(prefix=".build-", dir=out) as tmp_s:
        tmp = Path(tmp_s)
        objs = []
        for t in gen.TARGETS:
            obj = tmp / f"{t.prefix}.o"
            build.run([cc, *FLOAT_FLAGS, "-fPIC", f"-I{out}", "-c", out / f"{t.prefix}.c", "-o", obj])
            objs.append(obj)
        build.run([cc, "-shared", "-o", tmp / fb.shared.name, *objs, *build.LIBS])
        os.replace(tmp / fb.shared.name, fb.shared)
    fb.include.mkdir(exist_ok=True)
    for t in gen.TARGETS:
        shutil.copyfile(out / f"{t.prefix}.h", fb.include / f"{t.prefix}.h")
    (out / "stamp").write_text(stamp)
    return fb


def compile_check(src: Path, cc: str, flags: Sequence[str] = FLOAT_FLAGS) -> list[str]:
    """Compile every translation unit of ``src`` with ``flags`` (syntax + warnings only); the commands run.

    Parameters
    ----------
    src : Path
        Directory of the float sources (``P.c`` of each target and what it includes).
    cc : str
        Host C compiler.
    flags : sequence of str, optional
        Compiler flags; default ``FLOAT_FLAGS``.

    Returns
    -------
    list of str
        The commands run, one string per translation unit.

    Raises
    ------
    RuntimeError
        If a compilation fails (``codegen.build.run``).
    """
    cmds = []
    for t in gen.TARGETS:
        cmd = [cc, *flags, f"-I{src}", "-fsyntax-only", str(src / f"{t.prefix}.c")]
        build.run(cmd)
        cmds.append(" ".join(cmd))
    return cmds


def controller(kind: str = "proposed", *, params: Params | None = None, fb: FloatBuild | None = None
               ) -> capi.CController:
    """The float C controller through ctypes (``codegen.capi.CController`` with float fields).

    Inputs are rounded to float at the call (as a float target would receive them), outputs
    widened back to Python floats.

    Parameters
    ----------
    kind : str, optional
        "proposed" (paper eqs. (4), (14), (15)) or "ism" (reference [18]).
    params : Params, optional
        Parameter set (default: design/actuator.toml).
    fb : FloatBuild, optional
        An existing float build; default: :func:`emit` (builds it if stale).

    Returns
    -------
    codegen.capi.CController
        The controller, ``real = "float"``.

    Raises
    ------
    ValueError
        If the library was generated for other parameters (digest mismatch).
    """
    params = params if params is not None else params_mod.load()
    fb = fb or emit(params)
    return capi.CController(ctypes.CDLL(str(fb.shared)), kind, params=params, real="float")


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m codegen.single``: write and compile the float build.

    Parameters
    ----------
    argv : list of str, optional
        Arguments after the program name (default ``sys.argv[1:]``): only ``--out DIR``.

    Returns
    -------
    int
        Exit code 0 (a failed compilation raises RuntimeError).
    """
    ap = Parser(prog="python -m codegen.single", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=output_dir, default=FLOAT_DIR, help="output directory (default build/float)")
    a = ap.parse_args(argv)
    fb = emit(out=a.out)
    print(f"wrote {fb.src}/ and {fb.shared.name} ({' '.join(FLOAT_FLAGS)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
