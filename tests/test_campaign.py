"""Monte-Carlo campaign: Dask results equal serial ones; resume skips rows; extension is deterministic."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from harness import campaign

N = 6
DURATION = 3.5  # s: past the largest t_F (3 s), so every run has after-t_F metrics
CFG = campaign.CampaignConfig(seed=2024, duration=DURATION)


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
    params = campaign._params()
    a = campaign.draw(CFG, 3, params)
    assert a == campaign.draw(CFG, 3, params)
    assert a != campaign.draw(CFG, 4, params)
    assert a != campaign.draw(campaign.CampaignConfig(seed=2025, duration=DURATION), 3, params)
    lo, hi = campaign.SPREAD_RANGES["phi_scale"]
    assert lo <= a.spread["phi_scale"] <= hi and a.t_F in campaign.T_F_CHOICES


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

    monkeypatch.setattr(campaign, "run_batch", spy)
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
         "y_absmax": 0.04, "energy_u2": 1.0, "total_variation_u": 100.0, "max_sigma_after_tF": 1e-3}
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

    monkeypatch.setattr(campaign, "draw", broken)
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


def test_summary_lists_every_failure_category(serial) -> None:
    _, rows = serial
    text = campaign.summary_markdown(rows, CFG)
    counts = campaign.failure_counts(rows)
    assert list(counts) == list(campaign.FAILURES)
    for k in campaign.FAILURES:
        assert f"| {k} | {counts[k]} |" in text  # listed even when 0
    assert all(r["n_sim_fail"] == 0 for r in rows)
