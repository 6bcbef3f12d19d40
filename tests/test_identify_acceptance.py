"""The identification acceptance table (harness.identify.acceptance), on one short case.

The full table (``python -m harness.identify acceptance``: 3 logs, 42 runs of 10 s) takes minutes; here the
same code path runs item 1 on one case: the static truth's log is simulated and identified (the 9.42 s
excitation), then the sine reference at t_F = 1 s for 2.5 s (the largest errors of the 10 s runs come
within the first second after t_F + 0.1 s) with the controller retuned by the identified block, unaware
(the file's friction) and with the exact truth. Asserted: the retuned controller's error is at least 5x
smaller than the unaware one's (measured 35x), as is the exact truth's; an independent comparison of two
runs, not a recorded figure. About 10 s on an idle machine (two cores).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from codegen.publish import inputs_digest, recorded
from design import params as params_mod
from harness.identify import acceptance, cli, excitation, simlog

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"items": ("static",), "duration": 2.5, "t_fs": (1.0,), "references": ("sine",)}


@pytest.fixture(scope="module")
def params() -> params_mod.Params:
    return params_mod.load()


@pytest.fixture(scope="module")
def progress() -> list[str]:
    return []


@pytest.fixture(scope="module")
def short(params: params_mod.Params, progress: list[str]) -> acceptance.Results:
    return acceptance.measure(params, workers=1, report=progress.append, **SHORT)


def test_retuned_controller_beats_the_unaware_one(short: acceptance.Results, progress: list[str]) -> None:
    identified, unaware, exact = (short.worst(f"static/{m}") for m in ("identified", "file", "truth"))
    print(f"\nsine, t_F = 1 s, {SHORT['duration']} s: identified {1e6 * identified:.1f} um, unaware "
          f"{1e6 * unaware:.1f} um, exact truth {1e6 * exact:.1f} um")
    assert np.isfinite([identified, unaware, exact]).all() and not short.failures
    assert unaware >= 5.0 * identified, (unaware, identified)
    assert unaware >= 5.0 * exact, (unaware, exact)
    # one progress line per log and per run
    assert len(progress) == 1 + 3 and progress[0].startswith("[1/4] log static truth, noise x1: identified")


def test_the_table(short: acceptance.Results, params: params_mod.Params, tmp_path: Path) -> None:
    digest = inputs_digest()
    path, text = acceptance.write(params, short, tmp_path, digest)
    assert path == tmp_path / "identify_acceptance.md" and recorded(path) == digest
    rows = [ln for ln in text.splitlines() if ln.startswith("| 1 |")]
    assert len(rows) == 3
    assert rows[0].rstrip(" |").endswith(("PASS", "**FAIL**"))  # the identified row is judged ...
    assert "<= 100" in rows[0] and all("(comparison)" in r for r in rows[1:])  # ... the others compared
    accuracy = next(ln for ln in text.splitlines() if ln.startswith("| static truth, noise x1 |"))
    assert "each abs(error) <= 5 %" in accuracy and " %)" in accuracy
    assert "max abs(sigma) after t_F + 0.1 s [um]" in text and "[N/(m/s)]" in text


def test_retuning_is_what_write_writes(short: acceptance.Results) -> None:
    fit = short.fits["static"]
    tun = acceptance.retuning(fit)
    assert {k: tun[k] for k in ("b_v", "F_c", "F_s", "v_w")} == {k: float(f"{fit.values[k]:.4g}")
                                                                  for k in ("b_v", "F_c", "F_s", "v_w")}
    assert tun["p_P_offset"] == -tun["p_N_offset"]


@pytest.mark.parametrize("kwargs,match", [
    ({"items": ("noise",)}, r"^items = \['noise'\]: 'noise' is judged against 'static'"),
    ({"items": ("nonsense",)}, r"^items = \['nonsense'\]: allowed values are"),
    ({"references": ("ramp",)}, r"^references = \['ramp'\]: allowed values are \['sine', 'constant'\]"),
    ({"t_fs": (0.0,)}, r"^t_fs = \[0.0\] s: each must be in \(0, inf\) s"),
    ({"duration": 3.0}, r"^duration = 3.0 s: allowed range is \(max t_F \+ 0.1 s, inf\) = \(3.1, inf\) s"),
    ({"seeds": 0}, r"^seeds = 0: allowed range is integers >= 1"),
    ({"workers": 0}, r"^workers = 0: allowed range is integers >= 1"),
])
def test_measure_rejects_bad_input(params: params_mod.Params, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        acceptance.measure(params, **kwargs)


@pytest.mark.parametrize("argv", [
    ["acceptance", "--workers", "0"], ["acceptance", "--workers", "x"], ["acceptance", "--seeds", "0"],
    ["acceptance", "--out", str(ROOT / "Makefile")], ["acceptance", "--params", "/nonexistent/actuator.toml"],
    ["acceptance", "--bogus"], ["simulate-log", "--out", "l.csv", "--sigma0", "0"],
    ["simulate-log", "--out", "l.csv", "--sigma1", "-1"],
])
def test_cli_rejects_bad_arguments(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith(cli.PROG) and ": error: " in err[0], err


def test_sigma1_needs_sigma0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert cli.main(["simulate-log", "--out", str(tmp_path / "l.csv"), "--sigma1", "300"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err == [f"{cli.PROG} simulate-log: error: --sigma1 = 300 N s/m: needs --sigma0 (the LuGre truth's "
                   "stiffness)"]
    assert not (tmp_path / "l.csv").exists()


def test_lugre_log(params: params_mod.Params) -> None:
    from harness.simulate import LuGre

    lugre = LuGre(sigma0=1e5, sigma1=simlog.bristle_damping(1e5, params.plant.M))
    assert lugre.sigma1 == pytest.approx(2 * 0.5 * np.sqrt(1e5 * 3.4))
    ref = excitation.design(params)
    dynamic = simlog.simulate_log(params, simlog.TRUTH, reference=ref, duration=0.6, lugre=lugre)
    static = simlog.simulate_log(params, simlog.TRUTH, reference=ref, duration=0.6)
    assert len(dynamic.t) == len(static.t) == 600
    assert not np.array_equal(dynamic.y, static.y)  # the truth changed (same noise seed)
    with pytest.raises(ValueError, match=r"^F_c = 0 N: a LuGre truth needs F_c, F_s in \(0, inf\) N"):
        simlog.simulate_log(params, {**simlog.TRUTH, "F_c": 0.0}, reference=ref, duration=0.6, lugre=lugre)
    with pytest.raises(ValueError, match=r"^sigma0 = -1.0: allowed range is \(0, inf\) N/m"):
        simlog.bristle_damping(-1.0, 3.4)


def test_simulate_log_lugre_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ref, log = tmp_path / "ref.csv", tmp_path / "log.csv"
    assert cli.main(["reference", "--out", str(ref)]) == 0
    capsys.readouterr()
    assert cli.main(["simulate-log", "--reference", str(ref), "--duration", "0.3", "--out", str(log),
                     "--sigma0", "1e5"]) == 0
    out = capsys.readouterr().out
    assert "LuGre sigma0 = 100000 N/m, sigma1 = 583.1 N s/m" in out  # the default damping ratio 0.5
    assert len(cli.logfile.read_log(log).t) == 300
