"""Monte-Carlo campaign: Dask results equal serial ones; resume skips rows; extension is deterministic."""

from __future__ import annotations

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
