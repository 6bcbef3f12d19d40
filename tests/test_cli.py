"""Every command-line entry point answers bad arguments with one line and a non-zero exit (issue 5)."""

from __future__ import annotations

import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import pytest

from design import control_law, observer, params

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    ("codegen", ["--bogus"]),
    ("codegen", ["--params", "/nonexistent/actuator.toml"]),
    ("codegen.report", ["--params", "/nonexistent/actuator.toml"]),
    ("codegen.target", ["--bogus"]),
    ("codegen.single", ["--bogus"]),
    ("codegen.fmu", ["--bogus"]),
    ("codegen.misra", ["--bogus"]),
    ("harness.experiments", ["--duration", "-1"]),
    ("harness.experiments", ["--params", "/nonexistent/actuator.toml"]),
    ("harness.campaign", ["--n", "0"]),
    ("harness.campaign", ["--duration", "-2"]),
    ("harness.bench_sim", ["--bogus"]),
    ("harness.bench_controller", ["--bogus"]),
    ("design", ["delta0", "--tf", "0", "--x0", "0", "0", "0"]),
]


@pytest.mark.parametrize("module,args", CASES, ids=[f"{m} {' '.join(a)}" for m, a in CASES])
def test_bad_arguments_one_line(module: str, args: list[str], tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode != 0
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "error" in err[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_corrupt_parameter_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nM = 3.4\n")
    proc = subprocess.run([sys.executable, "-m", "codegen.report", "--params", str(bad), "--no-sil"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "not valid TOML" in proc.stderr and "Traceback" not in proc.stderr


def test_gain_condition_warns_or_raises() -> None:
    p = params.load()
    weak = replace(p, controller=replace(p.controller, k2=1000.0))  # paper's k2 below rho = 1100 (spec section 9)
    with pytest.warns(observer.GainConditionWarning, match="k2 > rho FAILS"):
        control_law.build(weak, "proposed")
    with pytest.raises(ValueError, match="k2 > rho FAILS"):
        control_law.build(weak, "proposed", strict=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        control_law.build(p, "proposed")  # the configured gains meet eq. (13)
