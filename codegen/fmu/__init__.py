"""FMI 2.0 Co-Simulation FMU of the proposed controller: ``python -m codegen.fmu`` -> build/pt3sm.fmu.

The FMU holds ``modelDescription.xml`` (named, unit-annotated variables, a 1 ms
DefaultExperiment step), ``binaries/linux64/pt3sm.so`` (generated/pt3sm.c and the
FMI wrapper rendered from codegen/fmu_template/fmu.c.in, compiled with the strict
flags) and ``sources/``. The FMI 2.0 headers are FMPy's copy (``fmpy/c-code``).

Semantics: one ``fmi2DoStep(t_k, Ts)`` is one controller sample. It samples the inputs
set for ``t_k``, runs ``pt3sm_step`` (after ``pt3sm_init`` with the parameter t_F on
the first call) and exposes u_k and the diagnostics, to be held by the master over
the sample.

Tunable parameters: every real of ``pt3sm_params`` (design.tunable) is an FMI parameter
(causality "parameter", variability "tunable", start = ``pt3sm_params_default``); a
matrix or vector field is one variable per entry, ``E_delta[1]`` ... ``E_delta[9]`` in
the struct's (column-major) order. The FMU keeps two copies of the struct and switches
the state to the one it just wrote with ``pt3sm_set_params`` (``pt3sm_params_check``
before init), so a set the C library rejects returns fmi2Error with a log message and
leaves the parameters in use unchanged. Tunables may be set in every mode but the
terminated and error ones; between two doSteps they take effect at the next one.

A master that reads u right after ``doStep(t_k)`` and applies it over [t_k, t_k + Ts]
reproduces harness.simulate exactly; a Jacobi master that applies it over the next
interval adds one sample of computation delay.

Modules: :mod:`~codegen.fmu.units` (SI decomposition of the unit strings),
:mod:`~codegen.fmu.variables` (value references and the variable table),
:mod:`~codegen.fmu.model_description` (modelDescription.xml), :mod:`~codegen.fmu.wrapper`
(the FMI wrapper C source), :mod:`~codegen.fmu.build` (GUID, compile and zip) and
:mod:`~codegen.fmu.cli`.
"""

from codegen.fmu.build import FLAGS, FMU_PATH, build_fmu, fmi_headers, make_guid
from codegen.fmu.cli import main
from codegen.fmu.model_description import model_description
from codegen.fmu.units import base_exponents, fmi_unit
from codegen.fmu.variables import (
    DIAG_FIELDS,
    DIAG_UNITS,
    KIND,
    N_INT,
    N_REAL,
    PREFIX,
    TITLE,
    VR_MEAS,
    VR_PAR,
    VR_REF,
    VR_STATUS,
    VR_T_F,
    VR_U,
    Tunable,
    Variable,
    tunable_variable,
    tunables,
    variables,
)
from codegen.fmu.wrapper import TEMPLATE, render_c

__all__ = [
    # units
    "fmi_unit", "base_exponents",
    # variables: value references and the variable table
    "KIND", "PREFIX", "TITLE", "VR_MEAS", "VR_REF", "VR_U", "DIAG_FIELDS", "DIAG_UNITS", "VR_T_F", "N_REAL",
    "VR_STATUS", "N_INT", "VR_PAR", "Tunable", "tunables", "Variable", "tunable_variable", "variables",
    # model_description, wrapper, build, cli
    "model_description", "TEMPLATE", "render_c", "FMU_PATH", "FLAGS", "fmi_headers", "make_guid", "build_fmu",
    "main",
]
