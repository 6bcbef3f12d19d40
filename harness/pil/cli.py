"""``python -m harness.pil``: build, run the campaign, print the figures, write pil_report.md (report/pil/)."""

from __future__ import annotations

import sys

import harness.pil
from codegen.cli import Parser, float_in, int_in, output_path
from codegen.pil.common import missing_tools
from codegen.publish import report_dir, write_stamped
from design import params as params_mod
from harness.pil.campaign import run_all
from harness.pil.report import report, summary_lines


def main(argv: list[str] | None = None) -> int:
    """``python -m harness.pil``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default sys.argv).

    Returns
    -------
    int
        0 when every lockstep (but the FMA build) and closed loop is bit for bit, else 1.
    """
    ap = Parser(prog="python -m harness.pil", description=harness.pil.__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float_in(0.001, unit="s"), default=3.0,
                    help="nominal lockstep trajectory [s] (1 sample per ms)")
    ap.add_argument("--fault-duration", type=float_in(2.8, unit="s"), default=4.0,
                    help="fault trajectory [s] (p_P dropped 2.5-2.7 s; >= 2.8 s, the re-plan comes at about 3.36 s)")
    ap.add_argument("--loop-duration", type=float_in(0.001, unit="s"), default=3.0,
                    help="closed loop through the target [s]")
    ap.add_argument("--reps", type=int_in(1, 1000), default=40,
                    help="repetitions per sample for the instruction counts")
    ap.add_argument("--out", type=output_path, default=report_dir("pil") / "pil_report.md",
                    help="the report (default report/pil/pil_report.md; `make publish`: docs/pil_report.md)")
    ap.add_argument("--no-report", action="store_true", help="print only; do not write the report")
    a = ap.parse_args(argv)
    missing = missing_tools()
    if missing:
        print(f"error: {', '.join(missing)} not found (apt-get install qemu-system-arm gcc-arm-none-eabi "
              "libnewlib-arm-none-eabi gcc)", file=sys.stderr)
        return 1
    res = run_all(params_mod.load(), a.duration, a.fault_duration, a.loop_duration, a.reps)
    print("\n".join(summary_lines(res)))
    if not a.no_report:
        print(f"wrote {write_stamped(a.out, report(res))}")
    # The FMA build is expected to differ; everything else must agree to the bit.
    failed = [d.label for d in res.lockstep if not d.identical and "fast" not in d.label]
    failed += [lp.label + " closed loop" for lp in res.loops if not lp.identical]
    if failed:
        print(f"FAIL: not bit for bit: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
