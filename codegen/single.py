"""Single-precision build of the controllers: ``python -m codegen.single`` -> build/float/.

The float sources are regenerated from ``design.control_law.build(params, kind)`` by
:mod:`codegen.generate` with ``casadi_real = "float"`` and post-processed so they
compile cleanly under ``-Wdouble-promotion -Wfloat-conversion -Werror``: CasADi
leaves double literals (``1.5e+00``) and double math calls (``sqrt``, ``fabs``,
``fmax``, ``fmin``) in float code, and the wrapper/API use ``double`` fields.

The API names are unchanged (``pt3sm_init``, ``pt3sm_step``, ...): the float build is
a drop-in replacement with ``float`` in every real-valued field. It never touches
generated/. :class:`FloatCController` loads the compiled float library through
ctypes with float fields, with the same interface as ``harness.sil.CController``.

Options of the CLI: ``--compare`` also runs the paper experiment closed loop with the
float and the double controller and prints the accuracy figures.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import numpy as np

from codegen import build
from codegen import generate as gen
from design import control_law
from design import params as params_mod
from design.cli import Parser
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
_W = r"(w\[\d+\])"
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

    Reuses ``codegen.generate._render_controller`` (the same templates, checks and
    banners as generated/) with ``casadi_real`` switched to float for the duration of
    the call, then post-processes with :func:`to_float_source`.
    """
    digest, source = gen.params_digest(params), gen._source_name(params)
    files: dict[str, bytes] = {}
    note = "/* Single-precision variant: post-processed by codegen/single.py (python -m codegen.single). */\n"
    # _render_controller reads the module-level options: switch them, restore on exit.
    with mock.patch.dict(gen.CASADI_OPTIONS, {"casadi_real": "float"}):
        for t in gen.TARGETS:
            _, fs = gen._render_controller(params, t, digest, source)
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
    """Compile every translation unit of ``src`` with ``flags`` (syntax + warnings only); the commands run."""
    cmds = []
    for t in gen.TARGETS:
        cmd = [cc, *flags, f"-I{src}", "-fsyntax-only", str(src / f"{t.prefix}.c")]
        build.run(cmd)
        cmds.append(" ".join(cmd))
    return cmds


class FloatCController:
    """The float C controller through ctypes: the interface of ``harness.sil.CController``.

    Inputs are rounded to float at the call (as a float target would receive them),
    outputs widened back to Python floats.
    """

    def __init__(self, kind: str = "proposed", *, fb: FloatBuild | None = None) -> None:
        self.kind = kind
        self.prefix = {t.kind: t.prefix for t in gen.TARGETS}[kind]
        fb = fb or emit()
        dll = ctypes.CDLL(str(fb.shared))
        text = (fb.include / f"{self.prefix}.h").read_text()
        sz = {k: int(re.search(rf"^#define {self.prefix.upper()}_{k} (\d+)$", text, flags=re.M).group(1))
              for k in ("NX", "SZ_W", "SZ_IW")}
        flt = ctypes.c_float
        diag_fields = [n for n in control_law.DIAG_NAMES if n != "status"]
        self._diag_fields = diag_fields

        def struct(name: str, fields: list) -> type[ctypes.Structure]:
            return type(name, (ctypes.Structure,), {"_fields_": fields})

        Meas = struct("meas", [(n, flt) for n in control_law.MEAS_NAMES])
        Ref = struct("ref", [(n, flt) for n in control_law.REF_NAMES])
        State = struct("state", [("x", flt * sz["NX"]), ("w", flt * sz["SZ_W"]),
                                 ("iw", ctypes.c_longlong * sz["SZ_IW"])])
        Output = struct("output", [("u", flt), *((n, flt) for n in diag_fields), ("status", ctypes.c_uint32)])
        self._init = getattr(dll, f"{self.prefix}_init")
        self._init.argtypes = [ctypes.POINTER(State), flt, ctypes.POINTER(Meas), ctypes.POINTER(Ref)]
        self._init.restype = ctypes.c_uint32
        self._step = getattr(dll, f"{self.prefix}_step")
        self._step.argtypes = [ctypes.POINTER(State), ctypes.POINTER(Meas), ctypes.POINTER(Ref),
                               ctypes.POINTER(Output)]
        self._step.restype = ctypes.c_uint32
        self._dll = dll  # keep the library loaded as long as the controller lives
        self._state, self._meas, self._ref, self._out = State(), Meas(), Ref(), Output()

    def _load(self, meas: np.ndarray, ref: np.ndarray) -> None:
        for n, v in zip(control_law.MEAS_NAMES, np.asarray(meas, float).ravel(), strict=True):
            setattr(self._meas, n, float(v))
        for n, v in zip(control_law.REF_NAMES, np.asarray(ref, float).ravel(), strict=True):
            setattr(self._ref, n, float(v))

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> int:
        """Initialise from the first sample; returns the status word."""
        self._load(meas, ref)
        return int(self._init(ctypes.byref(self._state), float(t_F), ctypes.byref(self._meas),
                              ctypes.byref(self._ref)))

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        """One sample: (u [V], diag in DIAG_NAMES order with status last)."""
        self._load(meas, ref)
        status = self._step(ctypes.byref(self._state), ctypes.byref(self._meas), ctypes.byref(self._ref),
                            ctypes.byref(self._out))
        diag = [float(getattr(self._out, n)) for n in self._diag_fields] + [float(status)]
        return float(self._out.u), np.array(diag)

    @property
    def x(self) -> np.ndarray:
        """The controller state vector (a copy, widened to double)."""
        return np.array(self._state.x[:], dtype=float)


@dataclass(frozen=True)
class Accuracy:
    """Float vs double on one closed-loop run."""

    duration: float
    max_du: float  # V: max |u_float - u_double| over the run
    max_dy: float  # m: max |y_float - y_double|
    max_sigma_float: float  # m: max |y - y_ref| after t_F + 0.1 s, float controller
    max_sigma_double: float  # m: the same, double controller
    max_dstate_rel: float  # largest relative controller-state difference at the end of the run
    max_u: float = math.nan  # V: max |u_double|, the scale of max_du

    @property
    def sigma_ok(self) -> bool:
        """Both controllers keep max |sigma| below 1 mm after t_F + 0.1 s."""
        return self.max_sigma_float < 1e-3 and self.max_sigma_double < 1e-3

    def lines(self) -> list[str]:
        return [f"paper experiment (0.04 sin t, F_ext 500 sin 0.5t, t_F = 2 s), {self.duration:g} s closed loop:",
                f"  max |u_float - u_double|          = {self.max_du:.3e} V (max |u| = {self.max_u:.3g} V)",
                f"  max |y_float - y_double|          = {self.max_dy:.3e} m",
                f"  max |sigma| after t_F+0.1, float  = {self.max_sigma_float:.3e} m",
                f"  max |sigma| after t_F+0.1, double = {self.max_sigma_double:.3e} m",
                f"  below 1 mm: {'yes' if self.sigma_ok else 'NO'}"]


def compare(duration: float = 6.0, params: Params | None = None, kind: str = "proposed") -> Accuracy:
    """Closed loop of the float controller against the double one (harness.sil.CController)."""
    from harness import sil, simulate

    params = params if params is not None else params_mod.load()
    t_F = 2.0
    kw = dict(t_F=t_F, duration=duration, reference=simulate.SINE, force=simulate.PAPER_FORCE)
    f_ctrl = FloatCController(kind, fb=emit(params))
    d_ctrl = sil.CController(kind)
    rf = simulate.simulate(params, f_ctrl, label="float", **kw)
    rd = simulate.simulate(params, d_ctrl, label="double", **kw)
    after = rd.t > t_F + 0.1
    sig_f = np.abs(rf.x[:, 3] - rf.ref[:, 0])[after]
    sig_d = np.abs(rd.x[:, 3] - rd.ref[:, 0])[after]
    xd, xf = d_ctrl.x, f_ctrl.x
    rel = float(np.max(np.abs(xf - xd) / np.maximum(np.abs(xd), 1e-12)))
    return Accuracy(duration=duration, max_du=float(np.max(np.abs(rf.u - rd.u))),
                    max_dy=float(np.max(np.abs(rf.x[:, 3] - rd.x[:, 3]))),
                    max_sigma_float=float(sig_f.max()) if sig_f.size else math.nan,
                    max_sigma_double=float(sig_d.max()) if sig_d.size else math.nan, max_dstate_rel=rel,
                    max_u=float(np.max(np.abs(rd.u))))


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m codegen.single", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=FLOAT_DIR, help="output directory (default build/float)")
    ap.add_argument("--compare", action="store_true", help="closed loop float vs double on the paper experiment")
    ap.add_argument("--duration", type=float, default=6.0, help="closed-loop duration [s] for --compare")
    a = ap.parse_args(argv)
    fb = emit(out=a.out)
    print(f"wrote {fb.src}/ and {fb.shared.name} ({' '.join(FLOAT_FLAGS)})")
    if a.compare:
        print("\n".join(compare(a.duration).lines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
