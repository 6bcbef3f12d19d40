"""Time codegen.emit's kernels against CasADi's C of the same Functions (``python -m harness.bench_kernels``).

What is timed, per controller (codegen.generate.TARGETS), in ns per sample:

- **verdict + plan**: the two kernel calls of a sample on the normal path, called directly;
- **verdict + full**: the two of a sample on a rare path (the full step), called directly;
- **P_step**: the wrapped step (codegen.generate's ``P.c``: argument checks, the verdict, then plan
  or full, the result checks), once with each kernel inside.

The direct calls compare the C of the kernel bodies alone: both kernels with CasADi's evaluation
signature (``arg``/``res`` arrays, :func:`emitted`). In ``P_step`` each kernel has the interface the
wrapper calls (codegen.kernels.bindings: struct fields read and written directly): the emitted one
as generated/ ships it, CasADi's behind an adapter (:func:`adapter_source`) that fills the
``arg``/``res`` arrays from the same fields: a pointer per field, CasADi's calling convention.

How: one C program (:data:`BENCH`) holds both kernels, CasADi's CodeGenerator output with
codegen.kernels.CASADI_OPTIONS as ``P_cs_*`` and codegen.emit's text as ``P_em_*``, and two
copies of the wrapper, their API renamed apart (``cs_P_*``, ``em_P_*``), each with one of the
kernels in its translation unit. Everything is compiled with the library's strict flags (-O2);
the wrapper with CasADi's kernel also needs :data:`CASADI_KERNEL_FLAGS` (CasADi's entry points
leave ``iw``, ``w`` and ``mem`` unused; the emitted kernel compiles with the full flags). The six
loops run interleaved in one process, the order rotating from one repetition to the next, so
drift and noise hit both kernels alike; each figure is the median over the repetitions. The
samples are a synthetic trajectory (:func:`synthetic_trajectory`: a chamber swing, a far start,
faults at times) with the kernels' state chained as the wrapper chains it (init, then plan or
full as the verdict says), computed beforehand by CasADi's SX virtual machine.

The helpers (the Functions, both kernels' text, the wrapper's sources with either kernel, the
trajectory) are also those of tests/test_emit.py, whose bit-for-bit checks compare the same two
kernels. ``harness.bench_controller`` prints :func:`section` for each controller.
"""

from __future__ import annotations

import functools
import json
import re
import struct
import subprocess
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from string import Template

import casadi as ca
import numpy as np

from codegen import build, emit, kernels
from codegen import generate as gen
from codegen.layout import layout
from design import control_law as cl
from design import params, tunable

P = params.load()
CP = P.controller
PREFIXES = tuple(t.prefix for t in gen.TARGETS)
KIND = {t.prefix: t.kind for t in gen.TARGETS}
PREFIX = {t.kind: t.prefix for t in gen.TARGETS}
KERNELS = ("init", "verdict", "plan", "full")
# Added to the strict flags where the wrapper is compiled with CasADi's kernel (iw, w, mem unused there).
CASADI_KERNEL_FLAGS = ("-Wno-unused-parameter",)
BENCH_DIR = build.BUILD / "bench" / "kernels"
DBL_MAX = sys.float_info.max
# Edge values injected into random fields: NaN (with a payload too), infinities, zeros of both signs,
# the double and float extremes and subnormals, and the integers the counters meet.
EDGES = (np.nan, struct.unpack("<d", struct.pack("<Q", 0x7FF8000000000123))[0], -np.nan, np.inf, -np.inf, 0.0,
         -0.0, 1e300, -1e300, DBL_MAX, -DBL_MAX, 5e-324, -1e-310, 3.5e38, -3.5e38, 1e-40, 1e-45, 2.0**63, 8388608.0,
         0.5, -1.0)


# --- the Functions and both kernels' text ------------------------------------------------------------


@functools.cache
def functions(prefix: str) -> dict[str, ca.Function]:
    """The four per-field kernels of a controller, as codegen.kernels.generate emits them.

    Parameters
    ----------
    prefix : str
        The controller's C prefix (``pt3sm``, ``ism3``).

    Returns
    -------
    dict of str to casadi.Function
        "init", "verdict", "plan", "full" -> SX Function (named ``<prefix>_cs_<kernel>``).
    """
    return kernels.functions(cl.build(P, KIND[prefix]), layout(P, KIND[prefix]), f"{prefix}_cs")


@functools.cache
def casadi_kernel(prefix: str, real: str) -> str:
    """CasADi's own C of the same Functions: the cross-check build (float: rewritten as codegen.single does).

    CasADi's CodeGenerator with codegen.kernels' options (CASADI_OPTIONS);
    called here directly, so the comparison does not depend on what codegen.kernels.generate emits.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    real : str
        "double" or "float".

    Returns
    -------
    str
        The C text; entry points ``<prefix>_cs_init``, ``_verdict``, ``_plan``, ``_full``.
    """
    from codegen import single  # why here: only the float variant needs it

    gen_ = ca.CodeGenerator(f"{prefix}_kernel.inc",
                            {**kernels.CASADI_OPTIONS, "casadi_real": real, "prefix": f"{prefix}_cs_"})
    for f in functions(prefix).values():
        gen_.add(f)
    text = gen_.dump()
    return single.to_float_source(text) if real == "float" else text


@functools.cache
def emitted(prefix: str, real: str, k: str | None = None) -> str:
    """The emitted kernels (codegen.emit.kernel_source) of the same Functions.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    real : str
        "double" or "float".
    k : str, optional
        Prefix of the entry points ``<k>_<kernel>`` (default ``<prefix>_em``; ``<prefix>_cs`` is the
        wrapper's).

    Returns
    -------
    str
        The C text.
    """
    return emit.kernel_source(functions(prefix), k or f"{prefix}_em", real)


def nnz_in(f: ca.Function) -> list[int]:
    """The number of nonzeros of each input of ``f``.

    Parameters
    ----------
    f : casadi.Function
        A kernel.

    Returns
    -------
    list of int
        ``f.nnz_in(i)`` for each input ``i``.
    """
    return [f.nnz_in(i) for i in range(f.n_in())]


def nnz_out(f: ca.Function) -> list[int]:
    """The number of nonzeros of each output of ``f``.

    Parameters
    ----------
    f : casadi.Function
        A kernel.

    Returns
    -------
    list of int
        ``f.nnz_out(i)`` for each output ``i``.
    """
    return [f.nnz_out(i) for i in range(f.n_out())]


@functools.cache
def sizes(prefix: str) -> dict[str, int]:
    """The flat sizes of the kernels' vectors, after checking their argument orders.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.

    Returns
    -------
    dict of str to int
        "x" (state), "m" (meas), "r" (ref), "p" (run-time parameters): reals in each.
    """
    fns, lay = functions(prefix), layout(P, KIND[prefix])
    n_x, n_m, n_r, n_p = (sum(fl.size for fl in fs) for fs in (lay.x, lay.meas, lay.ref, lay.par))
    assert n_x == len(cl.STATE_NAMES)
    init, plan = fns["init"], fns["plan"]
    assert sum(nnz_in(init)) == 1 + n_m + n_r + n_p and sum(nnz_out(init)[:-1]) == n_x
    for name in ("verdict", "plan", "full"):
        assert nnz_in(fns[name]) == nnz_in(fns["verdict"]) and sum(nnz_in(fns[name])) == n_x + n_m + n_r + n_p
    assert nnz_out(plan) == nnz_out(fns["full"]) and sum(nnz_out(plan)[1:1 + len(lay.x)]) == n_x
    return {"x": n_x, "m": n_m, "r": n_r, "p": n_p}


def par_vector(prefix: str) -> np.ndarray:
    """The default run-time parameters, flat in the kernels' order.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.

    Returns
    -------
    numpy.ndarray
        design.tunable's values of the parameter file, field after field of the layout's ``par``.
    """
    lay, values = layout(P, KIND[prefix]), tunable.values(P, KIND[prefix])
    parts = [np.atleast_1d(np.asarray(values[fl.name], dtype=float)) for fl in lay.par]
    assert [len(v) for v in parts] == [fl.size for fl in lay.par]
    return np.concatenate(parts)


def perturbed(rng: np.random.Generator, v: np.ndarray, p_edge: float = 0.5) -> np.ndarray:
    """``v`` with, at times, 1-4 entries replaced by edge values (:data:`EDGES`).

    Parameters
    ----------
    rng : numpy.random.Generator
        The random stream.
    v : numpy.ndarray
        The vector (not modified).
    p_edge : float, optional
        The probability that any entry is replaced.

    Returns
    -------
    numpy.ndarray
        A copy of ``v``, perturbed or not.
    """
    v = v.copy()
    if rng.random() < p_edge:
        for i in rng.integers(0, len(v), int(rng.integers(1, 5))):
            v[i] = EDGES[int(rng.integers(len(EDGES)))]
    return v


def synthetic_trajectory(rng: np.random.Generator, n: int) -> Iterator[np.ndarray]:
    """meas + ref per sample: a chamber swing and a far start (saturation, both signs), with faults at times.

    Parameters
    ----------
    rng : numpy.random.Generator
        The random stream (frequencies, amplitude, which samples are faulty).
    n : int
        The number of samples.

    Yields
    ------
    numpy.ndarray
        meas (p_N, p_P, v, y, a) and ref (y_ref and three derivatives) of one sample, 9 reals; 2 % of
        the samples with edge values (NaN, Inf, out of range, a reference jump).
    """
    w_p, w_y, amp = rng.uniform(10, 40), rng.uniform(5, 25), rng.uniform(0.01, 0.07)
    for k in range(n):
        t = k * CP.Ts
        y = amp * np.cos(w_y * t)
        m = np.array([4e5 + 2.5e5 * np.sin(w_p * t), 4e5 - 2.5e5 * np.sin(w_p * t), -amp * w_y * np.sin(w_y * t), y,
                      -amp * w_y**2 * np.cos(w_y * t)])
        r = 0.04 * np.array([np.sin(t), np.cos(t), -np.sin(t), -np.cos(t)])
        if rng.random() < 0.02:  # a fault sample: NaN, Inf, out of range, a reference jump
            mr = perturbed(rng, np.concatenate([m, r]), 1.0)
            m, r = mr[:5], mr[5:]
        yield np.concatenate([m, r])


# --- the wrapper with either kernel --------------------------------------------------------------------


def wrapper_sources(prefix: str, real: str) -> dict[str, str]:
    """``P.h``, ``P.c`` and ``P_kernel.inc`` as codegen.generate renders them now (float: as codegen.single).

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    real : str
        "double" or "float".

    Returns
    -------
    dict of str to str
        File name -> text (a new dict each call; rendered once per process).
    """
    return dict(_rendered(prefix, real))


@functools.cache
def _rendered(prefix: str, real: str) -> tuple[tuple[str, str], ...]:
    from codegen import single

    target = next(t for t in gen.TARGETS if t.prefix == prefix)
    _, files = gen.render_controller(P, target, gen.params_digest(P), gen.source_name(P), real=real)
    return tuple((n, single.to_float_source(t) if real == "float" else t) for n, t in files.items())


def with_kernel(files: dict[str, str], prefix: str, kernel: str) -> dict[str, str]:
    """The rendered tree with ``kernel`` in ``P_kernel.inc``, after the banner the generator gives it.

    Parameters
    ----------
    files : dict of str to str
        :func:`wrapper_sources`.
    prefix : str
        The controller's C prefix.
    kernel : str
        The kernel's C text (entry points ``<prefix>_cs_*``, as the wrapper calls them).

    Returns
    -------
    dict of str to str
        A new tree; ``files`` is not modified.
    """
    old = files[f"{prefix}_kernel.inc"]
    end = old.find("*/\n", old.find("Included by"))
    return {**files, f"{prefix}_kernel.inc": (old[:end + 3] if end >= 0 else "") + kernel}


@functools.cache
def bindings(prefix: str) -> dict[str, emit.Binding]:
    """The kernels' C interfaces in the wrapper (codegen.kernels.bindings of the controller's layout).

    Parameters
    ----------
    prefix : str
        The controller's C prefix (also that of the API's types).

    Returns
    -------
    dict of str to codegen.emit.Binding
        "init", "verdict", "plan", "full".
    """
    return kernels.bindings(layout(P, KIND[prefix]), prefix)


@functools.cache
def emitted_bound(prefix: str, real: str) -> str:
    """The emitted kernels with the wrapper's interface (:func:`bindings`), entry points ``<prefix>_cs_*``.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    real : str
        "double" or "float".

    Returns
    -------
    str
        The C text codegen.generate puts in ``P_kernel.inc`` (after its banner).
    """
    return emit.kernel_source(functions(prefix), f"{prefix}_cs", real, bindings(prefix))


def with_emitted_kernel(files: dict[str, str], prefix: str, real: str) -> dict[str, str]:
    """The rendered tree with the emitted kernel (:func:`emitted_bound`), as the wrapper calls it.

    Parameters
    ----------
    files : dict of str to str
        :func:`wrapper_sources`.
    prefix : str
        The controller's C prefix.
    real : str
        "double" or "float".

    Returns
    -------
    dict of str to str
        The tree (the rendered one when codegen.generate emits this kernel); compiles with the strict flags.
    """
    return with_kernel(files, prefix, emitted_bound(prefix, real))


def _address(entries: tuple[str, ...]) -> str:
    """A pointer to the first of ``entries``, C expressions of consecutive reals (``x->delta[0]``, ...)."""
    first = entries[0]
    if len(entries) > 1:
        m = re.fullmatch(r"(.+)\[(\d+)\]", first)
        assert m is not None and all(e == f"{m[1]}[{int(m[2]) + j}]" for j, e in enumerate(entries)), entries
    return first[1:] if first.startswith("*") else f"&{first}"


def casadi_renamed(text: str, prefix: str) -> str:
    """CasADi's kernel text with its entry points ``<prefix>_cs_<kernel>*`` renamed ``<prefix>_casadi_<kernel>*``.

    Parameters
    ----------
    text : str
        CasADi's CodeGenerator output (:func:`casadi_kernel`).
    prefix : str
        The controller's C prefix.

    Returns
    -------
    str
        The text, so that :func:`adapter_source` can define ``<prefix>_cs_<kernel>`` in front of it.
    """
    return re.sub(rf"\b{prefix}_cs_({'|'.join(KERNELS)})", rf"{prefix}_casadi_\1", text)


def adapter_source(prefix: str, binds: Mapping[str, emit.Binding]) -> str:
    """CasADi's kernels behind the wrapper's interface: per kernel, ``arg``/``res`` filled from the bound fields.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    binds : mapping of str to codegen.emit.Binding
        Kernel name -> its interface (:func:`bindings`).

    Returns
    -------
    str
        C text defining ``CASADI_SYMBOL_EXPORT void <prefix>_cs_<name>(<binding.params>)`` for each
        kernel, which points ``arg[i]`` and ``res[i]`` at the fields of input and output ``i`` (each a run
        of consecutive reals) and calls ``<prefix>_casadi_<name>(arg, res, NULL, NULL, 0)``
        (:func:`casadi_renamed`): CasADi's calling convention behind the emitted kernels' interface.
    """
    parts = [f"/* CasADi's kernels {prefix}_casadi_* behind the interface the wrapper calls "
             "(harness/bench_kernels.py). */"]
    for name, b in binds.items():
        parts += [f"CASADI_SYMBOL_EXPORT void {prefix}_cs_{name}({b.params})", "{",
                  f"    const casadi_real *arg[{len(b.inputs)}];", f"    casadi_real *res[{len(b.outputs)}];"]
        parts += [f"    arg[{i}] = {_address(v)};" for i, v in enumerate(b.inputs)]
        parts += [f"    res[{i}] = {_address(v)};" for i, v in enumerate(b.outputs)]
        parts += [f"    (void){prefix}_casadi_{name}(arg, res, NULL, NULL, 0);", "}"]
    return "\n".join(parts) + "\n"


def with_casadi_kernel(files: dict[str, str], prefix: str, real: str) -> dict[str, str]:
    """The rendered tree with CasADi's kernel behind the wrapper's interface (:func:`adapter_source`).

    Parameters
    ----------
    files : dict of str to str
        :func:`wrapper_sources`.
    prefix : str
        The controller's C prefix.
    real : str
        "double" or "float".

    Returns
    -------
    dict of str to str
        The tree; compile it with :data:`CASADI_KERNEL_FLAGS` added to the strict flags.
    """
    kernel = casadi_renamed(casadi_kernel(prefix, real), prefix) + "\n" + adapter_source(prefix, bindings(prefix))
    return with_kernel(files, prefix, kernel)


# --- the benchmark -------------------------------------------------------------------------------------

BENCH = Template(r"""/* Both kernels (${P}_cs_*: CasADi, ${P}_em_*: emitted) and both wrapped steps, interleaved. */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "${P}.h"

#define CASADI_SYMBOL_EXPORT static inline
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#include "cs_kernel.inc"
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif
#include "em_kernel.inc"

extern const ${P}_params cs_${P}_params_default, em_${P}_params_default;
uint32_t cs_${P}_init(${P}_state *state, const ${P}_params *par, ${P}_real t_F, const ${P}_meas *meas,
                      const ${P}_ref *ref);
uint32_t em_${P}_init(${P}_state *state, const ${P}_params *par, ${P}_real t_F, const ${P}_meas *meas,
                      const ${P}_ref *ref);
uint32_t cs_${P}_step(${P}_state *state, const ${P}_meas *meas, const ${P}_ref *ref, ${P}_output *out);
uint32_t em_${P}_step(${P}_state *state, const ${P}_meas *meas, const ${P}_ref *ref, ${P}_output *out);

#define N_STEP_IN $N_STEP_IN
#define N_ARG $N_STEP_ARG
#define N_RES $N_PLAN_RES
#define N_OUT $N_OUT
#define N_S $N_SAMPLES
#define REPS $REPS
static const int step_arg[] = {$STEP_ARG};
static const int plan_res[] = {$PLAN_RES};
static casadi_real in[N_S][N_STEP_IN];
static ${P}_meas meas[N_S];
static ${P}_ref ref[N_S];
volatile casadi_real sink;

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* ns per sample of: 0 CasADi verdict+plan, 1 emitted verdict+plan, 2 CasADi verdict+full, 3 emitted, over N_S. */
static double kernels(int which)
{
    const casadi_real *arg[N_ARG];
    casadi_real *res[N_RES], out[N_OUT], normal = 0.0, acc = 0.0;
    double t0;
    int s, i, off;
    for (i = 0, off = 0; i < N_RES; i++) {
        res[i] = out + off;
        off += plan_res[i];
    }
    t0 = now();
    for (s = 0; s < N_S; s++) {
        casadi_real *rv[1];
        for (i = 0, off = 0; i < N_ARG; i++) {
            arg[i] = in[s] + off;
            off += step_arg[i];
        }
        rv[0] = &normal;
        switch (which) {
        case 0: (void)${P}_cs_verdict(arg, rv, 0, 0, 0); (void)${P}_cs_plan(arg, res, 0, 0, 0); break;
        case 1: (void)${P}_em_verdict(arg, rv, 0, 0, 0); (void)${P}_em_plan(arg, res, 0, 0, 0); break;
        case 2: (void)${P}_cs_verdict(arg, rv, 0, 0, 0); (void)${P}_cs_full(arg, res, 0, 0, 0); break;
        default: (void)${P}_em_verdict(arg, rv, 0, 0, 0); (void)${P}_em_full(arg, res, 0, 0, 0); break;
        }
        acc += out[0] + normal;
    }
    sink = acc;
    return (now() - t0) / N_S;
}

/* ns per sample of the wrapped step (verdict, then plan or full), 4 CasADi's kernel, 5 the emitted one. */
static double steps(int which)
{
    ${P}_state st;
    ${P}_output out;
    double t0, acc = 0.0;
    int s;
    const ${P}_params *par = (which == 4) ? &cs_${P}_params_default : &em_${P}_params_default;
    (void)((which == 4) ? cs_${P}_init(&st, par, $T_F, &meas[0], &ref[0])
                        : em_${P}_init(&st, par, $T_F, &meas[0], &ref[0]));
    t0 = now();
    for (s = 0; s < N_S; s++) {
        acc += (double)((which == 4) ? cs_${P}_step(&st, &meas[s], &ref[s], &out)
                                     : em_${P}_step(&st, &meas[s], &ref[s], &out));
        acc += out.u;
    }
    sink = (casadi_real)acc;
    return (now() - t0) / N_S;
}

int main(int argc, char **argv)
{
    static double t[6][REPS];
    double buf[N_STEP_IN + 9];
    int s, i, r;
    FILE *f;
    if (argc != 2 || (f = fopen(argv[1], "rb")) == NULL) {
        return 2;
    }
    for (s = 0; s < N_S; s++) {
        if (fread(buf, sizeof(double), N_STEP_IN + 9, f) != N_STEP_IN + 9) {
            return 2;
        }
        for (i = 0; i < N_STEP_IN; i++) {
            in[s][i] = (casadi_real)buf[i];
        }
        memcpy(&meas[s], buf + N_STEP_IN, sizeof(double) * 5); /* double build: the structs are 5 and 4 reals */
        memcpy(&ref[s], buf + N_STEP_IN + 5, sizeof(double) * 4);
    }
    fclose(f);
    for (r = 0; r < REPS; r++) { /* interleaved, the order rotating, so drift and noise hit both alike */
        for (i = 0; i < 6; i++) {
            int w = (i + r) % 6;
            t[w][r] = (w < 4) ? kernels(w) : steps(w);
        }
    }
    for (i = 0; i < 6; i++) {
        qsort(t[i], REPS, sizeof(double), cmp);
    }
    printf("{\"casadi_normal\": %.2f, \"emitted_normal\": %.2f, \"casadi_full\": %.2f, \"emitted_full\": %.2f, "
           "\"casadi_step\": %.2f, \"emitted_step\": %.2f}\n",
           t[0][REPS / 2], t[1][REPS / 2], t[2][REPS / 2], t[3][REPS / 2], t[4][REPS / 2], t[5][REPS / 2]);
    return 0;
}
""")


def _chained_inputs(prefix: str, n_samples: int) -> np.ndarray:
    """Per sample: the step kernels' flat input (state, meas, ref, par) and meas + ref, the state chained.

    The trajectory's non-finite measurements are zeroed first (a NaN state would take the same path
    on every later sample); the state follows init, then plan or full as the verdict says, by
    CasADi's SX virtual machine.
    """
    fns, n = functions(prefix), sizes(prefix)
    rng = np.random.default_rng(3)
    mr = np.array(list(synthetic_trajectory(rng, n_samples)))
    mr[:, :5] = np.where(np.isfinite(mr[:, :5]), mr[:, :5], 0.0)
    par = par_vector(prefix)

    def flat(res: list) -> np.ndarray:
        return np.concatenate([np.asarray(v.full(), dtype=float).ravel(order="F") for v in res])

    def split(v: np.ndarray, f: ca.Function) -> list[np.ndarray]:
        return np.split(v, np.cumsum(nnz_in(f))[:-1])

    x = flat(fns["init"].call(split(np.concatenate([[CP.t_F], mr[0], par]), fns["init"])))[:n["x"]]
    rows = []
    for s in range(n_samples):
        v = np.concatenate([x, mr[s], par])
        rows.append(np.concatenate([v, mr[s]]))
        args = split(v, fns["plan"])
        normal = float(flat(fns["verdict"].call(args))[0]) != 0.0
        x = flat(fns["plan" if normal else "full"].call(args))[1:1 + n["x"]]
    return np.array(rows)


def bench(prefix: str, d: Path, reps: int = 301, n_samples: int = 500, cc: str | None = None) -> dict[str, float]:
    """Median ns per sample, same program and run: CasADi's and the emitted kernels, and the wrapped step.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    d : Path
        A scratch directory (created; the sources, objects, program and input file go there).
    reps, n_samples : int
        Repetitions (the median is over them) and samples per repetition.
    cc : str, optional
        Compiler (default: codegen.build's first).

    Returns
    -------
    dict of str to float
        ``casadi_normal``, ``emitted_normal`` (verdict + plan), ``casadi_full``, ``emitted_full``
        (verdict + full), ``casadi_step``, ``emitted_step`` (``P_step`` with either kernel): median ns
        per sample.
    """
    cc = cc or build.default_compiler()
    fns = functions(prefix)
    rows = _chained_inputs(prefix, n_samples)
    # Two wrappers, their API renamed apart, each with its kernel.
    files = wrapper_sources(prefix, "double")
    objs = []
    d.mkdir(parents=True, exist_ok=True)
    trees = {"cs": (with_casadi_kernel(files, prefix, "double"), CASADI_KERNEL_FLAGS),
             "em": (with_emitted_kernel(files, prefix, "double"), ())}
    for tag, (tree, extra) in trees.items():
        sub = d / tag
        sub.mkdir(exist_ok=True)
        for name, text in tree.items():
            (sub / name).write_text(text)
        renames = [f"-D{prefix}_{a}={tag}_{prefix}_{a}" for a in gen.API_NAMES]
        obj = d / f"{tag}.o"
        build.run([cc, *build.STRICT_FLAGS, *extra, *renames, f"-I{sub}", "-c", sub / f"{prefix}.c", "-o", obj])
        objs.append(obj)
    (d / "cs_kernel.inc").write_text(casadi_kernel(prefix, "double"))
    (d / "em_kernel.inc").write_text(emitted(prefix, "double"))
    src = BENCH.substitute(P=prefix, N_STEP_IN=sum(nnz_in(fns["plan"])), N_STEP_ARG=fns["plan"].n_in(),
                           N_PLAN_RES=fns["plan"].n_out(), N_OUT=sum(nnz_out(fns["plan"])), N_SAMPLES=n_samples,
                           REPS=reps, STEP_ARG=", ".join(map(str, nnz_in(fns["plan"]))),
                           PLAN_RES=", ".join(map(str, nnz_out(fns["plan"]))), T_F=repr(CP.t_F))
    (d / "bench.c").write_text(src)
    exe = d / "bench"
    build.run([cc, *build.STRICT_FLAGS, f"-I{d}", f"-I{d / 'cs'}", d / "bench.c", *objs, "-o", exe, *build.LIBS])
    (d / "in.bin").write_bytes(np.ascontiguousarray(rows, dtype="<f8").tobytes())
    out = subprocess.run([str(exe), str(d / "in.bin")], check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def section(t: dict[str, float], reps: int, n_samples: int, indent: str = "  ") -> str:
    """The figures of :func:`bench` as a short table: ns per sample of both kernels and their ratio.

    Parameters
    ----------
    t : dict of str to float
        What :func:`bench` returned.
    reps, n_samples : int
        The repetitions and samples it ran (for the heading).
    indent : str, optional
        Prefix of every line.

    Returns
    -------
    str
        A heading, what was run, and one line each for verdict + plan, verdict + full and the wrapped
        ``P_step``: both kernels' ns per sample and the ratio emitted / CasADi.
    """
    rows = (("verdict + plan (normal path)", "normal"), ("verdict + full (rare path)", "full"),
            ("P_step, wrapped (the trajectory)", "step"))
    lines = ["kernels: emitted vs CasADi's C of the same Functions (same wrapper, same program, interleaved, medians)",
             f"  {reps} repetitions x {n_samples} samples of a synthetic trajectory (harness.bench_kernels); the",
             "  kernels called directly with arg/res arrays; P_step with each kernel in the wrapper's interface",
             "  (CasADi's through an adapter that points arg/res at the fields: a pointer per field)",
             f"  {'ns/sample':<34} {'emitted':>9} {'CasADi':>9} {'emitted/CasADi':>15}"]
    for label, key in rows:
        em, cs = t[f"emitted_{key}"], t[f"casadi_{key}"]
        lines.append(f"  {label:<34} {em:>9.1f} {cs:>9.1f} {em / cs:>15.3f}")
    return "\n".join(indent + ln for ln in lines)


def main(argv: list[str] | None = None) -> int:
    """Print :func:`section` for each controller (``python -m harness.bench_kernels``).

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``): ``--reps``, ``--samples``, ``--cc``.

    Returns
    -------
    int
        0.
    """
    from codegen.cli import Parser, int_at_least

    ap = Parser(prog="python -m harness.bench_kernels", description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int_at_least(1), default=301, help="repetitions; the median is reported")
    ap.add_argument("--samples", type=int_at_least(1), default=500, help="samples of the trajectory per repetition")
    ap.add_argument("--cc", choices=build.COMPILERS, default=None, help="compiler (default: the first found)")
    a = ap.parse_args(argv)
    cc = a.cc or build.default_compiler()
    print(f"{cc} ({build.compiler_version(cc)}), {' '.join(build.STRICT_FLAGS)}")
    for prefix in PREFIXES:
        t = bench(prefix, BENCH_DIR / prefix, a.reps, a.samples, cc)
        print(f"\n{KIND[prefix]} ({prefix}):\n{section(t, a.reps, a.samples)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
