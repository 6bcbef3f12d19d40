"""Closed-loop runs of both controllers on the simulated bench."""

from __future__ import annotations

import numpy as np
import pytest

from design import control_law, params
from harness.simulate import CONSTANT, NO_FORCE, PAPER_FORCE, SINE, Sensors, SymbolicController, metrics, simulate

P = params.load()
TS = P.controller.Ts
# The ideal-sensor acceptance targets (harness.experiments.targets: 10 um each), on the matched plant with ideal
# sensors; docs/acceptance.md measures 3.2 um (F_ext = 0, sigma(t_F)) and 1.1 um (after t_F + 0.1 s) as worst cases.
SIGMA_TF_BOUND = 10e-6  # m: |sigma(t_F)| with F_ext = 0
SIGMA_AFTER_BOUND = 10e-6  # m: max |sigma| after t_F + 0.1 s with the paper's F_ext
ISO_AFTER_BOUND = 20e-6  # m: the same on the ISO 6358 truth valve (harness.realism's "ISO valve, sine" bound)


class ConstantVoltage:
    """A 'controller' that applies a fixed voltage: drives the plant to its limits."""

    def __init__(self, u: float) -> None:
        self.u = u

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> None:
        pass

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        return self.u, np.zeros(len(control_law.DIAG_NAMES))


@pytest.mark.parametrize("t_F", [1.0, 2.0, 3.0])
def test_sigma_at_tF_unperturbed(t_F: float) -> None:
    r = simulate(P, SymbolicController("proposed", params=P), t_F=t_F, duration=t_F + 0.01, reference=SINE,
                 force=NO_FORCE)
    assert metrics(r, TS)["sigma_tF"] < SIGMA_TF_BOUND


@pytest.mark.slow
@pytest.mark.parametrize("reference", [SINE, CONSTANT], ids=["sine", "constant"])
def test_tracking_with_paper_force(reference: object) -> None:
    # 8 s covers the peak of |Lambda'| (t = 2 pi) of F_ext = 500 sin(0.5 t) after t_F = 2 s.
    r = simulate(P, SymbolicController("proposed", params=P), t_F=2.0, duration=8.0, reference=reference,  # type: ignore[arg-type]
                 force=PAPER_FORCE)
    m = metrics(r, TS)
    assert m["max_sigma_after_tF_0.1"] < SIGMA_AFTER_BOUND
    assert m["time_saturated"] == 0.0


def test_reference_controller_runs_and_chatters_more() -> None:
    # The paper's claim (section IV): [18] chatters far more than the proposed law.
    kw = dict(t_F=2.0, duration=1.0, reference=SINE, force=NO_FORCE)
    prop = metrics(simulate(P, SymbolicController("proposed", params=P), **kw), TS)  # type: ignore[arg-type]
    ism = metrics(simulate(P, SymbolicController("ism", params=P), **kw), TS)  # type: ignore[arg-type]
    assert np.isfinite(ism["total_variation_u"])
    assert ism["total_variation_u"] > 100 * prop["total_variation_u"]
    assert ism["energy_u2"] > prop["energy_u2"]


@pytest.mark.parametrize("valve", ["poly", "iso"])
@pytest.mark.parametrize("u", [-10.0, 10.0])
def test_pressures_stay_physical(valve: str, u: float) -> None:
    # Full voltage for 1 s drives the carriage into an end stop and one chamber to exhaust.
    r = simulate(P, ConstantVoltage(u), t_F=1.0, duration=1.0, reference=SINE, force=PAPER_FORCE, valve=valve)
    # Gas flows from high to low pressure (valve-model.md, ISO 6358): no chamber can fall below
    # exhaust or rise above supply. 1e-6 relative allows for the integrator (RTOL 1e-10).
    p_a, p_s = P.valve.p_a, P.valve.p_s
    assert r.x[:, :2].min() >= p_a * (1 - 1e-6), r.x[:, :2].min()
    assert r.x[:, :2].max() <= p_s * (1 + 1e-6), r.x[:, :2].max()
    # Held saturation actually reaches both ends (else the bound above would prove nothing).
    assert r.x[:, :2].min() < 1.05 * p_a and r.x[:, :2].max() > 0.98 * p_s
    assert np.all(np.isfinite(r.x))
    assert np.abs(r.x[:, 3]).max() < P.plant.V0 / P.plant.S  # end stops keep both volumes positive


def test_mismatched_plant_tracks() -> None:
    # ISO 6358 truth vs 5th-order polynomial model: up to 12 % flow mismatch (valve-model.md).
    r = simulate(P, SymbolicController("proposed", params=P), t_F=2.0, duration=3.0, reference=SINE, force=PAPER_FORCE,
                 valve="iso")
    assert metrics(r, TS)["max_sigma_after_tF_0.1"] < ISO_AFTER_BOUND


def test_bench_sensors_track() -> None:
    # The shipped default on the bench's own sensors: y with 0.5 um noise quantised to 1 um,
    # pressures with 500 Pa noise, no velocity or acceleration sensor (NaN fields): the step's ESO
    # estimates v and a from y and the pressures.
    assert P.estimator.kind == "eso"
    s = Sensors.bench(P, seed=0)
    assert s.kind == "bench" and s.y_noise > 0 and s.p_noise > 0
    t_F = 1.0
    r = simulate(P, SymbolicController("proposed", params=P), t_F=t_F, duration=1.5, reference=SINE, force=PAPER_FORCE,
                 sensors=s)
    assert np.all(np.isnan(r.meas[:, 2])) and np.all(np.isnan(r.meas[:, 4]))  # really no v, a sensor
    assert np.all(np.isfinite(r.u)) and np.abs(r.u).max() <= P.domain.u_max
    assert not np.any(r.d("status").astype(int) & control_law.FAULT_MASK)  # unread NaN fields are no fault
    # The bench-sensor acceptance target (harness/experiments.py, targets()): matched plant, max abs(sigma)
    # after t_F + 0.1 s <= 0.1 mm. About 3 um was measured on a 4 s run; on this 1.5 s run, 2.7 / 3.0 /
    # 3.2 um for seeds 0 / 1 / 2 (abs(sigma(t_F)) about 2 um): 0.1 mm leaves a wide margin.
    assert metrics(r, TS)["max_sigma_after_tF_0.1"] < 0.1e-3


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="duration"):
        simulate(P, SymbolicController(params=P), t_F=1.0, duration=-1.0)
    with pytest.raises(ValueError, match="t_F"):
        simulate(P, SymbolicController(params=P), t_F=0.0, duration=1.0)
    with pytest.raises(ValueError, match="y_noise"):
        Sensors(kind="bench", y_noise=-1.0)
    with pytest.raises(ValueError, match="kind"):
        Sensors(kind="levant")
    # One SymbolicController(kind, *, params): the former (params, kind) order fails loudly.
    with pytest.raises(TypeError, match="kind first"):
        SymbolicController(P)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        SymbolicController(P, "proposed")  # type: ignore[misc]
    # The bench has no v or a sensor: a configuration that reads them (estimator "measured") cannot run on it.
    accel = params.load(profile="accelerometer")
    assert accel.estimator.kind == "measured"
    with pytest.raises(ValueError, match="measured"):
        simulate(accel, ConstantVoltage(0.0), t_F=1.0, duration=0.1, sensors=Sensors.bench(accel))
