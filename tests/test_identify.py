"""Friction identification (harness.identify) on the simulated bench with a known truth friction.

Each case runs the ``reference`` excitation (9.42 s: 8 speeds 2 mm/s .. 0.3 m/s, both directions) through
the proposed controller of design/actuator.toml on the CVODES truth plant with the case's friction
(``spread``), F_ext = 0, bench sensors; the log (t,u,y,p_N,p_P) is identified and compared with the truth.

Asserted (the issue's acceptance figures): F_c, F_s, b_v within 5 %, v_s within 20 % (Stribeck case); the
pressure-offset bias within 5 %. v_w, for which the issue gives no figure: within 10 %. v_w is a velocity
scale seen only where |v| < ~2 v_w (4 mm/s), i.e. in the stick phases' creep at a few um per sample, so
its error grows fastest with the position noise (errors in the regressor v bias it up: +0.5..2 % at the
nominal noise, +4 % at twice the noise); 10 % is about seven standard errors. In the Coulomb-only case
(F_s = F_c) v_s has no effect on the map: the test asserts that the Stribeck term is found insignificant
and the file's v_s is kept. At twice the noise the standard errors double: the test asserts twice the
tolerances and prints the errors.

Measured (seed 1 unless noted; relative error, standard error in brackets):

=====================  ===========  ===========  ===========  ============  ===========  ==============
case                   b_v          F_c          F_s          v_s           v_w          bias
=====================  ===========  ===========  ===========  ============  ===========  ==============
Stribeck, seeds 1/2/3  +0.5/+0.2/   -0.1/-0.2/   +0.9/+0.1/   -6.3/+5.4/    +1.4/+0.5/   -0.00/-0.09/
                       +1.2 (1.5)   -0.2 (0.3)   +1.1 (0.8)   -0.3 (5.5)    +2.0 (1.2)   +0.03 N (0.04)
Coulomb only           +0.5 (1.0)   -0.3 (0.3)   -0.3 (0.3)   kept          +0.0 (2.3)   -0.02 N
Stribeck, 2x noise     -0.4 (2.7)   +0.1 (0.5)   +2.4 (2.1)   -15.6 (10.4)  +3.8 (3.0)   -0.01 N
Stribeck, 0.1 bar      +0.0 (1.4)   -0.0 (0.3)   -0.5 (0.8)   -1.2 (4.9)    -0.7 (1.3)   89.97 N of 90
=====================  ===========  ===========  ===========  ============  ===========  ==============

(percent; seeds 2 and 3 from the same runs outside the suite; the figures of this run are printed by the
tests, ``pytest -s``). The four simulations (fixtures, one each) take 12-18 s each with a load of 2.5-4.5 on
two cores, the module 66-72 s; at a load of 6-7 a simulation took 45 s. A 7.7 s excitation (plateaus of
0.3 s) raises v_s's standard error from 5.5 % to 8 % (+11 % with seed 2): 9.4 s is the shortest that keeps the 20 %
with a margin of about 3.5 standard errors.
"""

from __future__ import annotations

import difflib
import re
import shutil
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from design import params as params_mod
from harness import identify
from harness.identify import cli, excitation, fit, logfile, paramfile

ROOT = Path(__file__).resolve().parents[1]
STRIBECK = {"b_v": 50.0, "F_c": 50.0, "F_s": 70.0, "v_s": 0.01, "v_w": 2.0e-3}
COULOMB = {"b_v": 50.0, "F_c": 20.0, "F_s": 20.0, "v_s": 0.01, "v_w": 2.0e-3}
TOL = {"b_v": 0.05, "F_c": 0.05, "F_s": 0.05, "v_s": 0.20, "v_w": 0.10}  # relative; the issue's, and v_w's
P_OFFSET = 1.0e4  # Pa  0.1 bar: p_P reads +1e4 Pa, p_N -1e4 Pa


@pytest.fixture(scope="module")
def params() -> params_mod.Params:
    return params_mod.load()


def errors(result: fit.FrictionFit, truth: dict[str, float]) -> dict[str, float]:
    """Relative error of each identified parameter."""
    return {k: result.values[k] / truth[k] - 1.0 for k in truth}


def report(label: str, result: fit.FrictionFit, truth: dict[str, float]) -> str:
    """One line of measured errors and standard errors, in percent."""
    err = errors(result, truth)
    return (f"{label}: " + ", ".join(f"{k} {100 * err[k]:+.1f} % (se {100 * result.stderr[k] / truth[k]:.1f})"
                                     for k in truth) + f", bias {result.bias:.3f} N, rms {result.rms:.2f} N")


def assert_within(result: fit.FrictionFit, truth: dict[str, float], scale: float = 1.0,
                  names: tuple[str, ...] = ("b_v", "F_c", "F_s", "v_s", "v_w")) -> None:
    err = errors(result, truth)
    bad = {k: f"{100 * err[k]:+.2f} % (allowed {100 * scale * TOL[k]:g} %)" for k in names
           if not abs(err[k]) <= scale * TOL[k]}
    assert not bad, f"identified {result.values} against truth {truth}: {bad}"


# --- the simulated bench: one log per case (module scope: each simulation runs once) -----------------------


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The Stribeck case through the CLI: ``reference`` -> REF.csv -> ``simulate-log`` -> LOG.csv."""
    d = tmp_path_factory.mktemp("identify")
    ref, log = d / "ref.csv", d / "log.csv"
    assert cli.main(["reference", "--out", str(ref)]) == 0
    truth = [a for k, v in STRIBECK.items() for a in (f"--{k}", repr(v))]
    assert cli.main(["simulate-log", "--reference", str(ref), "--out", str(log), "--seed", "1", *truth]) == 0
    return {"dir": d, "ref": ref, "log": log}


@pytest.fixture(scope="module")
def stribeck_fit(cli_files: dict[str, Path], params: params_mod.Params) -> fit.FrictionFit:
    return identify.identify(identify.read_log(cli_files["log"]), params)


@pytest.fixture(scope="module")
def coulomb_fit(params: params_mod.Params) -> fit.FrictionFit:
    return identify.identify(identify.simulate_log(params, COULOMB, seed=1), params)


@pytest.fixture(scope="module")
def noisy_fit(params: params_mod.Params) -> fit.FrictionFit:
    return identify.identify(identify.simulate_log(params, STRIBECK, noise_scale=2.0, seed=1), params)


@pytest.fixture(scope="module")
def offset_fit(params: params_mod.Params) -> fit.FrictionFit:
    shifted = replace(params, sensors=replace(params.sensors, p_offset=P_OFFSET))
    return identify.identify(identify.simulate_log(shifted, STRIBECK, seed=1), shifted)


# --- accuracy ------------------------------------------------------------------------------------------------


def test_stribeck_case_within_acceptance(stribeck_fit: fit.FrictionFit) -> None:
    print("\n" + report("Stribeck, nominal noise", stribeck_fit, STRIBECK))
    assert stribeck_fit.stribeck
    assert_within(stribeck_fit, STRIBECK)
    assert abs(stribeck_fit.bias) < 1.0  # N: no offset in the file's [sensors]


def test_coulomb_case_within_acceptance(coulomb_fit: fit.FrictionFit, params: params_mod.Params) -> None:
    print("\n" + report("Coulomb only", coulomb_fit, COULOMB))
    assert not coulomb_fit.stribeck, f"F_s = F_c, yet the Stribeck term was found (likelihood ratio {coulomb_fit.lr})"
    assert coulomb_fit.values["v_s"] == params.plant.v_s  # not identified: kept
    assert np.isnan(coulomb_fit.stderr["v_s"])
    assert_within(coulomb_fit, COULOMB, names=("b_v", "F_c", "F_s", "v_w"))


def test_twice_the_noise(noisy_fit: fit.FrictionFit) -> None:
    print("\n" + report("Stribeck, 2x noise (y 1 um, p 1000 Pa)", noisy_fit, STRIBECK))
    assert noisy_fit.stribeck
    assert_within(noisy_fit, STRIBECK, scale=2.0)


def test_pressure_offset_bias(offset_fit: fit.FrictionFit, params: params_mod.Params) -> None:
    print("\n" + report("Stribeck, p_offset 0.1 bar", offset_fit, STRIBECK))
    bias = params.plant.S * 2.0 * P_OFFSET  # S (o_P - o_N) = 0.0045 m^2 x 2e4 Pa = 90 N
    assert offset_fit.bias == pytest.approx(bias, rel=0.05)
    assert offset_fit.dp_offset == pytest.approx(2.0 * P_OFFSET, rel=0.05)
    # The step's calibration: p_P reads +P_OFFSET and p_N -P_OFFSET ([sensors] convention), which it subtracts.
    off = paramfile.offsets(offset_fit)
    assert off["p_P_offset"] == pytest.approx(P_OFFSET, rel=0.05) and off["p_N_offset"] == -off["p_P_offset"]
    assert_within(offset_fit, STRIBECK)


# --- the CLI round trip -----------------------------------------------------------------------------------------


def test_cli_round_trip_writes_the_parameter_file(cli_files: dict[str, Path], capsys: pytest.CaptureFixture[str]
                                                  ) -> None:
    d = cli_files["dir"]
    target, png = d / "actuator.toml", d / "friction.png"
    shutil.copy(ROOT / "design" / "actuator.toml", target)
    before = target.read_text()
    capsys.readouterr()
    assert cli.main(["friction", str(cli_files["log"]), "--params", str(target), "--write", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    printed = tomllib.loads(out)["plant"]  # the printed block is TOML
    loaded = params_mod.load(target)
    for k in STRIBECK:
        assert getattr(loaded.plant, k) == printed[k], k
        assert abs(printed[k] / STRIBECK[k] - 1) <= TOL[k], (k, printed[k])
    assert re.search(r"fit residual: rms [0-9.]+ N, max [0-9.]+ N", out)
    assert png.stat().st_size > 10_000
    # only friction lines of [plant] and the offsets of [controller] changed (edited in place when present,
    # inserted after b_v when absent)
    diff = [ln for ln in difflib.unified_diff(before.splitlines(), target.read_text().splitlines(), lineterm="", n=0)
            if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
    assert diff and all(re.match(r"[+-](b_v|F_c|F_s|v_s|v_w|p_N_offset|p_P_offset) = ", ln) for ln in diff), diff
    # The truth has no pressure offset: the calibration written is within 1 % of the 0.1 bar offsets of the
    # acceptance case, and antisymmetric.
    off = tomllib.loads(out)["controller"]
    assert abs(off["p_P_offset"]) < 1e3 and off["p_N_offset"] == -off["p_P_offset"]
    assert (loaded.controller.p_N_offset, loaded.controller.p_P_offset) == (off["p_N_offset"], off["p_P_offset"])
    removed = {ln[1:].split("=")[0].strip(): ln.split("#", 1)[-1] for ln in diff if ln[0] == "-"}
    added = {ln[1:].split("=")[0].strip(): ln.split("#", 1)[-1] for ln in diff if ln[0] == "+"}
    assert all(added[k] == c for k, c in removed.items())  # the comments kept


def test_write_inserts_absent_keys_after_b_v(cli_files: dict[str, Path], stribeck_fit: fit.FrictionFit,
                                             coulomb_fit: fit.FrictionFit) -> None:
    target = cli_files["dir"] / "bare.toml"
    lines = (ROOT / "design" / "actuator.toml").read_text().splitlines(keepends=True)
    text = "".join(ln for ln in lines if not re.match(r"\s*(F_c|F_s|v_s|v_w)\s*=", ln))
    target.write_text(text)
    assert not {"F_c", "F_s", "v_s", "v_w"} & set(tomllib.loads(text)["plant"])
    written = paramfile.write_params(target, stribeck_fit)
    new = target.read_text().splitlines()
    at = next(i for i, ln in enumerate(new) if ln.startswith("b_v ="))
    assert [ln.split("=")[0].strip() for ln in new[at:at + 5]] == ["b_v", "F_c", "F_s", "v_s", "v_w"]
    assert "# N " in new[at + 1] and "# m/s " in new[at + 4]  # unit comments
    assert len(new) == len(text.splitlines()) + 4
    loaded = params_mod.load(target)
    assert {k: getattr(loaded.plant, k) for k in written} == written
    # Coulomb only: v_s not identified, so not written (the file's stays)
    written = paramfile.write_params(target, coulomb_fit)
    assert "v_s" not in written
    assert params_mod.load(target).plant.v_s == loaded.plant.v_s


# --- the excitation ------------------------------------------------------------------------------------------


def test_excitation_shape_and_limits(params: params_mod.Params, tmp_path: Path) -> None:
    exc = excitation.design(params)
    assert exc.duration == pytest.approx(9.4157, abs=1e-3)
    Ts = 1e-4
    tab = exc.table(Ts)
    t, y, dy, ddy, dddy = tab.T
    assert np.abs(y).max() <= 0.06 + 1e-12 < params.domain.y_max
    g = params.guard
    assert np.abs(dy).max() <= g.dy_ref_abs and np.abs(ddy).max() <= g.ddy_ref_abs
    assert np.abs(dddy).max() <= g.dddy_ref_abs
    # each column is the derivative of the previous one (C^3), and y''' is continuous (no jump between samples)
    for lo, hi in ((y, dy), (dy, ddy), (ddy, dddy)):
        assert np.abs(np.gradient(lo, Ts) - hi)[1:-1].max() <= 1e-3 * np.abs(hi).max()
    fine = exc.table(Ts / 10)[:, 4]  # y''' Lipschitz: its largest step shrinks with the sample step (a jump would not)
    assert np.abs(np.diff(fine)).max() <= 0.15 * np.abs(np.diff(dddy)).max()
    # at rest at both ends; plateaus at every speed, both directions
    assert np.allclose(tab[0, 1:], 0) and np.allclose(tab[-1, 1:], 0, atol=1e-9)
    for v in exc.speeds:
        for sign in (1, -1):
            assert np.sum(np.abs(dy - sign * v) < 1e-12) * Ts >= 0.1, (v, sign)
    assert exc.speeds[0] == pytest.approx(2e-3) and exc.speeds[-1] == pytest.approx(0.3)
    assert np.allclose(np.diff(np.log(exc.speeds)), np.log(150) / 7)
    # the callable agrees with the table and with the CSV written by `reference`
    assert np.allclose([exc(float(tk)) for tk in t[::997]], tab[::997, 1:], rtol=0, atol=1e-12)
    path = tmp_path / "ref.csv"
    assert cli.main(["reference", "--out", str(path)]) == 0
    assert path.read_text().splitlines()[0] == "t,y_ref,dy_ref,ddy_ref,dddy_ref"
    ref = excitation.read_reference(path)
    assert np.allclose(np.diff(ref.table[:, 0]), params.controller.Ts, rtol=1e-9, atol=0)
    assert ref.duration == pytest.approx(exc.duration, abs=params.controller.Ts)
    # 12 significant digits; the t read back moves a segment's end by ~1e-15 s, so the atol
    assert np.allclose(ref.table[:, 1:], exc.evaluate(ref.table[:, 0]), rtol=1e-10, atol=1e-9)


def test_reference_duration_option(tmp_path: Path, params: params_mod.Params) -> None:
    out = tmp_path / "ref.csv"
    assert cli.main(["reference", "--out", str(out), "--duration", "12"]) == 0
    assert identify.read_reference(out).duration == pytest.approx(12.0, abs=2 * params.controller.Ts)
    with pytest.raises(ValueError, match="duration = 1.0 s"):
        excitation.design(params, 1.0)
    tight = replace(params, guard=replace(params.guard, dddy_ref_abs=100.0))
    with pytest.raises(ValueError, match=r"guard.dddy_ref_abs = 100 m/s\^3: the excitation's peak dddy_ref is 535"):
        excitation.design(tight)


# --- bad input -----------------------------------------------------------------------------------------------


def synthetic_log(n: int = 4000, amp: float = 0.05, omega: float = 6.0) -> logfile.Log:
    """A log of a sine motion with a Coulomb force in the pressures (no closed loop; for the error cases)."""
    t = 1e-3 * np.arange(n)
    y, v = amp * np.sin(omega * t), amp * omega * np.cos(omega * t)
    dp = (30.0 * np.tanh(v / 2e-3) + 50.0 * v) / 0.0045
    return logfile.Log(t=t, u=np.zeros(n), y=y, p_N=3e5 - dp / 2, p_P=3e5 + dp / 2)


def write_csv(path: Path, header: str, rows: np.ndarray) -> Path:
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:.12g}" for v in r) for r in rows) + "\n")
    return path


def log_rows(log: logfile.Log) -> np.ndarray:
    return np.column_stack([log.t, log.u, log.y, log.p_N, log.p_P])


@pytest.mark.parametrize("case,match", [
    ("missing", r"column 'p_P' missing"),
    ("nan", r"row 12: p_N = 'nan' is not a finite number"),
    ("text", r"row 7: y = 'x' is not a finite number"),
    ("order", r"row 102: t = 0.0985 s is not after the previous 0.099 s"),
    ("spacing", r"row 52: t = .* the log's sample spacing is 0.001 s"),
    ("mm", r"y = .* is outside \[-1, 1\] m: is the log in m\?"),
    ("bar", r"p_N = .* is outside \[1000, 5e\+06\] Pa: is the log in Pa\?"),
])
def test_bad_log_one_line_error(tmp_path: Path, case: str, match: str) -> None:
    rows = log_rows(synthetic_log(400))
    header = "t,u,y,p_N,p_P"
    if case == "missing":
        header, rows = "t,u,y,p_N", rows[:, :4]
    elif case == "nan":
        rows[10, 3] = np.nan
    elif case == "order":
        rows[100, 0] = 0.0985
    elif case == "spacing":
        rows[50:, 0] += 0.0004
    elif case == "mm":
        rows[:, 2] *= 1e3
        rows[0, 2] = 5.0
    elif case == "bar":
        rows[:, 3] /= 1e5
    path = write_csv(tmp_path / "log.csv", header, rows)
    if case == "text":
        lines = path.read_text().splitlines()
        lines[6] = lines[6].split(",")[0] + ",0,x,3e5,3e5"
        path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=match) as info:
        logfile.read_log(path)
    assert "\n" not in str(info.value)


def test_too_short_and_narrow_logs(params: params_mod.Params) -> None:
    with pytest.raises(ValueError, match=r"^t: the log has 300 samples .* at least 420"):
        fit.identify(synthetic_log(300), params)
    # a slow sine: no usable |v| >= 0.1 m/s
    with pytest.raises(ValueError, match=r"^v: \d+ usable samples with v > 0, \|v\| >= 0.1 m/s \(viscous range"):
        fit.identify(synthetic_log(20000, amp=0.01, omega=3.0), params)


def test_cli_bad_input_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = write_csv(tmp_path / "bad.csv", "t,u,y,p_N", log_rows(synthetic_log(50))[:, :4])
    capsys.readouterr()
    assert cli.main(["friction", str(bad), "--plot", str(tmp_path / "f.png")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "column 'p_P' missing" in err[0] and err[0].startswith(cli.PROG + " friction: error:")
    for argv in (["friction", str(bad), "--window", "0"], ["friction", str(tmp_path / "none.csv")],
                 ["reference", "--out", str(tmp_path), "--duration", "5"], ["reference", "--out", "r.csv",
                                                                            "--duration", "1"],
                 ["simulate-log", "--out", "l.csv", "--v_w", "1"], ["simulate-log", "--out", "l.csv",
                                                                   "--F_c", "-1"]):
        with pytest.raises(SystemExit) as info:
            cli.main(argv)
        assert info.value.code == 2, argv
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert len(err) == 1, (argv, err)
