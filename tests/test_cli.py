"""Every command-line entry point answers bad arguments with one line and a non-zero exit."""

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


# harness.design_cli: malformed arguments, each refused by argparse with one line naming the problem.
DESIGN_CLI_BAD = [
    (["delta0", "--tf", "2", "--x0", "0", "-0.04"], "argument --x0: expected 3 arguments"),
    (["delta0", "--tf", "2", "--x0", "0", "a", "0"], "argument --x0: a is not a number"),
    (["delta0", "--tf", "2", "--x0", "0", "0", "inf"], "argument --x0: inf is not a number"),
    (["delta0", "--tf", "nan", "--x0", "0", "-0.04", "0"], "argument --tf: nan is not a number"),
    (["delta0", "--tf", "two", "--x0", "0", "0", "0"], "argument --tf: two is not a number"),
    (["delta0", "--x0", "0", "0", "0"], "the following arguments are required: --tf"),
    (["delta0", "--tf", "2", "--x0", "0", "-0.04", "0", "--bogus"], "unrecognized arguments: --bogus"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    ([], "the following arguments are required: cmd"),
]


@pytest.mark.parametrize("args,needle", DESIGN_CLI_BAD, ids=[" ".join(a) or "no arguments" for a, _ in DESIGN_CLI_BAD])
def test_design_cli_malformed_arguments(args: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    from harness.design_cli import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    out = capsys.readouterr()
    err = [line for line in out.err.splitlines() if line.strip()]
    assert len(err) == 1 and ": error: " in err[0] and needle in err[0], out.err
    assert out.out == ""


# --- every option's range is argparse's: one line naming the option and the value, exit code 2 (a
# campaign with --workers -1 sat at 0 % with no error) ------------------------------------------------------

MAINS = {"codegen": "codegen.__main__", "codegen.target": "codegen.target.cli", "codegen.misra": "codegen.misra.cli",
         "codegen.fmu": "codegen.fmu.cli", "harness.tune": "harness.tune.cli", "harness.pil": "harness.pil.cli",
         "harness.campaign": "harness.campaign.cli",
         "harness.identify": "harness.identify.cli"}  # `python -m X` runs MAINS.get(X, X).main
FILE, DIR, MISSING = str(ROOT / "Makefile"), str(ROOT / "docs"), "/nonexistent/actuator.toml"
OUT_OF_RANGE = [  # (module, option, value, extra arguments)
    ("harness.campaign", "--workers", "-1", []), ("harness.campaign", "--n", "0", []),
    ("harness.campaign", "--seed", "-1", []), ("harness.campaign", "--duration", "-2", []),
    ("harness.campaign", "--duration", "nan", []), ("harness.campaign", "--out", FILE, []),
    ("harness.campaign", "--publish", FILE, []),
    ("harness.experiments", "--duration", "0", []), ("harness.experiments", "--workers", "0", []),
    ("harness.experiments", "--params", MISSING, []), ("harness.experiments", "--out", FILE, []),
    ("harness.tune", "--workers", "-1", []), ("harness.tune", "--maxiter", "0", []),
    ("harness.tune", "--out", FILE, []), ("harness.realism", "--out", FILE, []),
    ("harness.pil", "--duration", "0", []), ("harness.pil", "--fault-duration", "2.5", []),
    ("harness.pil", "--loop-duration", "-1", []), ("harness.pil", "--reps", "0", []),
    ("harness.pil", "--reps", "1001", []), ("harness.pil", "--out", DIR, []),
    ("harness.precision", "--duration", "0", []), ("harness.precision", "--duration", "61", []),
    ("harness.bench_controller", "--runs", "0", []), ("harness.bench_controller", "--c-steps", "0", []),
    ("harness.bench_controller", "--py-steps", "19", []), ("harness.bench_controller", "--cc", "icc", []),
    ("harness.bench_controller", "--out", DIR, []),
    ("harness.bench_sim", "--duration", "0", []), ("harness.bench_sim", "--fast-repeats", "0", []),
    ("harness.bench_sim", "--reference-repeats", "0", []), ("harness.bench_sim", "--scipy-repeats", "0", []),
    ("harness.bench_sim", "--substeps", "0", ["--substeps", "1"]), ("harness.bench_sim", "--baseline-rounds", "0", []),
    ("harness.bench_sim", "--repeats", "0", []), ("harness.bench_sim", "--report", DIR, []),
    ("harness.codegen_report", "--params", MISSING, []), ("harness.codegen_report", "--out", DIR, []),
    ("codegen", "--params", MISSING, []), ("codegen", "--out", FILE, []),
    ("codegen.target", "--precision", "quad", []), ("codegen.target", "--out", DIR, []),
    ("codegen.misra", "--src", "/nonexistent", []), ("codegen.misra", "--out", DIR, []),
    ("codegen.fmu", "--out", DIR, []), ("codegen.single", "--out", FILE, []),
    ("harness.design_cli", "--tf", "-1", ["delta0", "--x0", "0", "-0.04", "0"]),
    ("harness.design_cli", "--tf", "1e9", ["delta0", "--x0", "0", "-0.04", "0"]),
    ("harness.design_cli", "--params", MISSING, []),
    ("harness.identify", "--duration", "-1", ["reference", "--out", "x.csv"]),
    ("harness.identify", "--out", DIR, ["reference"]),
    ("harness.identify", "--plot", DIR, ["friction", FILE]),
    ("harness.identify", "--noise-scale", "-1", ["simulate-log", "--out", "x.csv"]),
]
SECONDS = 10  # an out-of-range option is refused before any work


def _alarm(signum: int, frame: object) -> None:
    raise TimeoutError(f"no argument error within {SECONDS} s: the command started working")


@pytest.mark.parametrize("module,option,value,extra", OUT_OF_RANGE,
                         ids=[f"{m} {o} {Path(v).name or v}" for m, o, v, _ in OUT_OF_RANGE])
def test_out_of_range_option_is_refused(module: str, option: str, value: str, extra: list[str],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    import importlib
    import signal

    main = importlib.import_module(MAINS.get(module, module)).main
    capsys.readouterr()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(SECONDS)
    try:
        with pytest.raises(SystemExit) as exc:
            main([*extra, option, value])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert exc.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err
    assert f": error: argument {option}" in err[0] and value in err[0], err[0]


def test_negative_workers_exit_at_once() -> None:
    # The reported case, as a user runs it: a process that ends with one line, not a campaign stuck at 0 %.
    proc = subprocess.run([sys.executable, "-m", "harness.campaign", "--workers", "-1"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == "python -m harness.campaign: error: argument --workers: -1 is not an integer >= 0\n"
