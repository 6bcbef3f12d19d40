"""The MISRA check's command line (``python -m codegen.misra``)."""

from __future__ import annotations

import sys

from codegen.cli import Parser, existing_dir, output_path
from codegen.generate import GENERATED, TARGETS
from codegen.misra.parse import counts
from codegen.misra.report import report
from codegen.misra.run import available, check_generated, check_wrapper
from codegen.publish import report_dir, write_stamped

DESCRIPTION = "MISRA C:2012 check with cppcheck's MISRA addon: ``python -m codegen.misra`` -> misra_report.md."


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m codegen.misra``: check every prefix's wrapper (and kernel), write the report.

    Parameters
    ----------
    argv : list of str, optional
        The options ``--wrapper-only``, ``--src DIR``, ``--out PATH``; by default those of the
        command line.

    Returns
    -------
    int
        Exit code: 0 when the report is written, 1 when cppcheck or its MISRA addon is missing.

    References
    ----------
    .. [1] MISRA C:2012, *Guidelines for the use of the C language in critical systems*, MISRA, 2013.
    """
    ap = Parser(prog="python -m codegen.misra", description=DESCRIPTION)
    ap.add_argument("--wrapper-only", action="store_true", help="skip the slow check of the generated kernel")
    ap.add_argument("--src", type=existing_dir, default=GENERATED, help="directory of the generated sources")
    ap.add_argument("--out", type=output_path, default=report_dir("misra") / "misra_report.md",
                    help="report path (default report/misra/misra_report.md; `make publish`: docs/misra_report.md)")
    a = ap.parse_args(argv)
    if not available():
        print("error: cppcheck with the MISRA addon not found (apt-get install cppcheck)", file=sys.stderr)
        return 1
    prefixes = [t.prefix for t in TARGETS]
    wrapper = {p: check_wrapper(p, a.src) for p in prefixes}
    generated = None if a.wrapper_only else {p: check_generated(p, a.src) for p in prefixes}
    for p in prefixes:
        print(f"{p} wrapper:   {dict(sorted(counts(wrapper[p]).items()))}")
        if generated is not None:
            print(f"{p} generated: {dict(sorted(counts(generated[p]).items()))}")
    print(f"wrote {write_stamped(a.out, report(wrapper, generated, a.src))}")
    return 0
