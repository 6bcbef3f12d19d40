"""Command line: ``python -m harness.identify {reference,friction,simulate-log,acceptance}``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from codegen.cli import Parser, existing_file, float_in, int_at_least, int_in, output_dir, output_path, positive_float
from codegen.publish import inputs_digest, report_dir
from design import params as params_mod
from design.plant import FRICTION_NAMES
from harness.identify import acceptance, excitation, fit, logfile, paramfile, plot, simlog

if TYPE_CHECKING:
    from harness.simulate import LuGre

PROG = "python -m harness.identify"
DEFAULT_PLOT = Path("report/identify/friction.png")
DURATION_MAX = 3600.0  # s


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description="Identify the seal friction of [plant] from a bench log.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=Parser)

    def params_option(q: argparse.ArgumentParser) -> None:
        q.add_argument("--params", type=existing_file, default=params_mod.DEFAULT_PATH,
                       help="parameter file (TOML); default: design/actuator.toml")

    shortest = excitation.Excitation(t_hold=excitation.T_HOLD_MIN).duration
    r = sub.add_parser("reference", help="write the excitation to run on the bench (F_ext = 0, default controller)")
    r.add_argument("--out", type=output_path, required=True, help="CSV: t,y_ref,dy_ref,ddy_ref,dddy_ref (SI)")
    r.add_argument("--duration", type=float_in(math.ceil(shortest * 1e3) / 1e3, DURATION_MAX, "s"), default=None,
                   help=f"total duration [s] (plateaus stretched to it); default "
                        f"{excitation.Excitation().duration:.2f} s")
    params_option(r)

    f = sub.add_parser("friction", help="identify b_v, F_c, F_s, v_s, v_w and the pressure sensors' bias")
    f.add_argument("log", type=existing_file, metavar="LOG.csv", help="bench log: t,u,y,p_N,p_P [s, V, m, Pa, Pa]")
    params_option(f)
    f.add_argument("--write", action="store_true", help="write the identified block into --params, in place")
    f.add_argument("--plot", type=output_path, default=DEFAULT_PLOT,
                   help=f"PNG of the friction-velocity map; default {DEFAULT_PLOT}")
    f.add_argument("--window", type=float_in(0.005, 0.2, "s"), default=fit.WINDOW,
                   help=f"Savitzky-Golay smoothing window [s], in [0.005, 0.2]; default {fit.WINDOW:g}")

    s = sub.add_parser("simulate-log", help="a bench log from the simulated bench with a known truth friction")
    s.add_argument("--out", type=output_path, required=True, help="CSV log: t,u,y,p_N,p_P")
    s.add_argument("--reference", type=existing_file, default=None,
                   help="a `reference` CSV to run; default: the designed excitation")
    s.add_argument("--duration", type=positive_float("s"), default=None,
                   help="simulated time [s]; default: the reference's")
    params_option(s)
    bounds = fit.schema_bounds()
    units = {"b_v": "N/(m/s)", "F_c": "N", "F_s": "N", "v_s": "m/s", "v_w": "m/s"}
    for n in FRICTION_NAMES:
        lo, hi = bounds[n]
        default = simlog.TRUTH.get(n)
        s.add_argument(f"--{n}", type=float_in(lo, hi, units[n]), default=default,
                       help=f"truth {n} [{units[n]}], in [{lo:g}, {hi:g}]; default "
                            f"{'the file' + chr(39) + 's' if default is None else f'{default:g}'}")
    s.add_argument("--noise-scale", type=float_in(0.0, 100.0), default=1.0, help="factor on the sensor noise std")
    s.add_argument("--p-offset", type=float_in(-1e6, 1e6, "Pa"), default=None,
                   help="pressure offset [Pa] (p_P +, p_N -); default: [sensors] p_offset")
    s.add_argument("--seed", type=int_in(0, 2**31 - 1), default=0, help="seed of the sensor noise")
    s.add_argument("--valve", choices=("poly", "iso"), default="poly", help="truth valve")
    s.add_argument("--sigma0", type=float_in(0.0, 1e9, "N/m", lo_open=True), default=None,
                   help="LuGre truth: bristle stiffness [N/m], in (0, 1e9]; default: the static map")
    s.add_argument("--sigma1", type=float_in(0.0, 1e7, "N s/m"), default=None,
                   help="LuGre truth: bristle damping [N s/m], in [0, 1e7]; default 2 x "
                        f"{simlog.DAMPING_RATIO:g} sqrt(sigma0 M) (damping ratio {simlog.DAMPING_RATIO:g})")

    a = sub.add_parser("acceptance", help="the closed-loop acceptance table of the identification (simulated bench)")
    a.add_argument("--out", type=output_dir, default=report_dir("identify"),
                   help="output folder for identify_acceptance.md; default report/identify")
    a.add_argument("--workers", type=int_at_least(1), default=2, help="worker processes; default 2")
    a.add_argument("--seeds", type=int_in(1, 100), default=1,
                   help="sensor-noise seeds of the closed-loop runs (each row's figure is the worst); default 1")
    params_option(a)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success, 2 on bad input (one line on stderr).
    """
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except ValueError as exc:
        sys.stderr.write(f"{PROG} {args.cmd}: error: {exc}\n")
        return 2


def _run(args: argparse.Namespace) -> int:
    params = params_mod.load(args.params)
    if args.cmd == "reference":
        exc = excitation.design(params, args.duration)
        n = excitation.write_reference(args.out, exc, params.controller.Ts)
        print(f"wrote {n} samples ({exc.duration:.3f} s, Ts = {params.controller.Ts:g} s) to {args.out}: speeds "
              + ", ".join(f"{1e3 * v:.3g}" for v in exc.speeds) + " mm/s, both directions, |y_ref| <= "
              f"{1e3 * exc.y_lim:g} mm; run it with F_ext = 0 and record t,u,y,p_N,p_P")
        return 0
    if args.cmd == "simulate-log":
        truth = {n: getattr(args, n) for n in FRICTION_NAMES if getattr(args, n) is not None}
        lugre = _lugre(args, params)
        ref = excitation.read_reference(args.reference) if args.reference is not None else None
        log = simlog.simulate_log(params, truth, reference=ref, duration=args.duration,
                                  noise_scale=args.noise_scale, p_offset=args.p_offset, seed=args.seed,
                                  valve=args.valve, lugre=lugre, progress=sys.stderr.isatty())
        n = logfile.write_log(args.out, log)
        dynamic = "" if lugre is None else f", LuGre sigma0 = {lugre.sigma0:g} N/m, sigma1 = {lugre.sigma1:.4g} N s/m"
        print(f"wrote {n} samples to {args.out} (truth " + ", ".join(f"{k} = {v:g}" for k, v in truth.items())
              + dynamic + ")")
        return 0
    if args.cmd == "acceptance":
        res = acceptance.measure(params, seeds=args.seeds, workers=args.workers,
                                 report=lambda line: print(line, flush=True))
        path, text = acceptance.write(params, res, args.out, inputs_digest(args.params))
        print(text, end="")
        print(f"wrote {path} ({res.wall_time:.0f} s wall time, {args.workers} workers)")
        return 0
    log = logfile.read_log(args.log)
    result = fit.identify(log, params, window=args.window)
    print(paramfile.toml_block(result, str(args.log)))
    plot.plot_map(result, args.plot, title=str(args.log))
    print(f"# plot: {args.plot}")
    if args.write:
        written = paramfile.write_params(args.params, result)
        print(f"# wrote {', '.join(written)} into [plant] of {args.params}")
    return 0


def _lugre(args: argparse.Namespace, params: params_mod.Params) -> LuGre | None:
    """The LuGre truth of ``simulate-log``'s --sigma0/--sigma1, or None for the static map."""
    if args.sigma0 is None:
        if args.sigma1 is not None:
            raise ValueError(f"--sigma1 = {args.sigma1:g} N s/m: needs --sigma0 (the LuGre truth's stiffness)")
        return None
    from harness.simulate import LuGre  # here: the CVODES harness loads only where a run needs it

    sigma1 = simlog.bristle_damping(args.sigma0, params.plant.M) if args.sigma1 is None else args.sigma1
    return LuGre(sigma0=args.sigma0, sigma1=sigma1)
