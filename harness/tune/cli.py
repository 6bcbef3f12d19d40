"""Command line of the tune: ``python -m harness.tune [--params FILE] [--write] [--quick] [--out DIR]``."""

from __future__ import annotations

import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

from codegen.cli import Parser, output_dir, positive_float
from codegen.publish import inputs_digest, report_dir, write_stamped
from design import params as params_mod

from .figure import plot
from .report import FIGURE, markdown, report_text
from .run import tune
from .toml_edit import format_value, write_values

DESCRIPTION = "Tuning as a design step: choose Q (w), k1, k2, rho and the ESO's q_w by closed-loop simulation."


def _validator(source: str) -> Callable[[str], None]:
    def check(text: str) -> None:
        params_mod.from_dict(tomllib.loads(text), source=source)

    return check


def main(argv: list[str] | None = None) -> int:
    """Run the tune, write ``tune.md`` and the figure, and (``--write``) the parameter file.

    Parameters
    ----------
    argv
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0, or 2 on a bad parameter file or argument (one line on stderr).
    """
    ap = Parser(prog="python -m harness.tune", description=DESCRIPTION)
    ap.add_argument("--params", type=Path, default=params_mod.DEFAULT_PATH, help="parameter file (TOML)")
    ap.add_argument("--write", action="store_true", help="write the chosen values into the parameter file")
    ap.add_argument("--quick", action="store_true", help="3 candidates, runs of t_F + 0.3 s (for the test)")
    ap.add_argument("--out", type=output_dir, default=report_dir("tune"),
                    help="directory for tune.md and figures/ (default report/tune; `make publish`: docs)")
    ap.add_argument("--duration", type=positive_float("s"), default=None,
                    help="seconds per run, every case (default 6)")
    args = ap.parse_args(argv)
    try:
        res = tune(args.params, quick=args.quick, duration=args.duration)
        args.out.mkdir(parents=True, exist_ok=True)
        fig = args.out / FIGURE
        plot(res, fig)
        md = args.out / "tune.md"
        write_stamped(md, markdown(res), inputs_digest(args.params))
        print(report_text(res))
        print(f"wrote {md} and {fig}; tuning took {res.runtime:.0f} s")
        lines = "\n".join(f"  [{s}] {k} = {format_value(v)}" for (s, k), v in res.values.items())
        if args.write:
            write_values(args.params, res.values, validate=_validator(str(args.params)))
            print(f"wrote into {args.params}:\n{lines}")
        else:
            print(f"would write into {args.params} (run with --write):\n{lines}")
    except ValueError as exc:
        sys.stderr.write(f"python -m harness.tune: error: {exc}\n")
        return 2
    return 0
