"""REQUIRE_TOOLS=1 (set by .ci/run): a test that skips for a missing tool fails instead, naming the tool."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = '''
import pytest

def test_needs_a_tool():
    pytest.skip("frobnicator-3000 not installed (apt-get install frobnicator)")

needs = pytest.mark.skipif(True, reason="arm-frob not installed")

@needs
def test_marked():
    pass

def test_other_skip():
    pytest.skip("docs/x.md not generated yet")
'''


def _run(tmp_path: Path, required: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "test_probe.py").write_text(PROBE)
    env = {**os.environ, "REQUIRE_TOOLS": required, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "tests.require_tools", "-p",
                           "no:cacheprovider", str(tmp_path / "test_probe.py")], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("required", ["1", "0"])
def test_missing_tool_fails_only_when_required(tmp_path: Path, required: str) -> None:
    res = _run(tmp_path, required)
    if required == "1":
        assert res.returncode == 1, res.stdout
        assert "1 failed, 1 skipped, 1 error" in res.stdout, res.stdout  # the skipif mark fails in setup
        assert "REQUIRE_TOOLS=1 and a tool is missing: frobnicator-3000 not installed" in res.stdout
        assert "arm-frob not installed" in res.stdout
    else:
        assert res.returncode == 0 and "3 skipped" in res.stdout, res.stdout
