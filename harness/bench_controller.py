"""Time one controller step: in a C loop, through ctypes, and as the symbolic CasADi Function.

``python -m harness.bench_controller [--runs R] [--cc gcc|clang] [--kind proposed|ism]``

The C figure comes from a small benchmark program compiled here against the static
library with the strict flags (-O2), stepping along a canned trajectory (so the
branches vary as in a run) and timing with CLOCK_MONOTONIC. Every figure is the
median over ``runs`` repetitions of ns per step; the headroom is against the
sample period Ts.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from codegen import build
from codegen.generate import TARGETS
from design import control_law, params
from design.cli import Parser
from harness.sil import CController, SymbolicController

BENCH_DIR = build.BUILD / "bench"

# The C benchmark: $P is the prefix. A 1024-sample table of a smooth trajectory,
# replayed cyclically, feeds the step; `sink` keeps the result observable.
BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "$P.h"

#define N_TABLE 1024

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    long steps = argc > 1 ? strtol(argv[1], NULL, 10) : 100000;
    long runs = argc > 2 ? strtol(argv[2], NULL, 10) : 7;
    static $P_meas m[N_TABLE];
    static $P_ref r[N_TABLE];
    $P_state st;
    $P_output out;
    volatile double sink = 0.0;
    long i, k;
    double t0, t1;

    for (i = 0; i < N_TABLE; ++i) {
        double t = (double)i * $PU_TS;
        m[i].p_N = 4e5 + 2e5 * sin(7.0 * t);
        m[i].p_P = 4e5 - 2e5 * sin(7.0 * t);
        m[i].v = 0.3 * cos(5.0 * t);
        m[i].y = 0.03 * sin(5.0 * t);
        m[i].a = -7.5 * sin(5.0 * t);
        r[i].y_ref = 0.04 * sin(t);
        r[i].dy_ref = 0.04 * cos(t);
        r[i].ddy_ref = -0.04 * sin(t);
        r[i].dddy_ref = -0.04 * cos(t);
    }
    t0 = now_ns();
    for (k = 0; k < 1000; ++k) {
        $P_init(&st, $PU_T_F_NOMINAL, &m[k % N_TABLE], &r[k % N_TABLE]);
    }
    t1 = now_ns();
    printf("init %.3f\n", (t1 - t0) / 1000.0);
    for (i = 0; i < runs; ++i) {
        $P_init(&st, $PU_T_F_NOMINAL, &m[0], &r[0]);
        t0 = now_ns();
        for (k = 0; k < steps; ++k) {
            $P_step(&st, &m[k % N_TABLE], &r[k % N_TABLE], &out);
            sink += out.u;
        }
        t1 = now_ns();
        printf("step %.3f\n", (t1 - t0) / (double)steps);
    }
    return sink == 12345.678 ? 1 : 0;
}
"""


def c_bench(cc: str, prefix: str, steps: int, runs: int) -> tuple[list[float], float]:
    """(ns per step of each run, ns per init) from the compiled benchmark."""
    lib = build.ensure_built(cc)
    src = BENCH_DIR / f"bench_{prefix}.c"
    src.parent.mkdir(parents=True, exist_ok=True)
    src.write_text(BENCH_C.replace("$PU", prefix.upper()).replace("$P", prefix))
    exe = build.compile_program(cc, src, BENCH_DIR / f"bench_{prefix}_{cc}", lib)
    out = subprocess.run([str(exe), str(steps), str(runs)], check=True, capture_output=True, text=True).stdout
    step = [float(ln.split()[1]) for ln in out.splitlines() if ln.startswith("step ")]
    init = next(float(ln.split()[1]) for ln in out.splitlines() if ln.startswith("init "))
    return step, init


def trajectory(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The same canned trajectory as the C benchmark, as (meas[n, 5], ref[n, 4])."""
    t = np.arange(n) * params.load().controller.Ts
    meas = np.column_stack([4e5 + 2e5 * np.sin(7 * t), 4e5 - 2e5 * np.sin(7 * t), 0.3 * np.cos(5 * t),
                            0.03 * np.sin(5 * t), -7.5 * np.sin(5 * t)])
    ref = 0.04 * np.column_stack([np.sin(t), np.cos(t), -np.sin(t), -np.cos(t)])
    return meas, ref


def py_bench(step: Callable[[int], object], steps: int, runs: int) -> list[float]:
    """ns per call of ``step(k)`` over ``steps`` calls, for each of ``runs`` runs."""
    out = []
    for _ in range(runs):
        t0 = time.perf_counter_ns()
        for k in range(steps):
            step(k)
        out.append((time.perf_counter_ns() - t0) / steps)
    return out


def bench(kind: str, cc: str, runs: int, c_steps: int, py_steps: int) -> dict[str, list[float]]:
    """All figures for one controller, ns per step."""
    prefix = next(t.prefix for t in TARGETS if t.kind == kind)
    c_loop, c_init = c_bench(cc, prefix, c_steps, runs)
    meas, ref = trajectory(1024)
    ctrl = CController(kind, cc=cc)
    ctrl.init(params.load().controller.t_F, meas[0], ref[0])
    # The bare ctypes call: structs filled once, as a caller with its own buffers would.
    api, sp, mp, rp, op = ctrl.api, ctrl._sp, ctrl._mp, ctrl._rp, ctrl._op
    ctypes_raw = py_bench(lambda k: api.step(sp, mp, rp, op), py_steps, runs)
    ctypes_full = py_bench(lambda k: ctrl.step(meas[k % 1024], ref[k % 1024]), py_steps // 4, runs)
    sym = SymbolicController(kind)
    sym.init(params.load().controller.t_F, meas[0], ref[0])
    f, x = sym.ctrl.step, sym.x
    sym_raw = py_bench(lambda k: f.call([x, meas[k % 1024], ref[k % 1024]]), py_steps // 20, runs)
    sym_full = py_bench(lambda k: sym.step(meas[k % 1024], ref[k % 1024]), py_steps // 4, runs)
    return {"C loop (compiled benchmark)": c_loop, "ctypes call (prebuilt structs)": ctypes_raw,
            "CController.step (numpy in/out)": ctypes_full, "CasADi Function.call (numpy args)": sym_raw,
            "SymbolicController.step (buffers)": sym_full, "_init_c": [c_init]}


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.bench_controller", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="repetitions; the median is reported")
    ap.add_argument("--cc", default=None, help=f"compiler, one of {list(build.COMPILERS)} (default: first found)")
    ap.add_argument("--kind", choices=("proposed", "ism", "both"), default="both")
    ap.add_argument("--c-steps", type=int, default=200_000)
    ap.add_argument("--py-steps", type=int, default=20_000)
    a = ap.parse_args(argv)
    if a.runs < 1 or a.c_steps < 1 or a.py_steps < 20:
        ap.error("--runs >= 1, --c-steps >= 1, --py-steps >= 20")
    cc = a.cc or build.default_compiler()
    Ts_ns = params.load().controller.Ts * 1e9
    kinds = ("proposed", "ism") if a.kind == "both" else (a.kind,)
    print(f"{cc} ({build.compiler_version(cc)}), {' '.join(build.STRICT_FLAGS)}; median of {a.runs} runs; "
          f"period Ts = {Ts_ns / 1e6:g} ms")
    for kind in kinds:
        res = bench(kind, cc, a.runs, a.c_steps, a.py_steps)
        c_med = statistics.median(res["C loop (compiled benchmark)"])
        print(f"\n{kind} ({control_law.__name__}.build(params, {kind!r})):")
        print(f"  {'method':<34} {'ns/step':>11} {'x C loop':>9} {'% of Ts':>8} {'headroom':>10}")
        for name, vals in res.items():
            if name.startswith("_"):
                continue
            med = statistics.median(vals)
            print(f"  {name:<34} {med:>11.1f} {med / c_med:>9.1f} {100 * med / Ts_ns:>7.3f}% {Ts_ns / med:>9.0f}x")
        init = res["_init_c"][0]
        print(f"  {'C init (once, at t = 0)':<34} {init:>11.1f} {init / c_med:>9.1f} {100 * init / Ts_ns:>7.3f}% "
              f"{Ts_ns / init:>9.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
