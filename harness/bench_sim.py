"""Benchmark of three closed-loop simulators on one paper experiment (``python -m harness.bench_sim``).

1. ``fast``: the compiled simulator (harness.fastsim), one C call per run;
2. ``reference``: harness.simulate.simulate (CVODES, RTOL/ATOL of the harness, per-sample reset);
3. ``scipy``: what a user writes first: per-sample ``scipy.integrate.solve_ivp`` (RK45) on the numeric
   truth rhs (a CasADi Function called from Python) with the CasADi controller step.

Experiment: proposed controller, poly valve, y_ref = 0.04 sin t, F_ext = 500 sin(0.5 t), t_F = 2 s,
20 s, sensors ``--sensors``: ``ideal`` (default) or ``bench`` (``harness.simulate.Sensors.bench`` of the
parameter file, seed 0; every simulator reads the same noise stream, the fast one through
``harness.fastsim.sensor_inputs``). Reported: median wall time, simulated seconds per wall second, ratios, the
maximum position difference to the reference, and the peak resident memory of the process doing
the runs (each simulator runs in its own fresh process; "delta" is over the same process after
imports and set-up, before the first timed run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from design.cli import Parser

SIMULATORS = ("fast", "reference", "scipy")
SCIPY_RTOL = 1e-6  # solve_ivp tolerances a first-time user picks (defaults are 1e-3 / 1e-6)
SCIPY_ATOL = 1e-9
FAST_DECIMATION = 10  # the fast simulator records every 10th sample (as in campaigns); accuracy is compared there


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _sensors(params, kind: str):
    """The sensors of every simulator in this benchmark (a fresh object: it holds the noise generator)."""
    from harness import simulate as sim

    if kind not in sim.SENSOR_KINDS:
        raise ValueError(f"sensors {kind!r}: allowed are {sim.SENSOR_KINDS}")
    return sim.Sensors.bench(params, seed=0) if kind == "bench" else sim.Sensors()


def _scipy_run(params, duration: float, sensors: str = "ideal") -> tuple[np.ndarray, np.ndarray]:
    """Per-sample solve_ivp with the numeric rhs; the controller is the CasADi step (not compiled)."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    from design.plant import truth_rhs
    from harness import simulate as sim

    x_s, u_s, F_s = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("F")
    rhs = ca.Function("rhs", [x_s, u_s, F_s], [truth_rhs(params, x_s, u_s, F_s, "poly")])
    ctrl = sim.SymbolicController(params, "proposed")
    Ts = params.controller.Ts
    n = int(round(duration / Ts))
    force, ref = sim.PAPER_FORCE, sim.SINE
    p0 = sim.leak_equilibrium(params, "poly")
    x = np.array([p0, p0, 0.0, 0.0])
    ys = np.zeros(n)
    sens = _sensors(params, sensors)
    for k in range(n):
        t = k * Ts
        a = float(rhs(x, 0.0, force.value(t))[2])
        meas = sens.measure(x, a)
        r = ref(t)
        if k == 0:
            ctrl.init(2.0, meas, r)
        u, _ = ctrl.step(meas, r)
        ys[k] = x[3]
        sol = solve_ivp(lambda tt, xx, u=u: np.asarray(rhs(xx, u, force.value(tt))).ravel(), (t, t + Ts), x,
                        method="RK45", rtol=SCIPY_RTOL, atol=SCIPY_ATOL)
        x = sol.y[:, -1]
    return np.arange(n) * Ts, ys


def run_one(name: str, duration: float, repeats: int, out: Path, sensors: str = "ideal") -> dict:
    """Time ``repeats`` runs of simulator ``name`` in this process; save the last trajectory to ``out``."""
    from design.params import load
    from harness import fastsim as fs
    from harness import simulate as sim

    params = load()
    Ts = params.controller.Ts
    n = int(round(duration / Ts))
    info: dict = {"name": name, "repeats": repeats, "sensors": sensors}
    if name == "fast":
        t0 = time.perf_counter()
        fsim = fs.FastSim.load(params, fs.Config(kind="proposed", valve="poly", sensors=sensors, n_samples=n,
                                                 decimation=FAST_DECIMATION))
        info["build_s"] = time.perf_counter() - t0  # generation + gcc, or cache hit
        kw, noise = fs.sensor_inputs(_sensors(params, sensors), n)
        p = fs.default_inputs(params, t_F=2.0, **kw)

        def once() -> np.ndarray:
            return fsim.run(p, noise).y
    elif name == "reference":
        def once() -> np.ndarray:
            return sim.simulate(params, sim.SymbolicController(params, "proposed"), t_F=2.0, duration=duration,
                                reference=sim.SINE, valve="poly", sensors=_sensors(params, sensors)).x[:, 3]
    elif name == "scipy":
        def once() -> np.ndarray:
            return _scipy_run(params, duration, sensors)[1]
    else:
        raise ValueError(f"simulator {name!r}: allowed are {SIMULATORS}")
    info["rss_setup_mb"] = _maxrss_mb()
    times, cpu = [], []
    y = np.zeros(n)
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        y = once()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    info["times_s"] = times
    info["median_s"] = float(np.median(times))
    info["median_cpu_s"] = float(np.median(cpu))
    info["rss_peak_mb"] = _maxrss_mb()
    info["duration"] = duration
    if name == "fast":  # why: timing a run whose integration broke would benchmark garbage
        info["sim_failed"] = bool(fsim.run(p, noise).sim_failed)
    np.save(out, y)
    return info


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.bench_sim", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--fast-repeats", type=int, default=21)
    ap.add_argument("--reference-repeats", type=int, default=3)
    ap.add_argument("--scipy-repeats", type=int, default=1)
    ap.add_argument("--only", choices=SIMULATORS, nargs="*", default=list(SIMULATORS))
    ap.add_argument("--sensors", choices=("ideal", "bench"), default="ideal",
                    help="ideal: exact state (default); bench: [sensors] of the parameter file, seed 0")
    ap.add_argument("--one", choices=SIMULATORS, help=argparse.SUPPRESS)  # internal: run in a child process
    ap.add_argument("--repeats", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        info = run_one(args.one, args.duration, args.repeats, args.out, args.sensors)
        print(json.dumps(info))
        return 0

    repeats = {"fast": args.fast_repeats, "reference": args.reference_repeats, "scipy": args.scipy_repeats}
    order = ["reference"] + [s for s in args.only if s != "reference"]  # the reference is the accuracy yardstick
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in order:
            out = Path(tmp, f"{name}.npy")
            print(f"running {name} x {repeats[name]} ...", file=sys.stderr, flush=True)
            cp = subprocess.run([sys.executable, "-m", "harness.bench_sim", "--one", name, "--duration",
                                 str(args.duration), "--repeats", str(repeats[name]), "--out", str(out),
                                 "--sensors", args.sensors],
                                check=True, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
            results[name] = json.loads(cp.stdout.strip().splitlines()[-1])
            results[name]["y"] = np.load(out)
    y_ref = results["reference"]["y"]
    t_ref = results["reference"]["median_s"]
    print(f"\nOne paper experiment: proposed, poly valve, 0.04 sin t, 500 sin(0.5 t) N, t_F = 2 s, "
          f"{args.duration:g} s simulated, {args.sensors} sensors; medians.")
    hdr = (f"{'simulator':<11}{'runs':>5}{'median [s]':>12}{'cpu [s]':>10}{'sim s / wall s':>16}{'vs reference':>14}"
           f"{'vs scipy':>10}{'max|dy| [m]':>13}{'peak RSS [MB]':>15}{'delta [MB]':>12}")
    print(hdr)
    print("-" * len(hdr))
    t_scipy = results.get("scipy", {}).get("median_s")
    for name in order:
        r = results[name]
        step = len(y_ref) // len(r["y"])  # the fast simulator's records are decimated
        dy = float(np.max(np.abs(r["y"] - y_ref[::step])))
        vs_scipy = f"{t_scipy / r['median_s']:.1f}x" if t_scipy else "-"
        print(f"{name:<11}{r['repeats']:>5}{r['median_s']:>12.4f}{r['median_cpu_s']:>10.4f}"
              f"{args.duration / r['median_s']:>16.1f}"
              f"{t_ref / r['median_s']:>13.1f}x{vs_scipy:>10}{dy:>13.2e}{r['rss_peak_mb']:>15.1f}"
              f"{r['rss_peak_mb'] - r['rss_setup_mb']:>12.1f}")
    if results.get("fast", {}).get("sim_failed"):
        print("\nfast: WARNING: the run is a simulator failure (harness.fastsim.SIM_FAIL_CRITERIA)")
    if "fast" in results:
        print(f"\nfast: library build/load {results['fast']['build_s']:.2f} s (cache under build/fastsim/); "
              f"run times {', '.join(f'{t * 1e3:.1f}' for t in sorted(results['fast']['times_s'])[:5])} ms (best 5)")
    print(f"scipy: solve_ivp RK45, rtol = {SCIPY_RTOL:g}, atol = {SCIPY_ATOL:g}, one call per 1 ms sample")
    print(f"max|dy|: against the reference at every sample (fast: at its records, every {FAST_DECIMATION} ms); "
          f"peak RSS: of the process running the simulator (includes building the CasADi Functions); "
          f"delta: growth during the timed runs; 1-min load average now {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
