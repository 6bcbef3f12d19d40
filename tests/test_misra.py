"""MISRA check (codegen.misra): cppcheck's addon runs on the wrapper, the report is written and parses."""

from __future__ import annotations

from pathlib import Path

import pytest

from codegen import misra
from codegen.generate import GENERATED, TARGETS

needs_cppcheck = pytest.mark.skipif(not misra.available(), reason="cppcheck with the MISRA addon not installed "
                                    "(apt-get install cppcheck)")


def test_parse_output() -> None:
    text = ("Checking x.c ...\n/a/b/pt3sm.c:64:26:style:misra-c2012-12.3:misra violation\n"
            "nofile:0:0:information:toomanyconfigs:Too many\n/a/pt3sm.c:98:23:error:uninitvar:Uninitialized x\n")
    found = misra.parse_output(text)
    assert [(f.file, f.line, f.rule, f.is_misra) for f in found] == [("pt3sm.c", 64, "12.3", True),
                                                                      ("pt3sm.c", 98, "uninitvar", False)]


def test_kernel_stub_keeps_the_prototypes() -> None:
    kernel = (GENERATED / "pt3sm_kernel.inc").read_text()
    stub = misra.kernel_stub(kernel, "pt3sm_cs")
    assert stub.count("CASADI_SYMBOL_EXPORT int pt3sm_cs_") == 2 and "{" not in stub


@needs_cppcheck
def test_wrapper_report_is_written_and_parses(tmp_path: Path) -> None:
    out = tmp_path / "misra.md"
    assert misra.main(["--wrapper-only", "--out", str(out)]) == 0
    parsed = misra.parse_report(out.read_text())
    for t in TARGETS:
        expected = dict(misra.counts(misra.check_wrapper(t.prefix)))
        assert parsed[("wrapper", t.prefix)] == expected
        assert all(r in misra.WRAPPER_NOTES for r in expected), "every wrapper finding needs a justification"


@needs_cppcheck
def test_proposed_wrapper_fixes_remove_what_they_claim() -> None:
    before = misra.counts(misra.check_wrapper("pt3sm"))
    after = misra.counts(misra.check_wrapper_fixed("pt3sm"))
    assert set(after) <= {"2.5"}  # only the public-API macro deviation remains
    assert after["2.5"] == before["2.5"]


def test_committed_report_parses() -> None:
    report = Path(misra.REPORT)
    if not report.exists():
        pytest.skip("docs/misra_report.md not generated yet (python -m codegen.misra)")
    parsed = misra.parse_report(report.read_text())
    for t in TARGETS:
        assert ("wrapper", t.prefix) in parsed
        assert ("generated", t.prefix) in parsed and sum(parsed[("generated", t.prefix)].values()) > 0
