"""harness.tune: the TOML writer, the choice rule over every case, the staged runner, one --quick run."""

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
from harness.tune import choice
from harness.tune import grid as grid_mod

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
    assert choice.near_best(table) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="no admissible candidate"):
        tune.choose([S(1e-6, 1.0, False)])


def _ok(err_um: float, tv: float, t_sat: float = 0.0) -> tune.RunResult:
    return tune.RunResult(err_um * 1e-6, tv, t_sat, False, 6.0)


LEFT = tune.RunResult(math.nan, math.nan, math.nan, True, 0.79)


def _summary(w: float, runs: dict[str, tune.RunResult], float_ok: bool = True) -> tune.Summary:
    s = tune.Summary(tune.Candidate("eso", w, 1.0e5, 200.0, 1000.0, 40.5), float_ok=float_ok)
    for case in tune.CASES:
        if case.name in runs:
            s.runs[(case.name, tune.SEED)] = runs[case.name]
    return s


def test_choice_over_every_case_with_an_inadmissible_robustness_case() -> None:
    names = [c.name for c in tune.CASES]
    nominal = [n for n in names if not n.startswith("robust")]
    seeds = (tune.SEED,)
    # A: the most accurate on the paper's cases, but leaves the stroke on the robustness case at t_F = 1 s
    a = _summary(10.0, {**{n: _ok(1.0, 10.0) for n in names}, "robust tF=1": LEFT})
    # B: worst case 3 um (set by the robustness case), TV 20 V
    b = _summary(7.0, {**{n: _ok(2.0, 15.0) for n in names}, "robust tF=1": _ok(3.0, 20.0)})
    # C: worst 2.5 um, but TV 50 V > 2 x TV_ref = 40 V
    c = _summary(8.0, {**{n: _ok(1.5, 15.0) for n in names}, "robust tF=3": _ok(2.5, 50.0)})
    # D: most accurate and quiet everywhere, but saturated 5 ms on the robustness case at t_F = 3 s
    d = _summary(12.0, {**{n: _ok(0.5, 5.0) for n in names}, "robust tF=3": _ok(0.6, 6.0, t_sat=0.005)})
    # E: the robustness case not run (incomplete): not admissible; F: admissible but for the float range
    e = _summary(9.0, {n: _ok(0.1, 1.0) for n in nominal})
    f = _summary(14.0, {n: _ok(0.2, 2.0) for n in names}, float_ok=False)
    table = [a, b, c, d, e, f]
    scores = [s.score(tune.CASES, seeds) for s in table]
    assert [sc.admissible for sc in scores] == [False, True, True, False, False, False]
    assert scores[1].error == pytest.approx(3.0e-6) and scores[1].tv == 20.0 and scores[0].error == math.inf
    assert a.failed() == [("robust tF=1", "stroke")] and d.failed() == [("robust tF=3", "saturated")]
    ch = tune.choose(scores)
    assert ch.index == 1 and ch.best_error == pytest.approx(2.5e-6) and ch.tv_budget == 40.0
    # without the float criterion F wins; on the paper's cases alone A would have been chosen
    assert tune.choose([s.score(tune.CASES, seeds, float_check=False) for s in table]).index == 5
    paper = [k for k in tune.CASES if k.name in nominal]
    assert tune.choose([s.score(paper, seeds) for s in table[:3]]).index == 0
    # the bound: the robustness case's error is a lower bound of the worst; 3 um > 1.5 x 1.9 um is out
    assert b.lower_bound == pytest.approx(3.0e-6)
    assert choice.cannot_be_chosen(b.lower_bound, 1.9e-6) and not choice.cannot_be_chosen(b.lower_bound, 2.1e-6)
    assert not choice.cannot_be_chosen(b.lower_bound, math.inf)


def test_run_pruned_asks_before_each_candidate(monkeypatch: pytest.MonkeyPatch) -> None:
    from harness.tune import evaluate

    errs = {7.0: 2.0, 8.0: 5.0, 10.0: 1.0}  # um, every case
    monkeypatch.setattr(evaluate, "run_task", lambda t: _ok(errs[t.candidate.w], 10.0))
    order = [_summary(w, {}) for w in (7.0, 10.0, 8.0)]
    seen: list[float] = []

    def prune(s: tune.Summary) -> str:
        seen.append(s.candidate.w)
        done = [x.error() for x in order if x.complete(tune.CASES, (tune.SEED,))]
        return "dominated" if done and s.candidate.w == 8.0 and errs[8.0] > 1.5 * min(done) * 1e6 else ""

    evaluate.run_pruned(order, lambda s: [tune.Task(s.candidate, c, 1.0) for c in tune.CASES], prune, None, 1, "t")
    assert seen == [7.0, 10.0, 8.0]
    assert [s.pruned for s in order] == ["", "", "dominated"]
    assert order[1].complete(tune.CASES, (tune.SEED,)) and not order[2].runs


def test_grid_pairs_meet_eq13_and_rho_from_the_force() -> None:
    p = params_mod.load()
    raw, rho = tune.design_rho(p)
    assert raw == pytest.approx(500.0 * 0.5**2 / p.plant.M, rel=1e-6)  # max |F_ext''| / M
    assert rho >= tune.RHO_MARGIN * raw and rho == pytest.approx(tune.RHO_MARGIN * raw, rel=3e-3)
    pairs = tune.gain_pairs(rho)
    assert len(pairs) >= 2 and any(p_ not in tune.FIXED_PAIRS for p_ in pairs)  # Levant's rule is in
    assert all(observer.check_gains(k1, k2, rho).ok for k1, k2 in pairs)
    assert {(200.0, 1000.0), (300.0, 1500.0)} <= set(pairs) and not {(30.0, 100.0), (60.0, 200.0)} & set(pairs)
    cands = grid_mod.grid(rho, current=(p.controller.k1, p.controller.k2))
    assert any(c.Q_diag == tuple(p.controller.Q_diag) and (c.k1, c.k2) == (p.controller.k1, p.controller.k2)
               and c.q_w == p.estimator.q_w for c in cands)  # the committed design is in the grid


def test_cases_cover_start_up_and_robustness() -> None:
    by = {c.name: c for c in tune.CASES}
    p = params_mod.load()
    start = by["start-up"]
    got = (start.reference, start.t_F, start.valve, start.noise_scale, start.delay)
    assert got == ("constant", 1.0, "poly", 1.0, 0)
    assert start.spread_dict(p) is None
    for name, t_F in (("robust tF=1", 1.0), ("robust tF=3", 3.0)):
        r = by[name]
        assert (r.reference, r.t_F, r.valve, r.noise_scale, r.delay) == ("constant", t_F, "iso", 2.0, 1)
        assert r.spread_dict(p) == {"T": 303.0, "psi_scale": 1.05}
    assert by["sine M+20%"].spread_dict(p) == {"M": pytest.approx(1.2 * p.plant.M)}
    assert all(c.t_F + 0.1 < grid_mod.DURATION for c in tune.CASES) and grid_mod.DURATION >= 6.0


def test_plan_check_and_float_limit() -> None:
    for pc in tune.plan_checks((1.0e6, 1.0e4, 100.0), 1e-3):
        assert abs(pc.xs_tF).max() < 1e-12  # the sampled loop meets x_s = 0 at t_F
    assert tune.float_tf_limit(10.0, 1e-3) > 5.0 > tune.float_tf_limit(14.0, 1e-3)


# ~20 s on the 2-core machine (below the ~30 s that would call for @pytest.mark.slow)
def test_quick_end_to_end(tmp_path: Path, toml_copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = toml_copy.read_bytes()
    out = tmp_path / "out"
    assert tune.main(["--quick", "--params", str(toml_copy), "--out", str(out)]) == 0
    assert toml_copy.read_bytes() == before  # no --write: the file is untouched
    md = (out / "tune.md").read_text()
    assert (out / "figures" / "tune_tradeoff.png").stat().st_size > 10_000
    assert "**chosen**" in md and "## Candidates (ESO)" in md and "## Finalists" in md and "Levant" in md
    for case in tune.CASES:
        assert f"| {case.name} |" in md  # the case table, and a column of each table
    # the quick grid's w = 10, k2 = 500 leaves the stroke on the robustness case: inadmissible, not run further
    assert re.search(r"\| 10 \| 1e5 \| 150 \| 500 \|.*left stroke.*pruned: not admissible: stroke on robust tF=1", md)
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
