"""FMI 2.0 Co-Simulation FMU (codegen.fmu): fmpy accepts it, and in closed loop it is the SIL controller."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codegen import fmu as fmu_mod
from design import control_law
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

    def __init__(self, md: object, unzipdir: str) -> None:
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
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
