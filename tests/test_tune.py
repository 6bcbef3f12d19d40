"""harness.tune: the TOML writer, the search space and its constraints (the optimiser's run is measured by
``make tune``, not here: it compiles the suite's libraries and runs ~1000 candidates)."""

from __future__ import annotations

import math
import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from design import observer
from design import params as params_mod
from harness import tune
from harness.tune import search


@pytest.fixture(scope="module")
def params() -> params_mod.Params:
    return params_mod.load()

TOML = params_mod.DEFAULT_PATH


def _new_values() -> dict[tuple[str, str], object]:
    """Values that differ from the shipped file's (which the lead may retune at any time)."""
    doc = tomllib.loads(TOML.read_text())
    c, e = doc["controller"], doc["estimator"]
    new = {("controller", "Q_diag"): [2.0 * q + 1.0 for q in c["Q_diag"]], ("controller", "k1"): c["k1"] + 1.5,
           ("controller", "k2"): c["k2"] + 3.0, ("controller", "rho"): c["rho"] + 0.5,
           ("estimator", "q_w"): 3.0 * e["q_w"]}
    assert all(v != doc[sec][key] for (sec, key), v in new.items())
    return new


NEW = _new_values()


@pytest.fixture
def toml_copy(tmp_path: Path) -> Path:
    p = tmp_path / "actuator.toml"
    shutil.copyfile(TOML, p)
    return p


def _comment(line: str) -> str:
    return line[line.index("#"):] if "#" in line else ""


def test_write_values_round_trip(toml_copy: Path) -> None:
    before = toml_copy.read_text().splitlines(keepends=True)
    tune.write_values(toml_copy, NEW)
    after = toml_copy.read_text().splitlines(keepends=True)
    assert len(after) == len(before)
    changed = [i for i, (a, b) in enumerate(zip(before, after, strict=True)) if a != b]
    keys = [re.match(r"\s*([A-Za-z0-9_]+)\s*=", after[i]).group(1) for i in changed]  # type: ignore[union-attr]
    assert sorted(keys) == sorted(k for _, k in NEW)
    for i in changed:  # the trailing comment is kept byte for byte, at its column when the value fits
        assert _comment(after[i]) == _comment(before[i]) != ""
    k1_line = next(after[i] for i in changed if after[i].startswith("k1 "))
    assert k1_line.index("#") == before[changed[keys.index("k1")]].index("#")
    doc = tomllib.loads("".join(after))
    for (sec, key), v in NEW.items():
        assert doc[sec][key] == v
    # the profiles' inline Q_diag / k1 / k2 / rho are untouched, and the file still validates
    assert doc["profile"]["paper"]["controller"]["k1"] == 700.0
    p = params_mod.load(toml_copy)
    assert list(p.controller.Q_diag) == NEW[("controller", "Q_diag")] and p.estimator.q_w == NEW[("estimator", "q_w")]
    # writing the original values back restores the file byte for byte where the values format alike
    orig = tomllib.loads("".join(before))
    tune.write_values(toml_copy, {("controller", "k2"): orig["controller"]["k2"]})
    assert toml_copy.read_text().splitlines(keepends=True)[changed[keys.index("k2")]] == before[
        changed[keys.index("k2")]]


def test_write_values_only_the_named_section(toml_copy: Path) -> None:
    text = toml_copy.read_text()
    new = tune.edit_values(text, {("plant", "k"): 1.3})  # `k` of [plant], not k_stop, not [controller] k1
    diff = [(a, b) for a, b in zip(text.splitlines(), new.splitlines(), strict=True) if a != b]
    assert len(diff) == 1 and diff[0][1].startswith("k = 1.3 ") and _comment(diff[0][0]) == _comment(diff[0][1])


@pytest.mark.parametrize(("values", "words"), [
    ({("controller", "no_such_key"): 1.0}, ["[controller]", "no_such_key", "not found"]),
    ({("plant", "k1"): 1.0}, ["[plant]", "k1", "not found"]),  # k1 lives in [controller]
    ({("fit", "max_abs"): 1.0}, ["[fit]", "max_abs", "not found"]),  # only in the sub-tables of [fit]
    ({("nosection", "k1"): 1.0}, ["[nosection]", "k1"]),
])
def test_write_values_refuses_missing_keys(toml_copy: Path, values: dict, words: list[str]) -> None:
    before = toml_copy.read_bytes()
    with pytest.raises(ValueError) as exc:
        tune.write_values(toml_copy, {**NEW, **values})
    for w in words:
        assert w in str(exc.value)
    assert toml_copy.read_bytes() == before  # nothing written


def test_write_values_refuses_duplicates_and_multiline() -> None:
    dup = "[a]\nx = 1.0  # one\nx = 2.0  # two\n"
    with pytest.raises(ValueError, match=r"\[a\] x: found 2 times"):
        tune.edit_values(dup, {("a", "x"): 3.0})
    multi = "[a]\nx = [1.0,\n     2.0]  # c\n[b]\ny = 1  # z\n"
    with pytest.raises(ValueError, match=r"\[a\] x: its value spans"):
        tune.edit_values(multi, {("a", "x"): [3.0]})
    # the continuation line of the array is neither a header nor a key
    assert tune.edit_values(multi, {("b", "y"): 2}) == multi.replace("y = 1  # z", "y = 2  # z")


def test_write_values_validator_refuses_before_writing(toml_copy: Path) -> None:
    before = toml_copy.read_bytes()

    def refuse(text: str) -> None:
        params_mod.from_dict(tomllib.loads(text))

    with pytest.raises(ValueError, match="controller.k1"):
        tune.write_values(toml_copy, {("controller", "k1"): -1.0}, validate=refuse)
    assert toml_copy.read_bytes() == before


@pytest.mark.parametrize("v", [1.0e6, 1.0e4, 100.0, 117649.0, 7529536.0, 40.5, 47.8, 0.5e-6, 1.23456789e-7, 1e300,
                               -2.5e-8, 0.0])
def test_format_value_round_trips(v: float) -> None:
    s = tune.format_value(v)
    assert tomllib.loads(f"x = {s}")["x"] == v
    assert tune.format_value([v, v]) == f"[{s}, {s}]"


def test_format_value_refuses_non_finite() -> None:
    with pytest.raises(ValueError, match="finite"):
        tune.format_value(math.inf)


def test_candidate_round_trip_and_bounds(params: params_mod.Params) -> None:
    """A candidate is its parameter set (Q = diag(w^6, w^4, w^2)); the file's design sits inside the space."""
    c = tune.Candidate.of(params)
    # The file holds Q_diag = (w^6, w^4, w^2) to 7 significant digits (what report.values writes).
    assert c.params(params).controller.Q_diag == pytest.approx(params.controller.Q_diag, rel=5e-7)
    assert tune.Candidate.from_x(c.x).k1 == pytest.approx(c.k1, rel=1e-12)
    assert c.on_bound() == []
    lo = tune.Candidate(*(tune.BOUNDS[n][0] for n in tune.NAMES))
    assert lo.on_bound() == list(tune.NAMES)
    assert tune.Candidate(12.3456, 3129.9, 652.97, 9.3412e9).rounded() == tune.Candidate(12.3, 3130.0, 653.0, 9.34e9)


@pytest.mark.parametrize(("k1", "k2"), [(300.0, 1500.0), (50.0, 1500.0), (3000.0, 30.0), (56.0, 1500.0)])
def test_gain_margin_is_eq13(k1: float, k2: float) -> None:
    """The graded margin is positive exactly when observer.check_gains (eq. (13) as read) holds."""
    rho = 40.5
    assert (tune.gain_margin(tune.Candidate(12.0, k1, k2, 1e5), rho) > 0) == observer.check_gains(k1, k2, rho).ok


def test_constraints_score_infeasible(params: params_mod.Params) -> None:
    """Eq. (13) and the float limit are checked before any run (no library needed): both score INFEASIBLE."""
    bad_gain = tune.evaluate(tune.Candidate(12.0, 50.0, 1500.0, 1e5), params, {})
    assert bad_gain.J > search.INFEASIBLE and bad_gain.figures == ()
    fast = tune.Candidate(20.0, 3000.0, 1500.0, 1e5)  # delta(0) underflows a float beyond t_F = 3.3 s
    assert tune.float_tf_limit(20.0, params.controller.Ts) < params.controller.t_F_max
    assert tune.evaluate(fast, params, {}).J > search.INFEASIBLE


def test_design_rho_from_the_force(params: params_mod.Params) -> None:
    """rho = 1.1 x max |F_ext''| / M: the paper's force 500 sin(0.5 t) N gives 500 x 0.25 / 2.72 = 45.96 m/s^4
    of F'' / M; the acceleration decomposition's Lambda' = -F'' / M, its max over two periods (closed form)."""
    raw, rho = tune.design_rho(params)
    np.testing.assert_allclose(raw, 500.0 * 0.5**2 / params.plant.M, rtol=1e-6)  # closed form, sampled
    assert rho >= 1.1 * raw and rho == pytest.approx(1.1 * raw, rel=1e-2)


def test_float_limit() -> None:
    """delta(0) leaves the normal floats earlier for a faster loop (scan of plan.plan_gain)."""
    assert tune.float_tf_limit(10.0, 1e-3) > 5.0 > tune.float_tf_limit(14.0, 1e-3)


def test_cli_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert tune.main(["--params", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot be read" in err
    with pytest.raises(SystemExit) as exc:
        tune.main(["--no-such-flag"])
    assert exc.value.code == 2
