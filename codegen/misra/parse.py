"""Findings: cppcheck's ``--xml --xml-version=2`` output parsed with xml.etree.ElementTree."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

# cppcheck's own bookkeeping, not findings about the code.
IGNORED_IDS = ("toomanyconfigs", "missingIncludeSystem", "checkersReport")


@dataclass(frozen=True)
class Finding:
    """One cppcheck message.

    Attributes
    ----------
    file : str
        Base name of the file the message points at (``nofile`` when it has no location).
    line, column : int
        1-based line; column as cppcheck reports it (0 for whole-line findings such as rule 2.5).
    severity : str
        cppcheck's severity (``style``, ``error``, ...).
    id : str
        cppcheck's message id: ``misra-c2012-<rule>`` for the addon, a core check's name otherwise.
    message : str
        The short message.
    """

    file: str
    line: int
    column: int
    severity: str
    id: str
    message: str

    @property
    def rule(self) -> str:
        """``12.3`` for ``misra-c2012-12.3``; the cppcheck id otherwise."""
        return self.id.removeprefix("misra-c2012-")

    @property
    def is_misra(self) -> bool:
        """True for a MISRA addon message."""
        return self.id.startswith("misra-c2012-")


def parse_xml(text: str) -> list[Finding]:
    """Findings from cppcheck's ``--xml --xml-version=2`` report (what it writes on stderr).

    Parameters
    ----------
    text : str
        The XML document: ``<results><errors><error id= severity= msg=><location file= line= column=/>``.

    Returns
    -------
    list of Finding
        One per ``<error>`` in document order, :data:`IGNORED_IDS` left out. The location is the
        first ``<location>`` (cppcheck lists the primary one first, the one its text template prints);
        an error without one gets ``nofile``, line 0, column 0.

    Raises
    ------
    ValueError
        When ``text`` is not a cppcheck version-2 XML report.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"cppcheck output: not XML ({exc})") from None
    if root.tag != "results" or root.get("version") != "2":
        raise ValueError(f"cppcheck output: root <{root.tag} version={root.get('version')!r}>, "
                         "expected <results version='2'> (--xml --xml-version=2)")
    out = []
    for err in root.iter("error"):
        if err.get("id") in IGNORED_IDS:
            continue
        loc = err.find("location")
        file, line, column = "nofile", 0, 0
        if loc is not None:
            file = Path(loc.get("file", "nofile")).name
            line, column = int(loc.get("line", 0)), int(loc.get("column", 0))
        out.append(Finding(file, line, column, err.get("severity", ""), err.get("id", ""),
                           err.get("msg", "").strip()))
    return out


def counts(findings: Iterable[Finding]) -> Counter[str]:
    """Findings per rule (:attr:`Finding.rule`).

    Parameters
    ----------
    findings : iterable of Finding
        The findings to count.

    Returns
    -------
    collections.Counter of str
        Rule (e.g. "12.3", or a cppcheck id) -> number of findings.
    """
    return Counter(f.rule for f in findings)
