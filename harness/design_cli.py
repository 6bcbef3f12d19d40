"""Command line of the design core: ``python -m harness.design_cli {verify,delta0,fit}``.

It lives in harness/ (the top layer) because it prints, writes the parameter file and plots; design/
holds the symbolic design only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from codegen.cli import Parser, existing_file, float_in, output_path
from design import params as params_mod
from design.params_schema import T_F_VERIFIED

PROG = "python -m harness.design_cli"


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--params", type=existing_file, default=params_mod.DEFAULT_PATH, help="parameter file (TOML)")
    p.add_argument("--profile", default=None, metavar="NAME",
                   help="apply [profile.NAME] of the parameter file (e.g. paper, accelerometer); default: none")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=Parser)
    v = sub.add_parser("verify", help="print the relative-degree certificate")
    v.add_argument("--json", action="store_true", help="print one JSON object")
    d = sub.add_parser("delta0", help="delta(0) of the predefined-time nominal control")
    d.add_argument("--tf", type=float_in(*T_F_VERIFIED, "s"), required=True,
                   help=f"predefined convergence time t_F [s], in [{T_F_VERIFIED[0]:g}, {T_F_VERIFIED[1]:g}]")
    d.add_argument("--x0", type=float_in(-math.inf, math.inf), nargs=3, required=True,
                   metavar=("SIGMA", "DSIGMA", "DDSIGMA"),
                   help="x_s(0) = [sigma, sigma', sigma''] [m, m/s, m/s^2]")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    f = sub.add_parser("fit", help="identify the flow polynomials and write them into the parameter file")
    f.add_argument("--plot", type=output_path, default=Path("report/valve_fit.png"), help="PNG of the fit")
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
        Exit code: 0 on success; 1 when ``verify`` finds the certificate failing; 2 on bad input
        (one line on stderr).
    """
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except ValueError as exc:
        sys.stderr.write(f"{PROG} {args.cmd}: error: {exc}\n")
        return 2


def _run(args: argparse.Namespace) -> int:
    if args.cmd == "delta0":
        from design import nominal

        p = params_mod.load(args.params, require_fit=False, profile=args.profile)
        c = nominal.chain(3, np.diag(p.controller.Q_diag))
        d0 = nominal.delta0(c, args.tf, np.array(args.x0))
        if args.json:
            print(json.dumps({"delta0": d0.tolist(), "tf": args.tf, "x0": list(args.x0)}))
        else:
            print(f"t_F = {args.tf:g} s, x_s(0) = {list(args.x0)}")
            print("delta(0) = [" + ", ".join(f"{v:.4f}" for v in d0) + "]  [m, m/s, m/s^2]")
        return 0
    if args.cmd == "fit":
        from design import valve
        from harness import valve_fit

        p = params_mod.load(args.params, require_fit=False, profile=args.profile)
        result = valve.fit(p)
        valve_fit.write_fit(args.params, result.fit)
        valve_fit.plot_fit(result, args.plot)
        print(valve_fit.fit_block(result.fit))
        print(f"wrote the fit into {args.params} and the plot to {args.plot}")
        return 0
    from design import certificate

    cert = certificate.certify(params_mod.load(args.params, profile=args.profile))
    if args.json:
        print(json.dumps(cert.as_json()))
    else:
        print(certificate.format_certificate(cert))
    return 0 if cert.passed else 1


if __name__ == "__main__":
    raise SystemExit(main())
