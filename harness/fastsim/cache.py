"""Build and cache: generate C for a :class:`~harness.fastsim.layout.Config`, compile it with gcc.

The whole run (``harness.fastsim.model.build``) is code-generated to C and compiled with
:data:`DEFAULT_FLAGS` into ``build/fastsim/<hash of the source>/``, next to a ``meta.json``
(:class:`Meta`) that the loader (and every campaign worker) reads instead of rebuilding the model.
The simulated controller is the shipped one: the generated C is compiled as CasADi emits it, with
flags that do not change floating-point semantics. One binding differs from generated/'s build:
``fmin``/``fmax`` are inline functions with glibc's x86-64 results (``minsd``/``maxsd`` on ordered
operands, the non-NaN operand otherwise) instead of calls through the PLT, which cost 9 % of a run;
tests/test_fastsim.py checks them bit for bit against this machine's libm on signed zeros, NaN,
infinities and denormals, and a run's records against a libm-bound build of the same source.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca

from codegen.build import BUILD
from design.params import Params

from .layout import Config, c_param_names, input_names, rec_names, state_names
from .model import build

ROOT = Path(__file__).resolve().parents[2]
CACHE_DIR = BUILD / "fastsim"  # build/ of the source tree; of the current directory in an installed copy

# -fno-semantic-interposition lets gcc inline the generated helpers (casadi_sq, ...) in a -fPIC library;
# -fno-math-errno inlines sqrt (NaN semantics unchanged). No -march=native: a shared cache may serve other CPUs.
# glibc's x86-64 fmin/fmax, inline (see the module docstring); both-NaN returns x, a NaN either way.
INLINE_MINMAX = r"""#include <math.h>
static inline double fastsim_fmin(double x, double y) { double m = x < y ? x : y; return y != y ? x : m; }
static inline double fastsim_fmax(double x, double y) { double m = x > y ? x : y; return y != y ? x : m; }
#define fmin fastsim_fmin
#define fmax fastsim_fmax
"""
DEFAULT_FLAGS = ("-O3", "-fno-semantic-interposition", "-fno-math-errno")


@dataclass(frozen=True)
class Meta:
    """What a loader needs besides the library: stored as JSON next to it (workers read this)."""

    config: dict
    Ts: float
    state_names: list[str]
    rec_names: list[str]
    param_names: list[str]
    noise_names: list[str]
    source_hash: str
    par: list[float] = field(default_factory=list)
    tunables: list[tuple[str, int]] = field(default_factory=list)
    lib: str = ""
    extra: dict = field(default_factory=dict)


def compile_library(params: Params, cfg: Config, cache_dir: Path = CACHE_DIR, *, cc: str = "gcc",
                    flags: tuple[str, ...] = DEFAULT_FLAGS, inline_minmax: bool = True) -> Path:
    """Generate C for ``cfg``, compile it into ``cache_dir/<hash>/`` (if not there yet); return the .so path.

    The cache key is the SHA-256 of the generated source (plus the compiler flags and the layout's
    names), so any change of the controller, the plant or the parameters gives a new library.

    Parameters
    ----------
    params : Params
        Parameters of the controller and of the truth plant.
    cfg : Config
        What changes the generated code (controller kind, valve, sensors, length, sub-steps).
    cache_dir : Path
        Root of the cache.
    cc : str
        C compiler.
    flags : tuple of str
        Compiler flags (:data:`DEFAULT_FLAGS`).
    inline_minmax : bool
        Bind fmin/fmax to :data:`INLINE_MINMAX` (default) or to libm's functions.

    Returns
    -------
    Path
        The shared library.
    """
    fns = build(params, cfg)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("fastsim_run.c", {"with_header": False})
        cg.add(fns.run)
        cg.generate(tmp + os.sep)
        src = Path(tmp, "fastsim_run.c").read_text()
    src = f"/* harness.fastsim {json.dumps(asdict(cfg))} */\n" + (INLINE_MINMAX if inline_minmax else "") + src
    # why the names too: meta.json records them, and a renamed entry leaves the C source as it was
    # and the controller's default par: meta.json records it, and the source takes par as an input
    names = json.dumps([state_names(cfg.max_delay), rec_names(), c_param_names(cfg), input_names(cfg),
                        [float(v).hex() for v in fns.par]])
    key = hashlib.sha256((src + "\n" + cc + " " + " ".join(flags) + "\n" + names).encode()).hexdigest()[:16]
    out = Path(cache_dir) / key
    lib = out / "fastsim_run.so"
    meta_path = out / "meta.json"
    if lib.exists() and meta_path.exists():
        return lib
    out.mkdir(parents=True, exist_ok=True)
    (out / "fastsim_run.c").write_text(src)
    tmp_lib = out / f"fastsim_run.{os.getpid()}.so"  # why: concurrent builders must not load a half-written file
    subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(tmp_lib), str(out / "fastsim_run.c"), "-lm"],
                   check=True, capture_output=True, text=True)
    os.replace(tmp_lib, lib)
    meta = Meta(config=asdict(cfg), Ts=params.controller.Ts, state_names=list(state_names(cfg.max_delay)),
                rec_names=list(rec_names()), param_names=list(c_param_names(cfg)), noise_names=list(input_names(cfg)),
                source_hash=key, par=[float(v) for v in fns.par], tunables=[list(t) for t in fns.tunables],
                lib=str(lib))
    meta_path.write_text(json.dumps(asdict(meta), indent=1))
    return lib
