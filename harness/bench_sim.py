"""Benchmark of the closed-loop simulators on one paper experiment (``python -m harness.bench_sim``).

1. ``fast``: the compiled simulator (harness.fastsim), one C call per run, at its default RK4 sub-steps
   and at a coarser 2 per sample, timed side by side (interleaved, one process);
2. ``reference``: harness.simulate.simulate (CVODES, RTOL/ATOL of the harness, per-sample reset);
3. ``scipy``: what a user writes first: per-sample ``scipy.integrate.solve_ivp`` (RK45) on the numeric
   truth rhs (a CasADi Function called from Python) with the CasADi controller step;
4. ``c-loop``: a plain C loop of the generated step and the plant at the fast simulator's sub-steps
   (``harness.cloop``), timed by the loop's own clock; ideal sensors only.

Experiment: proposed controller, poly valve, y_ref = 0.04 sin t, F_ext = 500 sin(0.5 t), t_F = 2 s,
20 s, sensors ``--sensors``: ``ideal`` (default) or ``bench`` (``harness.simulate.Sensors.bench`` of the
parameter file, seed 0; every simulator reads the same noise stream, the fast one through
``harness.fastsim.sensor_inputs``). Reported: median wall time, simulated seconds per wall second, ratios, the
maximum position difference to the reference, and the peak resident memory of the process doing
the runs (each simulator runs in its own fresh process; "delta" is over the same process after
imports and set-up, before the first timed run).

After the timings, the sub-step table (``--substeps``; ``--substeps`` with no value skips it):
max abs(y_fast - y_ref) against the reference on the paper experiments of tests/test_fastsim.py
(``harness.fastsim.accuracy``) per RK4 sub-step count, and the count the rule picks (the cheapest
within the 1 um spec with a factor 2 margin), next to ``harness.fastsim.DEFAULT_SUBSTEPS``.

What goes to stdout is also written, stamped, to ``--report`` (default report/bench/bench_sim.txt).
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

from codegen.cli import Parser, int_at_least, output_path, positive_float
from codegen.publish import report_dir, tee_stdout, write_stamped

SIMULATORS = ("fast", "reference", "scipy", "c-loop")
COARSE_SUBSTEPS = 2  # RK4 sub-steps per sample: what the coarser integration would save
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
    ctrl = sim.SymbolicController("proposed", params=params)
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


def c_loop_run(params, duration: float, sensors: str = "ideal") -> tuple[np.ndarray, np.ndarray, float]:
    """A plain C loop of the generated step and the plant (``harness.cloop``) at the fast simulator's sub-steps.

    Returns (t [s], y [m]) at every sample and the loop's own wall time [s] (process start-up excluded).
    """
    from harness import cloop
    from harness import fastsim as fs

    if sensors != "ideal":
        raise ValueError(f"sensors = {sensors!r}: the plain C loop has the ideal sensors only (allowed: ['ideal'])")
    r = cloop.run(cloop.compile_loop(params, fs.DEFAULT_SUBSTEPS), params, duration)
    return r.t, r.y, r.loop_s


def _fast_variants() -> dict[str, int]:
    """Name -> RK4 sub-steps of the fast simulator rows: the default and a coarser one."""
    from harness import fastsim as fs

    names = {f"fast {fs.DEFAULT_SUBSTEPS}": fs.DEFAULT_SUBSTEPS}
    if fs.DEFAULT_SUBSTEPS != COARSE_SUBSTEPS:
        names[f"fast {COARSE_SUBSTEPS}"] = COARSE_SUBSTEPS
    return names


def _time(once, repeats: int) -> tuple[dict, np.ndarray]:
    """Wall and CPU time of ``repeats`` calls of ``once`` (medians and every wall time [s]); its last result."""
    times, cpu = [], []
    y = np.zeros(0)
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        y = once()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"times_s": times, "median_s": float(np.median(times)), "median_cpu_s": float(np.median(cpu))}, y


def run_one(name: str, duration: float, repeats: int, out: Path, sensors: str = "ideal") -> dict:
    """Time ``repeats`` runs of simulator ``name`` in this process; save the last trajectory to ``out``."""
    from design.params import load
    from harness import simulate as sim

    params = load()
    Ts = params.controller.Ts
    n = int(round(duration / Ts))
    info: dict = {"name": name, "repeats": repeats, "sensors": sensors}
    if name == "fast":
        return _run_fast(params, n, repeats, out, sensors, info)
    elif name == "reference":
        def once() -> np.ndarray:
            return sim.simulate(params, sim.SymbolicController("proposed", params=params), t_F=2.0, duration=duration,
                                reference=sim.SINE, valve="poly", sensors=_sensors(params, sensors)).x[:, 3]
    elif name == "scipy":
        def once() -> np.ndarray:
            return _scipy_run(params, duration, sensors)[1]
    elif name == "c-loop":
        return _run_cloop(params, duration, repeats, out, sensors, info)
    else:
        raise ValueError(f"simulator {name!r}: allowed are {SIMULATORS}")
    info["rss_setup_mb"] = _maxrss_mb()
    stats, y = _time(once, repeats)
    info.update(stats, rss_peak_mb=_maxrss_mb(), duration=duration)
    np.save(out, y)
    return info


def _run_cloop(params, duration: float, repeats: int, out: Path, sensors: str, info: dict) -> dict:
    """Time the plain C loop by its own clock (the loop only), ``repeats`` runs; the last trajectory to ``out``."""
    c_loop_run(params, min(duration, 0.01), sensors)  # compile outside the timing
    info["rss_setup_mb"] = _maxrss_mb()
    times = []
    y = np.zeros(0)
    for _ in range(repeats):
        _, y, loop_s = c_loop_run(params, duration, sensors)
        times.append(loop_s)
    info.update(times_s=times, median_s=float(np.median(times)), median_cpu_s=float(np.median(times)),
                rss_peak_mb=_maxrss_mb(), duration=duration, timing="loop's own CLOCK_MONOTONIC")
    np.save(out, y)
    return info


def _run_fast(params, n: int, repeats: int, out: Path, sensors: str, info: dict) -> dict:
    """Time the fast simulator at every :func:`_fast_variants` sub-step count, interleaved in this process.

    Returns ``info`` with one entry per variant under ``"variants"`` (as :func:`run_one`'s info); the
    trajectories go to ``out`` with the variant's sub-steps in the name.
    """
    from harness import fastsim as fs

    runs = {}
    for label, substeps in _fast_variants().items():
        t0 = time.perf_counter()
        fsim = fs.FastSim.load(params, fs.Config(kind="proposed", valve="poly", sensors=sensors, n_samples=n,
                                                 decimation=FAST_DECIMATION, substeps=substeps))
        build_s = time.perf_counter() - t0  # generation + gcc, or cache hit
        kw, noise = fs.sensor_inputs(_sensors(params, sensors), n)
        p = fs.default_inputs(params, t_F=2.0, **kw)
        first = fsim.run(p, noise)
        np.save(out.with_name(f"{out.stem}_{substeps}.npy"), first.y)
        # why: timing a run whose integration broke would benchmark garbage
        runs[label] = (fsim, p, noise, {"substeps": substeps, "build_s": build_s, "sim_failed": first.sim_failed,
                                        "times_s": [], "cpu_s": []})
    info["rss_setup_mb"] = _maxrss_mb()
    for _ in range(repeats):  # interleaved: both variants see the same machine load
        for fsim, p, noise, r in runs.values():
            t0, c0 = time.perf_counter(), time.process_time()
            fsim.run(p, noise)
            r["times_s"].append(time.perf_counter() - t0)
            r["cpu_s"].append(time.process_time() - c0)
    info["rss_peak_mb"] = _maxrss_mb()
    info["variants"] = {}
    for label, (_, _, _, r) in runs.items():
        r.update(median_s=float(np.median(r["times_s"])), median_cpu_s=float(np.median(r.pop("cpu_s"))))
        info["variants"][label] = r
    return info


def _fast_child(root: Path, duration: float, repeats: int, out: Path) -> float:
    """Median wall time [s] of the fast simulator's default of the code at ``root``, in a child process."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    cp = subprocess.run([sys.executable, "-m", "harness.bench_sim", "--one", "fast", "--duration", str(duration),
                         "--repeats", str(repeats), "--out", str(out)], check=True, capture_output=True, text=True,
                        cwd=root, env=env)
    info = json.loads(cp.stdout.strip().splitlines()[-1])
    if "variants" in info:  # this code's format: the first variant is the default
        return float(next(iter(info["variants"].values()))["median_s"])
    return float(info["median_s"])


def baseline_rounds(rev: str, duration: float, repeats: int, rounds: int) -> list[tuple[float, float]]:
    """(baseline, current) median wall times [s] of the fast simulator's default, ``rounds`` alternating rounds.

    The baseline is commit ``rev`` checked out as a git worktree under build/baseline/ (its own build
    cache), run with this venv; each round runs the baseline's child process, then this tree's.
    """
    root = Path(__file__).resolve().parents[1]
    wt = root / "build" / "baseline" / rev
    if not wt.exists():
        subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(wt), rev], check=True,
                       capture_output=True, text=True)
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(rounds):
            old = _fast_child(wt, duration, repeats, Path(tmp, "old.npy"))
            new = _fast_child(root, duration, repeats, Path(tmp, "new.npy"))
            out.append((old, new))
    return out


def substep_table(params, substeps: tuple[int, ...]) -> str:
    """The measured error per experiment and sub-step count, and the sub-steps the rule picks (text).

    Parameters
    ----------
    params : Params
        Design and truth-plant parameters.
    substeps : tuple of int
        RK4 steps per 1 ms sample to measure.

    Returns
    -------
    str
        One row per paper experiment (``harness.fastsim.accuracy.PAPER_EXPERIMENTS``): max abs(y_fast -
        y_ref) [m] per sub-step count; then the rule's choice and ``harness.fastsim.DEFAULT_SUBSTEPS``.
    """
    from harness import fastsim as fs
    from harness.fastsim import accuracy

    errors = accuracy.substep_errors(params, substeps)
    bound = accuracy.POSITION_SPEC / accuracy.MARGIN
    lines = [f"RK4 sub-steps per 1 ms sample (contact: {fs.DEFAULT_CONTACT_SUBSTEPS}): max |y_fast - y_ref| [m] "
             "against the reference (CVODES, RTOL 1e-10), ideal sensors, t_F = 2 s, 500 sin(0.5 t) N",
             f"{'experiment':<28}" + "".join(f"{n:>11}" for n in substeps)]
    for e, per in errors.items():
        name = f"{e.kind}/{e.valve}/{e.reference} {e.duration:g} s"
        lines.append(f"{name:<28}" + "".join(f"{per[n]:>11.2e}" for n in substeps))
    lines.append(f"{'worst':<28}" + "".join(f"{max(per[n] for per in errors.values()):>11.2e}" for n in substeps))
    pick = accuracy.choose_substeps(errors, bound)
    lines.append(f"rule: the cheapest count with every error <= {bound:.1e} m (1 um spec / {accuracy.MARGIN:g}): "
                 f"{pick}; harness.fastsim.DEFAULT_SUBSTEPS = {fs.DEFAULT_SUBSTEPS}"
                 + ("" if pick == fs.DEFAULT_SUBSTEPS else "  <-- MISMATCH: re-measure and update the default"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.bench_sim", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=positive_float("s"), default=20.0, help="simulated seconds per run")
    ap.add_argument("--fast-repeats", type=int_at_least(1), default=21)
    ap.add_argument("--reference-repeats", type=int_at_least(1), default=3)
    ap.add_argument("--scipy-repeats", type=int_at_least(1), default=1)
    ap.add_argument("--only", choices=SIMULATORS, nargs="*", default=list(SIMULATORS),
                    help="simulators to time (c-loop: ideal sensors only)")
    ap.add_argument("--substeps", type=int_at_least(1), nargs="*", default=[1, 2, 4],
                    help="RK4 sub-step counts of the accuracy table (none: skip it)")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also time the fast simulator of git revision REV against this one (alternating rounds)")
    ap.add_argument("--baseline-rounds", type=int_at_least(1), default=5)
    ap.add_argument("--sensors", choices=("ideal", "bench"), default="ideal",
                    help="ideal: exact state (default); bench: [sensors] of the parameter file, seed 0")
    ap.add_argument("--one", choices=SIMULATORS, help=argparse.SUPPRESS)  # internal: run in a child process
    ap.add_argument("--report", type=output_path, default=report_dir("bench") / "bench_sim.txt",
                    help="also write what is printed here (default report/bench/bench_sim.txt; `make publish`: docs/)")
    ap.add_argument("--repeats", type=int_at_least(1), default=1, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=output_path, help=argparse.SUPPRESS)  # of --one: the trajectory (.npy)
    args = ap.parse_args(argv)
    if args.one:
        info = run_one(args.one, args.duration, args.repeats, args.out, args.sensors)
        print(json.dumps(info))
        return 0
    with tee_stdout() as text:
        _benchmark(args)
    print(f"wrote {write_stamped(args.report, text.getvalue())}", file=sys.stderr)
    return 0


def _benchmark(args: argparse.Namespace) -> None:
    """Time the simulators, then the baseline and the sub-step table, as ``args`` asks; print the tables."""
    repeats = {"fast": args.fast_repeats, "reference": args.reference_repeats, "scipy": args.scipy_repeats,
               "c-loop": args.fast_repeats}
    only = [s for s in args.only if not (s == "c-loop" and args.sensors != "ideal")]  # c-loop: ideal sensors only
    order = ["reference"] + [s for s in only if s != "reference"]  # the reference is the accuracy yardstick
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in order:
            out = Path(tmp, f"{name}.npy")
            print(f"running {name} x {repeats[name]} ...", file=sys.stderr, flush=True)
            cp = subprocess.run([sys.executable, "-m", "harness.bench_sim", "--one", name, "--duration",
                                 str(args.duration), "--repeats", str(repeats[name]), "--out", str(out),
                                 "--sensors", args.sensors],
                                check=True, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
            info = json.loads(cp.stdout.strip().splitlines()[-1])
            if name == "fast":  # one row per sub-step count, timed in the same process
                for label, r in info["variants"].items():
                    results[label] = {**info, **r, "y": np.load(out.with_name(f"{out.stem}_{r['substeps']}.npy"))}
            else:
                results[name] = {**info, "y": np.load(out)}
    y_ref = results["reference"]["y"]
    t_ref = results["reference"]["median_s"]
    print(f"\nOne paper experiment: proposed, poly valve, 0.04 sin t, 500 sin(0.5 t) N, t_F = 2 s, "
          f"{args.duration:g} s simulated, {args.sensors} sensors; medians.")
    hdr = (f"{'simulator':<15}{'runs':>5}{'median [s]':>12}{'cpu [s]':>10}{'sim s / wall s':>16}{'vs reference':>14}"
           f"{'vs scipy':>10}{'max|dy| [m]':>13}{'peak RSS [MB]':>15}{'delta [MB]':>12}")
    print(hdr)
    print("-" * len(hdr))
    t_scipy = results.get("scipy", {}).get("median_s")
    for name, r in results.items():
        step = len(y_ref) // len(r["y"])  # the fast simulator's records are decimated
        dy = float(np.max(np.abs(r["y"] - y_ref[::step])))
        vs_scipy = f"{t_scipy / r['median_s']:.1f}x" if t_scipy else "-"
        print(f"{name:<15}{r['repeats']:>5}{r['median_s']:>12.4f}{r['median_cpu_s']:>10.4f}"
              f"{args.duration / r['median_s']:>16.1f}"
              f"{t_ref / r['median_s']:>13.1f}x{vs_scipy:>10}{dy:>13.2e}{r['rss_peak_mb']:>15.1f}"
              f"{r['rss_peak_mb'] - r['rss_setup_mb']:>12.1f}")
    fast = {name: r for name, r in results.items() if name.startswith("fast")}
    for name, r in fast.items():
        if r["sim_failed"]:
            print(f"\n{name}: WARNING: the run is a simulator failure (harness.fastsim.SIM_FAIL_CRITERIA)")
        print(f"{name}: {r['substeps']} RK4 sub-steps per sample; library build/load {r['build_s']:.2f} s (cache "
              f"under build/fastsim/); run times {', '.join(f'{t * 1e3:.1f}' for t in sorted(r['times_s'])[:5])} "
              "ms (best 5)")
    if len(fast) == 2:
        (new, r_new), (old, r_old) = fast.items()
        print(f"throughput {new} / {old}: {r_old['median_s'] / r_new['median_s']:.2f}x wall, "
              f"{r_old['median_cpu_s'] / r_new['median_cpu_s']:.2f}x CPU (medians, interleaved runs; the CPU ratio "
              "is the one a loaded machine does not move)")
    if "c-loop" in results:
        c = results["c-loop"]
        for name, r in fast.items():
            print(f"{name} / c-loop: {c['median_s'] / r['median_s']:.2f}x the plain C loop's throughput "
                  f"(c-loop timed by its own clock around the loop, the fast simulator by wall time of the call)")
    print(f"scipy: solve_ivp RK45, rtol = {SCIPY_RTOL:g}, atol = {SCIPY_ATOL:g}, one call per 1 ms sample")
    print(f"max|dy|: against the reference at every sample (fast: at its records, every {FAST_DECIMATION} ms); "
          f"peak RSS: of the process running the simulator (includes building the CasADi Functions); "
          f"delta: growth during the timed runs; 1-min load average now {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} CPUs")
    if args.baseline:
        print(f"timing the fast simulator of {args.baseline} against this tree ...", file=sys.stderr, flush=True)
        rows = baseline_rounds(args.baseline, args.duration, args.fast_repeats, args.baseline_rounds)
        print(f"\nfast simulator, default sub-steps, {args.baseline} against this tree ({args.baseline_rounds} "
              f"alternating rounds of {args.fast_repeats} runs, {args.duration:g} s simulated, ideal sensors):")
        for i, (old, new) in enumerate(rows):
            print(f"  round {i + 1}: {args.baseline} {old * 1e3:.2f} ms ({args.duration / old:.0f}x real time), "
                  f"this tree {new * 1e3:.2f} ms ({args.duration / new:.0f}x): {old / new:.2f}x")
        olds, news = (float(np.median([r[j] for r in rows])) for j in (0, 1))
        print(f"  medians: {olds * 1e3:.2f} ms against {news * 1e3:.2f} ms: throughput {olds / news:.2f}x")
    if args.substeps:  # why after the timings: this process grows, and its children would inherit its peak RSS
        from design.params import load

        print("measuring the sub-step table ...", file=sys.stderr, flush=True)
        print("\n" + substep_table(load(), tuple(args.substeps)), flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
