"""harness.realism: the suite's scenarios are well formed, a failed run scores inf, and commissioning's
retune is what makes the seal-friction scenario accurate (one compiled run each way)."""

from __future__ import annotations

import math

import pytest

from design import params as params_mod
from design import tunable
from harness import fastsim as fs
from harness import realism


@pytest.fixture(scope="module")
def params() -> params_mod.Params:
    return params_mod.load()


def test_scenarios_are_well_formed(params: params_mod.Params) -> None:
    """Unique names, positive bounds, known spread keys, and controller values the C library admits."""
    names = [s.name for s in realism.SUITE]
    assert len(set(names)) == len(names)
    entries = tunable.table(params, "proposed")
    for s in realism.SUITE:
        assert s.bound > 0 and s.reference in ("sine", "constant") and s.valve in realism.VALVES
        assert set(s.truth) <= set(fs.SPREAD_NAMES), s.name
        assert 0 <= s.delay <= realism.DELAY_MAX
        tunable.replaced(entries, tunable.vector(params, "proposed"), s.controller,
                         tunable.orders(params, "proposed"))  # raises when out of range
    with pytest.raises(ValueError, match=r"scenario = 'nope': allowed are \['matched, sine'"):
        realism.scenario_named("nope")


def test_identified_friction_is_off_by_the_error() -> None:
    got = realism._identified({"F_c": 50.0, "F_s": 70.0, "v_s": 0.01, "v_w": 2e-3}, 0.05)
    assert got == pytest.approx({"F_c": 52.5, "F_s": 73.5, "v_s": 0.0105, "v_w": 2.1e-3}, rel=1e-12)
    assert realism._identified({"F_c": 50.0, "F_s": 50.0, "v_s": 0.01, "v_w": 2e-3}, -0.05)["F_s"] == 47.5


def test_a_failed_run_scores_inf() -> None:
    base = {"sim_failure": 0.0, "sim_fail_bits": 0.0, "y_absmax": 0.01, "max_sigma_after_tF_0.1": 3e-6,
            "total_variation_u": 50.0, "time_saturated": 0.0}
    assert realism.figure(base, 0.06) == realism.Figure(3e-6, 50.0, 0.0, "")
    assert realism.figure({**base, "y_absmax": 0.07}, 0.06).error == math.inf
    assert realism.figure({**base, "y_absmax": math.nan}, 0.06).failure == "beyond the stroke"
    assert realism.figure({**base, "sim_failure": 1.0, "sim_fail_bits": 1.0}, 0.06).error == math.inf


def test_commissioning_retune_makes_the_seal_scenario_accurate(params: params_mod.Params) -> None:
    """Scenario 'seals known, sine, t_F 1' with its identified friction against the same run with the
    file's frictionless model: more than 10 x smaller error (both measured here, the compiled loop)."""
    s = realism.scenario_named("seals known, sine, t_F 1")
    aware = realism.Suite.load(params, "proposed", (s,)).run()[0]
    unaware_s = realism.Scenario(s.name, s.doc, s.bound, s.reference, s.t_F, s.valve, s.truth)
    unaware = realism.Suite.load(params, "proposed", (unaware_s,)).run()[0]
    assert aware.failure == "" and aware.error < unaware.error / 10.0, (aware, unaware)
