"""``python -m codegen.target`` (``make target``): build, print the tables, write target_report.md (report/target/)."""

from __future__ import annotations

import sys

from codegen.cli import Parser, output_path
from codegen.publish import report_dir, write_stamped
from codegen.target.measure import build_all
from codegen.target.report import report, table
from codegen.target.toolchain import ARM_CC, available


def main(argv: list[str] | None = None) -> int:
    """Cross-compile, print the figures and (unless ``--no-report``) write the report (``--out``).

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``): ``--precision double|float|both``, ``--out PATH`` (default
        report/target/target_report.md; ``make publish``: docs/target_report.md), ``--no-report``.

    Returns
    -------
    int
        Exit code: 0, or 1 without the ARM toolchain.
    """
    description = sys.modules[__package__].__doc__.splitlines()[0]
    ap = Parser(prog="python -m codegen.target", description=description)
    ap.add_argument("--precision", choices=("double", "float", "both"), default="both")
    ap.add_argument("--out", type=output_path, default=report_dir("target") / "target_report.md",
                    help="the report (default report/target/target_report.md; `make publish`: docs/target_report.md)")
    ap.add_argument("--no-report", action="store_true", help="print only; do not write the report")
    a = ap.parse_args(argv)
    if not available():
        print(f"error: {ARM_CC} not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)",
              file=sys.stderr)
        return 1
    precisions = ("double", "float") if a.precision == "both" else (a.precision,)
    results = build_all(precisions)
    print("\n".join(table(results)))
    for r in results:
        print(f"{r.prefix} {r.precision} step calls: {', '.join(r.callees) or 'none'}")
    if not a.no_report:
        print(f"wrote {write_stamped(a.out, report(results))}")
    return 0
