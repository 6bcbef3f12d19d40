"""Command line of the tune: ``python -m harness.tune [--params FILE] [--write] [--out DIR] [--workers N]``."""

from __future__ import annotations

import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

from codegen.cli import Parser, int_in, output_dir
from codegen.publish import inputs_digest, report_dir, write_stamped
from design import params as params_mod

from .report import FIGURE, markdown, plot, values
from .search import MAXITER, WORKERS, tune
from .toml_edit import format_value, write_values

DESCRIPTION = ("Tuning as a design step: differential evolution of Q (w), k1, k2 and the ESO's q_w over the realism "
               "suite on the compiled closed loop.")


def _validator(source: str) -> Callable[[str], None]:
    def check(text: str) -> None:
        params_mod.from_dict(tomllib.loads(text), source=source)

    return check


def main(argv: list[str] | None = None) -> int:
    """Run the tune, write ``tune.md`` and its figure, and (``--write``) the parameter file; 2 on bad input."""
    ap = Parser(prog="python -m harness.tune", description=DESCRIPTION)
    ap.add_argument("--params", type=Path, default=params_mod.DEFAULT_PATH, help="parameter file (TOML)")
    ap.add_argument("--write", action="store_true", help="write the chosen values into the parameter file")
    ap.add_argument("--out", type=output_dir, default=report_dir("tune"),
                    help="directory for tune.md and figures/ (default report/tune; `make publish`: docs)")
    ap.add_argument("--workers", type=int_in(0, 64), default=WORKERS, help="Dask worker processes (0: serial)")
    ap.add_argument("--maxiter", type=int_in(1, 1000), default=MAXITER, help="generations at most")
    args = ap.parse_args(argv)
    try:
        params = params_mod.load(args.params)
        res = tune(params, workers=args.workers, maxiter=args.maxiter)
    except ValueError as exc:
        sys.stderr.write(f"python -m harness.tune: error: {exc}\n")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    plot(res, args.out / FIGURE)
    md = args.out / "tune.md"
    write_stamped(md, markdown(res, params), inputs_digest(args.params))
    print(f"J: the file's design {res.start.J:.3f}, the choice {res.choice.J:.3f} ({res.choice.candidate.label()}); "
          + (f"on a bound: {', '.join(res.on_bound)}" if res.on_bound else "on no bound of the space"))
    print(f"wrote {md} and {args.out / FIGURE}; {res.n_evaluations} candidates in {res.runtime:.0f} s")
    vals = values(res)
    lines = "\n".join(f"  [{s}] {k} = {format_value(v)}" for (s, k), v in vals.items())
    if args.write:
        write_values(args.params, vals, validate=_validator(str(args.params)))
        print(f"wrote into {args.params}:\n{lines}")
    else:
        print(f"would write into {args.params} (run with --write):\n{lines}")
    return 0
