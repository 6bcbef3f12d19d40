"""Processor-in-the-loop, the comparisons: ``python -m harness.pil`` (Makefile target ``pil``).

The target side (images, semihosting protocol, QEMU) is ``codegen.pil``; this package records the
SIL trajectories, runs them in lockstep and in closed loop with harness.simulate's plant, counts the
instructions per step and writes pil_report.md (report/pil/; ``make publish``: docs/).
"""

from __future__ import annotations

from harness.pil.campaign import Results, run_all
from harness.pil.compare import Diff, Loop, closed_loop, compare, lockstep
from harness.pil.counts import Counts, count
from harness.pil.experiment import Trajectory, dropped_pressure, paper_run, record
from harness.pil.report import count_rows, path_rows, report, summary_lines

__all__ = ["Counts", "Diff", "Loop", "Results", "Trajectory", "closed_loop", "compare", "count", "count_rows",
           "dropped_pressure", "lockstep", "paper_run", "path_rows", "record", "report", "run_all", "summary_lines"]
