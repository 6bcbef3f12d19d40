"""FMI 2.0 Co-Simulation FMU (codegen.fmu): fmpy accepts it, and in closed loop it is the SIL controller."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codegen import fmu as fmu_mod
from design import control_law, tunable
from design import params as params_mod

fmpy = pytest.importorskip("fmpy", reason="fmpy not installed (pip install fmpy)")
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

INPUTS = control_law.MEAS_NAMES + control_law.REF_NAMES
DIAG_FIELDS = tuple(n for n in control_law.DIAG_NAMES if n != "status")


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fmu_mod.build_fmu(out=tmp_path_factory.mktemp("fmu") / "pt3sm.fmu")


@pytest.fixture(scope="module")
def unzipped(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[object, str]:
    md = fmpy.read_model_description(str(fmu_path))
    return md, fmpy.extract(str(fmu_path), unzipdir=str(tmp_path_factory.mktemp("unzip")))


class FMUController:
    """The FMU driven one doStep per sample: the controller interface harness.simulate expects."""

    def __init__(self, md: object, unzipdir: str, tunables: dict[str, float] | None = None) -> None:
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.tunables = dict(tunables or {})
        self.ts = float(md.defaultExperiment.stepSize)
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName="pt3sm")
        self.slave.instantiate()
        self.t = 0.0

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> None:
        # The FMU runs pt3sm_init on the first doStep with these same inputs.
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.setReal([self.vr["t_F"]], [float(t_F)])
        if self.tunables:
            self.slave.setReal([self.vr[n] for n in self.tunables], list(self.tunables.values()))
        self.slave.exitInitializationMode()

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        values = [float(x) for x in (*meas, *ref)]
        self.slave.setReal([self.vr[n] for n in INPUTS], values)
        self.slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.ts)
        self.t += self.ts
        out = self.slave.getReal([self.vr["u"], *(self.vr[n] for n in DIAG_FIELDS)])
        status = self.slave.getInteger([self.vr["status"]])[0]
        return float(out[0]), np.array([*out[1:], float(status)])

    def close(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def test_fmpy_validate_accepts(fmu_path: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []
    # The CLI the brief names (`fmpy validate`), through this interpreter so the venv's fmpy is used.
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu_path)], capture_output=True,
                          text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr


def test_model_description(unzipped: tuple[object, str]) -> None:
    md, _ = unzipped
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    assert float(md.defaultExperiment.stepSize) == 0.001
    by = {v.name: v for v in md.modelVariables}
    units = {"p_N": "Pa", "p_P": "Pa", "v": "m/s", "y": "m", "a": "m/s2", "y_ref": "m", "dy_ref": "m/s",
             "ddy_ref": "m/s2", "dddy_ref": "m/s3", "u": "V", "t_F": "s", "Phi": "(m/s3)/V"}
    for name, unit in units.items():
        assert by[name].unit == unit, name
    assert all(by[n].causality == "input" for n in INPUTS)
    assert all(by[n].causality == "output" for n in ("u", "status", *DIAG_FIELDS))
    assert by["t_F"].causality == "parameter" and float(by["t_F"].start) == 2.0
    # Every real of pt3sm_params is a tunable parameter whose start is the default, matrices entry by entry.
    params = params_mod.load()
    vals = tunable.values(params, "proposed")
    names = []
    for t in tunable.table(params, "proposed"):
        for i in range(t.size):
            n = t.name if t.size == 1 else f"{t.name}[{i + 1}]"
            names.append(n)
            v = by[n]
            assert v.causality == "parameter" and v.variability == "tunable", n
            assert float(v.start) == float(vals[t.name][i]), n
    # 75 law, design, estimator, guard and recovery values (the guard has no v and a limits: the estimator gives
    # v and a), the 5 friction parameters of design.plant, the 2 pressure-sensor offsets and the supply pressure.
    assert len(names) == len([v for v in md.modelVariables if v.variability == "tunable"]) == 75 + 5 + 2 + 1
    assert by["k2"].unit == "m/s4" and by["rec_k_p"].unit == "1/s" and by["L_eso[5]"].unit == "1/s4"
    assert by["F_c"].unit == "N" and by["b_v"].unit == "N/(m/s)" and by["v_w"].unit == "m/s"
    assert "E_delta[9]" in by and "E_delta[10]" not in by


def test_tunable_defaults_match_the_library(unzipped: tuple[object, str]) -> None:
    """getReal of every tunable right after instantiation is the C library's P_params_default, to the bit."""
    md, unzipdir = unzipped
    c = FMUController(md, unzipdir)
    try:
        tun = [v for v in md.modelVariables if v.variability == "tunable"]
        got = c.slave.getReal([v.valueReference for v in tun])
        assert got == [float(v.start) for v in tun]
        c.init(2.0, np.zeros(5), np.zeros(4))  # terminate needs initialization mode at least
    finally:
        c.close()


def test_fmu_rejects_misuse(unzipped: tuple[object, str]) -> None:
    md, unzipdir = unzipped
    c = FMUController(md, unzipdir)
    c.init(2.0, np.zeros(5), np.zeros(4))
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        c.slave.setReal([c.vr["t_F"]], [1.0])  # a fixed parameter after initialisation
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        c.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.002)  # not one sample
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        c.slave.getReal([999])
    c.close()
    bad = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzipdir,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    with pytest.raises(Exception, match="Failed to instantiate"):
        bad.instantiate()  # GUID mismatch: fmi2Instantiate returns NULL


def test_fmu_closed_loop_matches_sil(unzipped: tuple[object, str]) -> None:
    """Paper experiment for 2.5 s (through t_F = 2 s): the FMU and harness.sil.CController are the same C code.

    Both are built from generated/pt3sm.c with the same compiler and flags, so the runs
    agree to rounding (observed: bit-identical); the tolerance is 1e-12 relative.
    """
    from harness import sil, simulate

    params = params_mod.load()
    md, unzipdir = unzipped
    kw = dict(t_F=2.0, duration=2.5, reference=simulate.SINE, force=simulate.PAPER_FORCE)
    c = FMUController(md, unzipdir)
    try:
        r_fmu = simulate.simulate(params, c, label="fmu", **kw)
    finally:
        c.close()
    r_sil = simulate.simulate(params, sil.CController("proposed"), label="sil", **kw)
    scale_u = np.max(np.abs(r_sil.u))
    assert scale_u > 0.1  # the loop really drives the valve
    np.testing.assert_allclose(r_fmu.u, r_sil.u, rtol=0, atol=1e-12 * scale_u)
    np.testing.assert_allclose(r_fmu.x[:, 3], r_sil.x[:, 3], rtol=0, atol=1e-12 * 0.04)
    np.testing.assert_array_equal(r_fmu.d("status"), r_sil.d("status"))
    for name in DIAG_FIELDS:
        ref = r_sil.d(name)
        np.testing.assert_allclose(r_fmu.d(name), ref, rtol=1e-12, atol=1e-12 * max(np.max(np.abs(ref)), 1e-300),
                                   err_msg=name)


def _run(md: object, unzipdir: str, n: int, tunables: dict[str, float] | None = None,
         retune_at: int | None = None, retune: dict[str, float] | None = None) -> np.ndarray:
    """n doSteps on a fixed off-target sample; u per step. ``retune`` is set between steps ``retune_at - 1`` and it."""
    c = FMUController(md, unzipdir, tunables)
    meas = np.array([4.0e5, 3.0e5, 0.0, 0.001, 0.0])
    ref = np.array([0.01, 0.0, 0.0, 0.0])
    us = []
    try:
        c.init(2.0, meas, ref)
        for k in range(n):
            if retune and k == retune_at:
                c.slave.setReal([c.vr[name] for name in retune], list(retune.values()))
            us.append(c.step(meas, ref)[0])
    finally:
        c.close()
    return np.array(us)


def test_tunable_parameter_changes_the_output(unzipped: tuple[object, str]) -> None:
    """A larger k1 set through FMPy (in initialization, or between two steps) changes u; same as a retuned SIL."""
    from harness import sil

    md, unzipdir = unzipped
    base = _run(md, unzipdir, 60)
    k1 = _run(md, unzipdir, 60, {"k1": 900.0})
    assert np.max(np.abs(k1 - base)) > 1e-3
    # Retuned between steps 29 and 30: the same u up to there, then another one.
    mid = _run(md, unzipdir, 60, retune_at=30, retune={"k1": 900.0, "phi_floor": 400.0})
    np.testing.assert_array_equal(mid[:30], base[:30])
    assert np.max(np.abs(mid[30:] - base[30:])) > 1e-3
    # The FMU's retuned step is the library's retuned step (codegen.capi retune -> P_set_params).
    ctrl = sil.CController("proposed")
    ctrl.par.k1 = 900.0  # init takes ctrl.par
    meas = np.array([4.0e5, 3.0e5, 0.0, 0.001, 0.0])
    ref = np.array([0.01, 0.0, 0.0, 0.0])
    ctrl.init(2.0, meas, ref)
    u_sil = [ctrl.step(meas, ref)[0] for _ in range(60)]
    np.testing.assert_array_equal(k1, u_sil)


def test_tunable_parameter_out_of_range_is_rejected(unzipped: tuple[object, str],
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """NaN, Inf or out-of-range values: fmi2Error, a log message, and the parameters in use unchanged."""
    md, unzipdir = unzipped
    c = FMUController(md, unzipdir)
    vr = c.vr
    try:
        c.init(2.0, np.zeros(5), np.zeros(4))
        for name, bad in (("k1", -1.0), ("phi_floor", float("nan")), ("z_extrapolation", 3.0),
                          ("E_delta[5]", float("inf")), ("guard_p_lo", 0.0)):
            with pytest.raises(Exception, match=r"status 3 \(error\)"):
                c.slave.setReal([vr[name]], [bad])
        # A rejected set changes nothing, not even its valid members.
        with pytest.raises(Exception, match=r"status 3 \(error\)"):
            c.slave.setReal([vr["k2"], vr["k1"]], [2000.0, -5.0])
        cp = params_mod.load().controller  # the parameter file's values, what the FMU starts from
        assert c.slave.getReal([vr["k1"], vr["k2"]]) == [cp.k1, cp.k2]
        # After the first step (P_set_params on a ready state): still rejected, still stepping.
        c.step(np.array([4.0e5, 3.0e5, 0.0, 0.0, 0.0]), np.zeros(4))
        with pytest.raises(Exception, match=r"status 3 \(error\)"):
            c.slave.setReal([vr["rec_k_v"]], [-1.0])
        c.slave.setReal([vr["k1"]], [450.0])
        assert c.slave.getReal([vr["k1"]]) == [450.0]
        u, _ = c.step(np.array([4.0e5, 3.0e5, 0.0, 0.0, 0.0]), np.zeros(4))
        assert np.isfinite(u)
    finally:
        c.close()
    # FMPy's default logger prints the FMU's messages.
    assert "parameter rejected by pt3sm_set_params" in capsys.readouterr().out
