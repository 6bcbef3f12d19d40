"""harness.tune: the TOML writer, the choice rule, and one --quick end-to-end run."""

from __future__ import annotations

import math
import re
import shutil
import tomllib
from pathlib import Path

import pytest

from design import observer
from design import params as params_mod
from harness import tune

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


def test_choice_rule_on_a_synthetic_table() -> None:
    S = tune.Score
    table = [
        S(error=1.0e-6, tv=40.0, admissible=True),   # 0: most accurate, but TV 40 > budget
        S(error=1.4e-6, tv=10.0, admissible=True),   # 1: within 1.5 e*: sets TV_ref = 10 -> budget 20
        S(error=1.2e-6, tv=19.0, admissible=True),   # 2: chosen: the best error within the budget
        S(error=1.2e-6, tv=19.5, admissible=True),   # 3: same error, more TV: the tie goes to 2
        S(error=0.5e-6, tv=5.0, admissible=False),   # 4: inadmissible (e.g. left the stroke): ignored
        S(error=3.0e-6, tv=4.0, admissible=True),    # 5: least TV but beyond 1.5 e*: does not set TV_ref
        S(error=math.nan, tv=math.nan, admissible=True),  # 6: no numbers: ignored
    ]
    c = tune.choose(table)
    assert c.index == 2
    assert c.best_error == 1.0e-6 and c.tv_reference == 10.0 and c.tv_budget == 20.0
    # a generous budget gives the most accurate; a strict error band changes TV_ref
    assert tune.choose(table, tv_factor=4.0).index == 0
    assert tune.choose(table, err_factor=3.0).tv_reference == 4.0
    assert tune.choose(table, err_factor=3.0).index == 5  # budget 8 V: only 5 (4 V) is within it
    with pytest.raises(ValueError, match="no admissible candidate"):
        tune.choose([S(1e-6, 1.0, False)])


def test_grid_pairs_meet_eq13_and_rho_from_the_force() -> None:
    p = params_mod.load()
    raw, rho = tune.design_rho(p)
    assert raw == pytest.approx(500.0 * 0.5**2 / p.plant.M, rel=1e-6)  # max |F_ext''| / M
    assert rho >= tune.RHO_MARGIN * raw and rho == pytest.approx(tune.RHO_MARGIN * raw, rel=3e-3)
    pairs = tune.gain_pairs(rho)
    assert len(pairs) >= 2 and any(p_ not in tune.FIXED_PAIRS for p_ in pairs)  # Levant's rule is in
    assert all(observer.check_gains(k1, k2, rho).ok for k1, k2 in pairs)
    assert min(k1 for k1, _ in pairs) < max(k1 for k1, _ in pairs)


def test_plan_check_and_float_limit() -> None:
    for pc in tune.plan_checks((1.0e6, 1.0e4, 100.0), 1e-3):
        assert abs(pc.xs_tF).max() < 1e-12  # the sampled loop meets x_s = 0 at t_F
    assert tune.float_tf_limit(10.0, 1e-3) > 5.0 > tune.float_tf_limit(14.0, 1e-3)


# ~13 s on the 2-core machine (below the ~30 s that would call for @pytest.mark.slow)
def test_quick_end_to_end(tmp_path: Path, toml_copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = toml_copy.read_bytes()
    out = tmp_path / "out"
    assert tune.main(["--quick", "--params", str(toml_copy), "--out", str(out)]) == 0
    assert toml_copy.read_bytes() == before  # no --write: the file is untouched
    md = (out / "tune.md").read_text()
    assert (out / "figures" / "tune_tradeoff.png").stat().st_size > 10_000
    assert "**chosen**" in md and "## Candidates (ESO)" in md and "Levant" in md
    vals = dict(re.findall(r"^\[controller\] (k1|k2|rho) = (\S+)$", md, re.M))
    chk = observer.check_gains(float(vals["k1"]), float(vals["k2"]), float(vals["rho"]))
    assert chk.ok, chk.message()
    assert "would write into" in capsys.readouterr().out


def test_cli_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert tune.main(["--params", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot be read" in err
    with pytest.raises(SystemExit) as exc:
        tune.main(["--no-such-flag"])
    assert exc.value.code == 2
