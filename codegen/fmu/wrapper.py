"""The FMI wrapper C source ``<prefix>_fmu.c``: codegen/fmu_template/fmu.c.in rendered for the variables."""

from __future__ import annotations

from pathlib import Path
from string import Template

from codegen.fmu import variables as fv
from design import control_law
from design.params import Params

TEMPLATE = Path(__file__).parent.parent / "fmu_template" / "fmu.c.in"


def render_c(params: Params, guid: str) -> str:
    """The FMI wrapper C source (codegen/fmu_template/fmu.c.in rendered).

    Parameters
    ----------
    params : Params
        Loaded parameters: the inputs' start values, the default t_F [s] and the sample time Ts [s].
    guid : str
        The FMU's GUID (:func:`~codegen.fmu.build.make_guid`), which fmi2Instantiate checks.

    Returns
    -------
    str
        C source of ``<prefix>_fmu.c``.
    """
    vs = fv.variables(params)
    kind = ["0"] * fv.N_REAL
    for v in vs:
        if v.type == "Real" and v.vr < fv.N_REAL:
            kind[v.vr] = {"input": "1", "parameter": "2"}.get(v.causality, "3")
    starts = [f"    f->r[{v.vr}] = {v.start};" for v in vs if v.type == "Real" and v.causality == "input"]
    pack = [f"    m.{n} = f->r[{fv.VR_MEAS + i}];" for i, n in enumerate(control_law.MEAS_NAMES)]
    pack += [f"    r.{n} = f->r[{fv.VR_REF + i}];" for i, n in enumerate(control_law.REF_NAMES)]
    unpack = [f"    f->r[{fv.VR_U}] = out.u;"]
    unpack += [f"    f->r[{fv.VR_U + 1 + i}] = out.{n};" for i, n in enumerate(fv.DIAG_FIELDS)]
    tun = fv.tunables(params)
    offsets = ",\n".join(f"    offsetof({fv.PREFIX}_params, {t.member})" for t in tun)
    return Template(TEMPLATE.read_text()).substitute(
        VR_PAR=fv.VR_PAR, N_PAR=len(tun), PAR_OFFSETS=offsets, P=fv.PREFIX, PU=fv.PREFIX.upper(), TITLE=fv.TITLE,
        GUID=guid, TS_C=repr(params.controller.Ts), N_REAL=fv.N_REAL, N_INT=fv.N_INT,
        VR_T_F=fv.VR_T_F, VR_STATUS=fv.VR_STATUS, VR_INIT_STATUS=fv.VR_STATUS + 1, REAL_KIND=", ".join(kind),
        START_VALUES="\n".join(starts), T_F_START=repr(params.controller.t_F), PACK="\n".join(pack),
        UNPACK="\n".join(unpack))
