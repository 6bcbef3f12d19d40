"""Monte-Carlo campaign: Dask results equal serial ones; resume skips rows; extension is deterministic;
the draws (plant spread with a physical V0, bench sensors) and the acceptance criteria."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from harness import campaign

N = 6
DURATION = 3.5  # s: past the largest t_F (3 s), so every run has after-t_F metrics
CFG = campaign.CampaignConfig(seed=2024, duration=DURATION)  # bench sensors (the default)


def _same(a: list[dict], b: list[dict]) -> bool:
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        if ra.keys() != rb.keys():
            return False
        for k, va in ra.items():
            vb = rb[k]
            if isinstance(va, float) and math.isnan(va):
                if not (isinstance(vb, float) and math.isnan(vb)):
                    return False
            elif va != vb:
                return False
    return True


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> tuple[Path, list[dict]]:
    out = tmp_path_factory.mktemp("serial")
    return out, campaign.execute(CFG, N, out, workers=0, progress=False, batch=2)


def test_draws_depend_on_seed_and_index_only() -> None:
    params = campaign.load_params()
    a = campaign.draw(CFG, 3, params)
    assert a == campaign.draw(CFG, 3, params)
    assert a != campaign.draw(CFG, 4, params)
    assert a != campaign.draw(campaign.CampaignConfig(seed=2025, duration=DURATION), 3, params)
    lo, hi = campaign.SPREAD_RANGES["phi_scale"]
    assert lo <= a.spread["phi_scale"] <= hi and a.t_F in campaign.T_F_CHOICES
    assert list(a.spread) == list(campaign.fs.SPREAD_NAMES)


def test_draw_ranges_and_physical_chamber_volume() -> None:
    """V0 / S beyond the end stop for every draw (the former 0.9 V0 put 40 % inside the stroke);
    noise scale, pressure offset and delay over their ranges; y_quant from [sensors]."""
    params = campaign.load_params()
    pl, sp = params.plant, params.sensors
    specs = [campaign.draw(CFG, i, params) for i in range(2000)]
    V0 = np.array([s.spread["V0"] for s in specs])
    S = np.array([s.spread["S"] for s in specs])
    assert np.all(V0 / S >= pl.y_stop + campaign.V0_STOP_MARGIN)
    assert np.all(V0 <= campaign.V0_MAX_FACTOR * pl.V0)
    assert (V0 / S).min() < pl.y_stop + 2e-3 and V0.max() > 1.09 * pl.V0  # the interval is used end to end
    scale = np.array([s.noise_scale for s in specs])
    assert scale.min() >= 0 and scale.max() <= campaign.NOISE_SCALE_MAX and scale.max() > 1.9 and scale.min() < 0.1
    np.testing.assert_allclose([s.y_noise for s in specs], scale * sp.y_noise)
    np.testing.assert_allclose([s.p_noise for s in specs], scale * sp.p_noise)
    off = np.array([s.p_offset for s in specs])
    assert off.min() >= -2e3 and off.max() <= 2e3 and off.min() < -1.9e3 and off.max() > 1.9e3
    delay = np.array([s.delay for s in specs])
    assert set(delay) == {0, 1} and 0.45 < delay.mean() < 0.55
    assert all(s.y_quant == sp.y_quant for s in specs)
    M = np.array([s.spread["M"] for s in specs]) / pl.M
    assert M.min() >= 0.8 and M.max() <= 1.2  # the rest of the spread as before


def test_bench_sensor_draws_are_applied_and_recorded(serial) -> None:
    """The row records the sensor draw; the noise is Sensors.bench's stream for the row's seed."""
    _, rows = serial
    params = campaign.load_params()
    n = CFG.sim_config(params.controller.Ts).n_samples
    for r in rows:
        spec = campaign.draw(CFG, r["index"], params)
        for k in ("noise_scale", "y_noise", "y_quant", "p_noise", "p_offset", "delay", "noise_seed"):
            assert r[k] == getattr(spec, k), k
        p, noise = campaign.inputs(spec, 5e5, n, "bench", params)
        P = dict(zip(campaign.fs.PARAM_NAMES, p, strict=True))
        assert (P["y_quant"], P["p_offset"], P["delay"]) == (spec.y_quant, spec.p_offset, spec.delay)
        sensors = campaign.bench_sensors(spec, params)
        kw, ref_noise = campaign.fs.sensor_inputs(sensors, n)
        np.testing.assert_array_equal(noise, ref_noise)
        assert kw == {"delay": spec.delay, "y_quant": spec.y_quant, "p_offset": spec.p_offset}
    assert {r["delay"] for r in rows} <= {0, 1}


def test_ideal_sensors_apply_no_sensor_draw(tmp_path) -> None:
    cfg = campaign.CampaignConfig(seed=2024, duration=DURATION, sensors="ideal")
    rows = campaign.execute(cfg, 2, tmp_path, workers=0, progress=False)
    params = campaign.load_params()
    spec = campaign.draw(cfg, 0, params)
    p, noise = campaign.inputs(spec, 5e5, 100, "ideal", params)
    assert noise is None
    for r in rows:
        assert (r["y_noise"], r["p_noise"], r["p_offset"], r["delay"], r["y_quant"]) == (0.0, 0.0, 0.0, 0, 0.0)
        assert np.isfinite(r["max_sigma_after_tF"])


def test_dask_equals_serial(serial, tmp_path) -> None:
    _, rows_serial = serial
    rows_dask = campaign.execute(CFG, N, tmp_path, workers=2, progress=False, batch=2)
    assert [r["index"] for r in rows_dask] == list(range(N))
    assert _same(rows_dask, rows_serial)
    assert _same(campaign.read_table(tmp_path / "runs.parquet"), rows_serial)
    assert all(np.isfinite(r["max_sigma_after_tF"]) for r in rows_serial)


def test_resume_skips_and_extend_adds_deterministically(serial, tmp_path, monkeypatch) -> None:
    out, rows_serial = serial
    calls: list[int] = []
    real = campaign.run_batch

    def spy(lib, cfg_dict, indices, p0, params):  # noqa: ANN001, ANN202
        calls.extend(indices)
        return real(lib, cfg_dict, indices, p0, params)

    monkeypatch.setattr(campaign.run, "run_batch", spy)  # execute looks it up there
    table = out / "runs.parquet"
    mtime = table.stat().st_mtime_ns
    again = campaign.execute(CFG, N, out, workers=0, progress=False)
    assert calls == [] and table.stat().st_mtime_ns == mtime  # nothing re-run, nothing rewritten
    assert _same(again, rows_serial)

    extended = campaign.execute(CFG, N + 3, out, workers=0, progress=False)
    assert calls == [N, N + 1, N + 2]
    assert _same(extended[:N], rows_serial)
    fresh = campaign.execute(CFG, N + 3, tmp_path, workers=0, progress=False, batch=4)
    assert _same(extended, fresh)  # extension equals a campaign run at N + 3 from scratch


def test_other_config_refuses_the_same_folder(serial) -> None:
    out, _ = serial
    with pytest.raises(ValueError, match="another --out"):
        campaign.execute(campaign.CampaignConfig(seed=1, duration=DURATION), N, out, workers=0, progress=False)


def _metrics(**kw: float) -> dict[str, float]:
    m = {"sim_failure": 0.0, "n_sim_fail": 0.0, "t_sim_fail": float("nan"), "sim_fail_bits": 0.0, "n_nonfinite": 0.0,
         "y_absmax": 0.04, "energy_u2": 1.0, "total_variation_u": 100.0, "max_sigma_after_tF": 0.5e-3}
    m.update(kw)
    return m


def test_classify_puts_simulator_failure_first() -> None:
    y_max = 0.072
    assert campaign.classify(_metrics(), y_max) == ""
    assert campaign.classify(_metrics(y_absmax=0.08), y_max).startswith("beyond stroke")
    # The documented blow-up (seed 0, run 569): |y| 3.8e139 m was counted as beyond stroke.
    blown = _metrics(sim_failure=1.0, n_sim_fail=4835.0, t_sim_fail=5.166, sim_fail_bits=32.0, n_nonfinite=4829.0,
                     y_absmax=3.8e139)
    reason = campaign.classify(blown, y_max)
    assert reason.startswith("simulator failure:") and "RK4 step unstable" in reason and "5.166" in reason
    assert campaign.classify(_metrics(energy_u2=float("nan")), y_max).startswith("non-finite controller output")
    # The campaign's failure bound: 1 mm after t_F.
    assert campaign.FAIL_MAX_SIGMA == 1e-3
    assert campaign.classify(_metrics(max_sigma_after_tF=0.99e-3), y_max) == ""
    assert campaign.classify(_metrics(max_sigma_after_tF=1.01e-3), y_max).startswith("max error after t_F")


def _row(i: int, reason: str = "", **kw) -> dict:
    r = {"index": i, "failed": bool(reason), "reason": reason, "n_nonfinite": 0.0, "noise_scale": 2.0 * i / 100,
         "delay": i % 2, "max_sigma_after_tF": 0.5e-3, "t_F": 2.0, "reference": "sine"}
    r.update(kw)
    return r


def test_acceptance_criteria_pass_and_fail() -> None:
    """>= 99 % within 1 mm passes at 1 failure in 100 and fails at 2; any stroke, non-finite or
    simulator failure fails its own line."""
    ok = [_row(i) for i in range(99)] + [_row(99, "max error after t_F: 1.20 mm > 1 mm", max_sigma_after_tF=1.2e-3)]
    res = campaign.criteria(ok)
    assert [passed for _, passed, _ in res] == [True, True, True, True]
    assert res[0][2] == "99 / 100 = 99.0 %"
    two = ok[:98] + [_row(98, "beyond stroke: |y| reached 75.0 mm > 72 mm"), ok[99]]
    assert [passed for _, passed, _ in campaign.criteria(two)] == [False, False, True, True]
    bad = ok[:97] + [_row(97, "non-finite controller output: u was NaN or +/-Inf"),
                     _row(98, "simulator failure: RK4 step unstable", n_nonfinite=3.0), ok[99]]
    res = campaign.criteria(bad)
    assert [passed for _, passed, _ in res] == [False, True, False, False]
    assert res[2][2] == "2" and res[3][2] == "1"


def _relabelled(rows: list[dict], labels: list[tuple]) -> list[dict]:
    """The campaign's rows with (failed reason, delay, noise scale, max |sigma| after t_F + 0.1 s) set by hand."""
    out = []
    for r, (reason, delay, scale, late) in zip(rows, labels, strict=True):
        out.append({**r, "failed": bool(reason), "reason": reason, "delay": delay, "noise_scale": scale,
                    "n_nonfinite": 0.0, "max_sigma_after_tF_0.1": late})
    return out


def test_summary_states_criteria_and_sensor_bins(serial) -> None:
    _, rows = serial
    table = _relabelled(rows, [("beyond stroke: |y| reached 75.0 mm > 72 mm", 0, 0.2, 1e-4),
                               ("max error after t_F: 1.20 mm > 1 mm", 1, 0.7, 1e-4),
                               ("", 0, 1.0, 1e-4), ("", 1, 1.7, 1e-4), ("", 0, 2.0, 3e-4), ("", 0, 0.4, 1.5e-4)])
    text = campaign.summary_markdown(table, CFG)
    # Counted by hand from the six labels: 4 of 6 within 1 mm, 1 beyond the stroke; within 0.2 mm after
    # t_F + 0.1 s (CFG has seal friction): rows 2, 3 and 5 (row 4 has 0.3 mm, rows 0 and 1 failed).
    for line in ("- **FAIL**: >= 99 % of the runs within 1 mm after t_F: measured 4 / 6 = 66.7 %",
                 "- **FAIL**: 0 runs beyond the stroke: measured 1",
                 "- **PASS**: 0 runs non-finite (controller output or plant state): measured 0",
                 "- **PASS**: 0 simulator failures: measured 0",
                 "- **FAIL**: >= 99 % of the runs within 0.2 mm after t_F + 0.1 s (seal friction, controller "
                 "retuned): measured 3 / 6 = 50.0 %",
                 # noise scale bins [lo, hi), the last closed: {0.2 failed, 0.4}, {0.7 failed}, {1.0}, {1.7, 2.0}
                 "| [0, 0.5) | 1 / 2 (50.0 %) |", "| [0.5, 1) | 1 / 1 (100.0 %) |", "| [1, 1.5) | 0 / 1 (0.0 %) |",
                 "| [1.5, 2] | 0 / 2 (0.0 %) |",
                 # delay 0: rows 0 (failed), 2, 4, 5; delay 1: rows 1 (failed), 3
                 "| 0 | 1 / 4 (25.0 %) |", "| 1 | 1 / 2 (50.0 %) |"):
        assert line in text.splitlines(), line
    assert "\nFailures: **2 / 6** (33.3 %);" in text
    assert "Failure rate by noise scale" in text and "Failure rate by delay" in text
    assert "V0 in [S (y_stop + 1 mm), 1.1 V0]" in text
    assert "Failure rate by valve gain g" in text and "| [1.05, 1.1] |" in text
    assert "p50" in text and "p99" in text


def test_blown_up_run_is_a_simulator_failure(serial, monkeypatch) -> None:
    """Runs whose spread makes the integration blow up (1 g carriage: h |lambda| >> 2.785; a valve
    1e4 times the fit) reach |y| ~ 1e90 m; the campaign counts them as simulator failures with NaN
    metrics, not beyond stroke."""
    out, _ = serial
    lib, p0, params = campaign.prepare(CFG, out)
    real = campaign.draw

    def broken(cfg, index, params_):  # noqa: ANN001, ANN202
        spec = real(cfg, index, params_)
        spread = dict(spec.spread)
        if index == 1:
            spread["M"] = 1e-3
        if index == 2:
            spread["psi_scale"] = 1e4
        return dataclasses.replace(spec, spread=spread)

    monkeypatch.setattr(campaign.run, "draw", broken)  # run_batch looks it up there
    rows = campaign.run_batch(lib, dataclasses.asdict(CFG), [0, 1, 2], p0, params)
    assert not rows[0]["reason"].startswith("simulator failure")
    for r in rows[1:]:
        assert r["failed"] and r["reason"].startswith("simulator failure:"), r["reason"]
        assert r["n_sim_fail"] >= 1 and np.isfinite(r["t_sim_fail"])
        for col in ("y_absmax", "max_sigma_after_tF", "energy_u2", "p_min"):
            assert math.isnan(r[col]), col
    text = campaign.summary_markdown(rows, CFG)
    assert "| simulator failure | 2 |" in text and "| beyond stroke | 0 |" in text
    assert "#1:" in text and "#2:" in text
    assert "Failed runs" in text and f"| 1 | {rows[1]['reference']} |" in text  # each failed run's draws listed


def test_summary_lists_every_failure_category(serial) -> None:
    _, rows = serial
    assert all(r["n_sim_fail"] == 0 for r in rows)
    table = _relabelled(rows, [("simulator failure: RK4 step unstable at t = 1.000 s (3 samples, 0 non-finite)", 0,
                                0.1, 1e-4),
                               ("non-finite controller output: u was NaN or +/-Inf", 0, 0.1, 1e-4),
                               ("max error after t_F: 1.20 mm > 1 mm", 0, 0.1, 1e-4),
                               ("non-finite controller output: u was NaN or +/-Inf", 0, 0.1, 1e-4),
                               ("", 0, 0.1, 1e-4), ("", 0, 0.1, 1e-4)])
    text = campaign.summary_markdown(table, CFG).splitlines()
    # Counted by hand from the reasons above; every category is listed, "beyond stroke" with 0.
    want = ["| failure | runs |", "|---|---|", "| simulator failure | 1 |", "| beyond stroke | 0 |",
            "| non-finite controller output | 2 |", "| max error after t_F | 1 |"]
    i = text.index(want[0])
    assert text[i:i + len(want)] == want


# --- Seal friction draws ------------------------------------------------------------------------------

def test_friction_draws_leave_the_earlier_draws_unchanged() -> None:
    """The friction is drawn after noise_seed: run 3 of seed 2024 has the draws it had before the friction
    existed (values recorded from that code), with or without the friction applied."""
    params = campaign.load_params()
    for friction in campaign.FRICTION_KINDS:
        s = campaign.draw(dataclasses.replace(CFG, friction=friction), 3, params)
        assert s.spread["M"] == 3.8515847928102276 and s.spread["V0"] == 0.00037118772323697794
        assert (s.t_F, s.reference, s.delay, s.noise_seed) == (1.0, "constant", 0, 2940010558420319258)
        assert s.p_offset == 1233.5487170571173
    none = campaign.draw(dataclasses.replace(CFG, friction="none"), 3, params)
    assert {k: none.spread[k] for k in campaign.fs.FRICTION_SPREAD_NAMES} == {
        k: getattr(params.plant, k) for k in campaign.fs.FRICTION_SPREAD_NAMES}
    assert none.spread["sigma0"] == none.spread["sigma1"] == 0.0
    with pytest.raises(ValueError, match="friction"):
        campaign.CampaignConfig(friction="lugre")


def test_friction_draw_ranges() -> None:
    """F_c uniform in [0, 80] N; half the runs Coulomb only (F_s = F_c), half with F_s in [F_c, 1.5 F_c + 10];
    v_s, v_w over their ranges (v_w >= 1 mm/s); a quarter LuGre (mixed, the default) with F_c >= 5 N, sigma0
    in [1e5, 1e6] N/m and sigma1 = 2 zeta sqrt(sigma0 M); "static" draws the same static map, no LuGre."""
    params = campaign.load_params()
    assert CFG.friction == "mixed"
    specs = [campaign.draw(CFG, i, params) for i in range(2000)]
    F_c, F_s, v_s, v_w, s0, s1, M = (np.array([s.spread[k] for s in specs])
                                     for k in ("F_c", "F_s", "v_s", "v_w", "sigma0", "sigma1", "M"))
    assert F_c.min() >= 0.0 and F_c.max() <= 80.0 and F_c.min() < 1.0 and F_c.max() > 79.0
    stribeck = F_s > F_c
    assert 0.45 < stribeck.mean() < 0.55 and np.all(F_s >= F_c) and np.all(F_s <= 1.5 * F_c + 10.0)
    assert (F_s - F_c)[stribeck].max() > 45.0
    assert v_w.min() >= 1e-3 and v_w.max() <= 5e-3 and v_s.min() >= 2e-3 and v_s.max() <= 2e-2
    lugre = s0 > 0
    assert 0.22 < lugre.mean() < 0.28 and np.all(s1[~lugre] == 0.0)
    assert F_c[lugre].min() >= campaign.LUGRE_F_C_MIN and s0[lugre].min() >= 1e5 and s0[lugre].max() <= 1e6
    zeta = s1[lugre] / (2.0 * np.sqrt(s0[lugre] * M[lugre]))
    assert zeta.min() >= 0.2 - 1e-12 and zeta.max() <= 0.8 + 1e-12
    static = [campaign.draw(dataclasses.replace(CFG, friction="static"), i, params) for i in range(200)]
    for a, b in zip(static, specs[:200], strict=True):
        assert a.spread["sigma0"] == 0.0
        if b.spread["sigma0"] == 0.0:
            assert a.spread == b.spread


def test_supply_and_controller_retune_draws() -> None:
    """With friction the truth's supply is uniform in [5, 7] bar and each run's controller gets that supply and
    the truth's friction with a relative error within +-5 % per parameter (F_s = F_c kept without a Stribeck
    peak); without friction, the fit's supply and no retune. The earlier draws are unchanged (previous test)."""
    params = campaign.load_params()
    specs = [campaign.draw(CFG, i, params) for i in range(500)]
    p_s = np.array([s.spread["p_s"] for s in specs])
    assert p_s.min() >= 5e5 and p_s.max() <= 7e5 and p_s.min() < 5.1e5 and p_s.max() > 6.9e5
    for s in specs:
        c = s.controller
        assert c["p_s"] == s.spread["p_s"]
        for k in ("b_v", "F_c", "F_s", "v_s", "v_w"):
            assert abs(c[k] - s.spread[k]) <= 0.05 * abs(s.spread[k]) + 1e-15, (s.index, k)
        if s.spread["F_s"] == s.spread["F_c"]:
            assert c["F_s"] == c["F_c"]
    errors = np.array([s.controller["F_c"] / s.spread["F_c"] - 1.0 for s in specs if s.spread["F_c"] > 1.0])
    assert errors.min() < -0.045 and errors.max() > 0.045  # the whole +-5 % band is drawn
    none = campaign.draw(dataclasses.replace(CFG, friction="none"), 3, params)
    assert none.controller == {} and none.spread["p_s"] == params.valve.p_s


def test_campaign_with_friction_draws_runs_without_simulator_failures(tmp_path) -> None:
    """20 runs of friction truths (the default mix: static map and LuGre): no simulator failure, finite
    figures, the friction in every row and in the summary's failure listing and tables."""
    n = 20
    cfg = campaign.CampaignConfig(seed=11, duration=DURATION)
    rows = campaign.execute(cfg, n, tmp_path, workers=0, progress=False, batch=10)
    assert len(rows) == n
    params = campaign.load_params()
    for r in rows:
        assert r["n_sim_fail"] == 0 and not r["reason"].startswith("simulator failure"), r["reason"]
        for col in campaign.METRIC_COLUMNS:
            assert np.isfinite(r[col]), (r["index"], col)
        spread = campaign.draw(cfg, r["index"], params).spread
        assert all(r[f"spread_{k}"] == spread[k]
                   for k in campaign.fs.FRICTION_SPREAD_NAMES + campaign.fs.LUGRE_SPREAD_NAMES)
    assert max(r["spread_F_c"] for r in rows) > 40.0
    assert any(r["spread_sigma0"] > 0 for r in rows) and any(r["spread_sigma0"] == 0 for r in rows)
    text = campaign.summary_markdown(rows, cfg)
    assert "Truth seal friction (static map" in text and "Failure rate by the truth's Coulomb friction F_c" in text
    assert "the dynamic LuGre model instead" in text and "| LuGre |" in text
    assert "| [60, 80] |" in text
    if any(r["failed"] for r in rows):
        assert "| F_c [N] | F_s [N] | v_s [mm/s] | v_w [mm/s] |" in text


def test_campaign_stored_before_friction_resumes_as_none(serial, tmp_path) -> None:
    """A campaign.json without the friction key is a friction = "none" campaign: it resumes with
    --friction none (its rows get the [plant] friction columns), and refuses the static draws."""
    import json

    out, rows = serial
    old = tmp_path / "old"
    old.mkdir()
    cfg_none = dataclasses.replace(CFG, friction="none")
    cfg_dict = dataclasses.asdict(cfg_none)
    del cfg_dict["friction"]
    (old / "campaign.json").write_text(json.dumps({"config": cfg_dict}))
    new = {f"spread_{n}" for n in campaign.fs.FRICTION_SPREAD_NAMES + campaign.fs.LUGRE_SPREAD_NAMES}
    legacy = [{k: v for k, v in r.items() if k not in new} for r in rows[:2]]
    campaign.write_table(legacy, old / "runs.parquet")
    with pytest.raises(ValueError, match="another --out"):
        campaign.prepare(CFG, old)
    table = campaign.execute(cfg_none, 2, old, workers=0, progress=False)
    params = campaign.load_params()
    assert [r["index"] for r in table] == [0, 1]
    for r in table:
        assert r["spread_F_c"] == params.plant.F_c and r["spread_v_w"] == params.plant.v_w
        assert r["spread_sigma0"] == 0.0
