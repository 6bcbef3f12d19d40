"""Every command-line entry point answers bad arguments with one line and a non-zero exit (issue 5)."""

from __future__ import annotations

import json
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
    ("harness.codegen_report", ["--params", "/nonexistent/actuator.toml"]),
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
    ("harness.design_cli", ["delta0", "--tf", "0", "--x0", "0", "0", "0"]),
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
    proc = subprocess.run([sys.executable, "-m", "harness.codegen_report", "--params", str(bad), "--no-sil"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "not valid TOML" in proc.stderr and "Traceback" not in proc.stderr


def test_gain_condition_warns_or_raises() -> None:
    # The paper as read (spec section 9): k2 = 1000 below rho = max|Lambda'| = 1100 of eq. (3).
    paper = params.load(profile="paper")
    assert (paper.controller.k2, paper.controller.rho) == (1000.0, 1100.0)
    with pytest.warns(observer.GainConditionWarning, match="k2 > rho FAILS"):
        control_law.build(paper, "proposed")
    with pytest.raises(ValueError, match="k2 > rho FAILS"):
        control_law.build(paper, "proposed", strict=True)
    weak = params.load()
    weak = replace(weak, controller=replace(weak.controller, k2=0.5 * weak.controller.rho))  # the default, k2 < rho
    with pytest.raises(ValueError, match="k2 > rho FAILS"):
        control_law.build(weak, "proposed", strict=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for profile in (None, "accelerometer"):  # the configured gains meet eq. (13)
            control_law.build(params.load(profile=profile), "proposed", strict=True)


def _design(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "harness.design_cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_profile_option() -> None:
    # The paper's delta(0) table (spec section 5: Q = I, t_F = 2 s, x_s(0) = [0, -0.04, 0]) needs its Q.
    proc = _design("--profile", "paper", "delta0", "--tf", "2", "--x0", "0", "-0.04", "0")
    assert proc.returncode == 0, proc.stderr
    assert "delta(0) = [0.9079, 0.8989, 0.2791]" in proc.stdout
    # The option reaches the parameters: without it, the default's Q = diag(1e6, 1e4, 100) gives another delta(0).
    default = _design("delta0", "--tf", "2", "--x0", "0", "-0.04", "0", "--json")
    paper = _design("--profile", "paper", "delta0", "--tf", "2", "--x0", "0", "-0.04", "0", "--json")
    assert default.returncode == 0 and paper.returncode == 0
    d_default, d_paper = json.loads(default.stdout)["delta0"], json.loads(paper.stdout)["delta0"]
    assert d_paper == pytest.approx([0.9079, 0.8989, 0.2791], abs=5e-5)
    assert d_default != pytest.approx(d_paper, abs=1e-3)
    # A bad name: one line naming the allowed profiles, exit code 2, for any subcommand.
    for cmd in (["delta0", "--tf", "2", "--x0", "0", "-0.04", "0"], ["verify"]):
        bad = _design("--profile", "nosuch", *cmd)
        err = [line for line in bad.stderr.splitlines() if line.strip()]
        assert bad.returncode == 2 and len(err) == 1, bad.stderr
        assert "error" in err[0] and "'nosuch'" in err[0] and "accelerometer" in err[0] and "paper" in err[0]
        assert "Traceback" not in bad.stderr
