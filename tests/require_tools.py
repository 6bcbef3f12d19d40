"""``REQUIRE_TOOLS=1`` turns a skip for a missing tool into a failure that names it (a pytest plugin).

Tests that need clang, cppcheck, the ARM toolchain, QEMU or FMPy skip, with a reason that says the tool is
"not installed", when it is missing, so a developer machine without them stays usable. CI installs every
tool (``.ci/run``) and sets ``REQUIRE_TOOLS=1``: there a missing tool is an error, not a green run that
tested less.
"""

from __future__ import annotations

import os
from collections.abc import Generator

import pytest

MARKERS = ("not installed", "not available")  # the wording of every missing-tool skip in tests/


def _required() -> bool:
    return os.environ.get("REQUIRE_TOOLS", "") == "1"


def _reason(report: pytest.TestReport | pytest.CollectReport) -> str:
    longrepr = report.longrepr
    return str(longrepr[2]) if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)


def _fail(report: pytest.TestReport | pytest.CollectReport) -> None:
    reason = _reason(report)
    if report.skipped and _required() and any(m in reason for m in MARKERS):
        report.outcome = "failed"
        report.longrepr = f"REQUIRE_TOOLS=1 and a tool is missing: {reason.removeprefix('Skipped: ')}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Generator[None, None, None]:
    outcome = yield
    _fail(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Generator[None, None, None]:
    outcome = yield
    _fail(outcome.get_result())
