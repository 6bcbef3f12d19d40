"""MISRA check (codegen.misra): cppcheck's XML output parses, the addon runs on the wrapper, the report is
written and parses."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from codegen import misra
from codegen.generate import GENERATED, TARGETS

needs_cppcheck = pytest.mark.skipif(not misra.available(), reason="cppcheck with the MISRA addon not installed "
                                    "(apt-get install cppcheck)")


# A hand-written cppcheck 2.x report (--xml --xml-version=2): a MISRA finding, a core finding whose first
# <location> is the primary one, cppcheck's own bookkeeping (ignored), an error without a location, and
# characters XML escapes.
SAMPLE_XML = """<?xml version="1.0" encoding="UTF-8"?>
<results version="2">
    <cppcheck version="2.10"/>
    <errors>
        <error id="misra-c2012-12.3" severity="style" msg="misra violation (use --rule-texts=&lt;file&gt;)"
               verbose="misra violation" file0="pt3sm.c.ctu-info">
            <location file="/a/b/pt3sm.c" line="64" column="26"/>
        </error>
        <error id="uninitvar" severity="error" msg="Uninitialized variable: x_next" verbose="Uninitialized x"
               cwe="457" file0="/a/pt3sm.c">
            <location file="/a/pt3sm.c" line="98" column="23" info="Uninitialized variable: x_next"/>
            <location file="/a/pt3sm.c" line="90" column="12" info="Assuming condition is false"/>
            <symbol>x_next</symbol>
        </error>
        <error id="toomanyconfigs" severity="information" msg="Too many #ifdef configurations" verbose="..."/>
        <error id="missingIncludeSystem" severity="information" msg="Include file not found" verbose="..."/>
        <error id="misra-config" severity="error" msg="Because of missing configuration, misra checking is incomplete"
               verbose="..."/>
        <error id="misra-c2012-2.5" severity="style" msg="misra violation" verbose="misra violation">
            <location file="pt3sm.h" line="32" column="0"/>
        </error>
    </errors>
</results>
"""


def test_parse_xml() -> None:
    found = misra.parse_xml(SAMPLE_XML)
    assert [(f.file, f.line, f.column, f.severity, f.id, f.rule, f.is_misra) for f in found] == [
        ("pt3sm.c", 64, 26, "style", "misra-c2012-12.3", "12.3", True),
        ("pt3sm.c", 98, 23, "error", "uninitvar", "uninitvar", False),
        ("nofile", 0, 0, "error", "misra-config", "misra-config", False),
        ("pt3sm.h", 32, 0, "style", "misra-c2012-2.5", "2.5", True),
    ]
    assert found[0].message == "misra violation (use --rule-texts=<file>)"
    assert found[2].message == "Because of missing configuration, misra checking is incomplete"
    assert misra.counts(found) == {"12.3": 1, "uninitvar": 1, "misra-config": 1, "2.5": 1}


def test_parse_xml_refuses_other_output() -> None:
    with pytest.raises(ValueError, match="not XML"):
        misra.parse_xml("pt3sm.c:64:26:style:misra-c2012-12.3:misra violation\n")
    with pytest.raises(ValueError, match="xml-version=2"):
        misra.parse_xml('<results version="1"><error file="a.c" line="1" id="x" severity="style" msg="m"/></results>')
    assert misra.parse_xml('<results version="2"><cppcheck version="2.10"/><errors/></results>') == []


def test_kernel_stub_keeps_the_prototypes() -> None:
    kernel = (GENERATED / "pt3sm_kernel.inc").read_text()
    stub = misra.kernel_stub(kernel, "pt3sm_cs")
    called = set(re.findall(r"\b(pt3sm_cs_\w+)\(", (GENERATED / "pt3sm.c").read_text()))
    declared = set(re.findall(r"^CASADI_SYMBOL_EXPORT void (pt3sm_cs_\w+)\(", stub, flags=re.M))
    assert called and called <= declared and "{" not in stub  # every kernel the wrapper calls, bodies left out
    assert not any(name.endswith(("_work", "_name_in", "_checkout")) for name in declared)  # no metadata queries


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
def test_real_run_is_parsed_from_xml(tmp_path: Path) -> None:
    """cppcheck's real XML output (a unit with a known MISRA 15.5 finding and a core one) goes through the parser."""
    unit = tmp_path / "probe.c"
    unit.write_text("int probe(int a)\n{\n    if (a > 0) {\n        return 1;\n    }\n    return 0;\n}\n"
                    "int probe2(void)\n{\n    int x;\n    return x;\n}\n")
    found = misra.run_cppcheck(unit, tmp_path, cache=None)
    assert all(f.file == "probe.c" for f in found)
    rules = {(f.rule, f.line) for f in found}
    assert ("15.5", 4) in rules  # an early return
    assert ("uninitvar", 11) in rules  # the core check, not the addon


@needs_cppcheck
def test_wrapper_has_only_the_justified_deviations() -> None:
    # The template is written to the rules; what remains is two advisory deviations.
    for t in TARGETS:
        assert set(misra.counts(misra.check_wrapper(t.prefix))) <= {"2.5", "15.5"}, t.prefix


def test_committed_report_parses() -> None:
    report = Path(misra.REPORT)
    if not report.exists():
        pytest.skip("docs/misra_report.md not generated yet (python -m codegen.misra)")
    parsed = misra.parse_report(report.read_text())
    for t in TARGETS:
        assert ("wrapper", t.prefix) in parsed
        assert ("generated", t.prefix) in parsed
        # the emitted kernel: no finding of a required or mandatory rule; any advisory one is justified
        for rule in parsed[("generated", t.prefix)]:
            assert misra.RULES.get(rule, ("?",))[0] == "advisory" and rule in misra.GENERATED_NOTES, (t.prefix, rule)
