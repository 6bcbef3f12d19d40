"""MISRA C:2012 check with cppcheck's MISRA addon: ``python -m codegen.misra`` -> docs/misra_report.md.

Two analyses per controller prefix P, so the two parts are judged separately:

* wrapper: ``P.c`` + ``P.h`` (rendered from codegen/templates/) with the CasADi kernel
  replaced by a stub holding only the kernels' prototypes. Fast (~1 s).
* generated: the real translation unit ``generated/P.c`` (wrapper + ``P_kernel.inc``);
  findings located in ``P_kernel.inc`` are the generated part. Slow: cppcheck's value
  flow over the 4000-line kernel takes minutes, so results are cached in build/misra/
  by a digest of the sources and the command.

``--wrapper-only`` skips the slow part (the tests use it). Without a MISRA rule-text
file (licensed, not shipped) the addon reports only rule numbers; the short rule
headlines in :data:`RULES` are paraphrases.

Modules: :mod:`~codegen.misra.run` (the tool runner and the two analyses), :mod:`~codegen.misra.parse`
(cppcheck's ``--xml --xml-version=2`` output -> :class:`Finding`), :mod:`~codegen.misra.report`
(docs/misra_report.md and its reader) and :mod:`~codegen.misra.cli`. This package re-exports their public names.
"""

from __future__ import annotations

from codegen.misra.cli import main
from codegen.misra.parse import IGNORED_IDS, Finding, counts, parse_xml
from codegen.misra.report import GENERATED_NOTES, REPORT, RULES, WRAPPER_NOTES, enclosing, parse_report, report
from codegen.misra.run import (
    BASE_ARGS,
    CACHE,
    CPPCHECK,
    available,
    check_generated,
    check_wrapper,
    cppcheck_version,
    kernel_stub,
    run_cppcheck,
)

__all__ = [
    "BASE_ARGS", "CACHE", "CPPCHECK", "GENERATED_NOTES", "IGNORED_IDS", "REPORT", "RULES",
    "WRAPPER_NOTES", "Finding", "available", "check_generated", "check_wrapper",
    "counts", "cppcheck_version", "enclosing", "kernel_stub", "main", "parse_report",
    "parse_xml", "report", "run_cppcheck",
]
