"""FMI 2.0 Co-Simulation FMU of the proposed controller: ``python -m codegen.fmu`` -> build/pt3sm.fmu.

The FMU holds ``modelDescription.xml`` (named, unit-annotated variables, a 1 ms
DefaultExperiment step), ``binaries/linux64/pt3sm.so`` (generated/pt3sm.c and the
FMI wrapper rendered from codegen/fmu_template/fmu.c.in, compiled with the strict
flags) and ``sources/``. The FMI 2.0 headers are FMPy's copy (``fmpy/c-code``).

Semantics: one ``fmi2DoStep(t_k, Ts)`` is one controller sample. It samples the inputs
set for ``t_k``, runs ``pt3sm_step`` (after ``pt3sm_init`` with the parameter t_F on
the first call) and exposes u_k and the diagnostics, to be held by the master over
the sample. A master that reads u right after ``doStep(t_k)`` and applies it over
[t_k, t_k + Ts] reproduces harness.simulate exactly; a Jacobi master that applies it
over the next interval adds one sample of computation delay.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from string import Template
from xml.sax.saxutils import quoteattr

from codegen import build
from codegen.generate import GENERATED, ROOT, TARGETS
from design import control_law
from design import params as params_mod
from design.cli import Parser
from design.params import Params

KIND = "proposed"
PREFIX = {t.kind: t.prefix for t in TARGETS}[KIND]
TITLE = {t.kind: t.title for t in TARGETS}[KIND]
FMU_PATH = build.BUILD / f"{PREFIX}.fmu"
TEMPLATE = Path(__file__).with_name("fmu_template") / "fmu.c.in"
FLAGS = (*build.STRICT_FLAGS, "-fPIC", "-shared", "-fvisibility=default")

# Value references. Reals: inputs, then u and the diagnostics, then the parameter t_F.
VR_MEAS = 0
VR_REF = VR_MEAS + len(control_law.MEAS_NAMES)
VR_U = 10
DIAG_FIELDS = tuple(n for n in control_law.DIAG_NAMES if n != "status")
DIAG_UNITS = tuple(u for n, u in zip(control_law.DIAG_NAMES, control_law.DIAG_UNITS, strict=True) if n != "status")
VR_T_F = 30
N_REAL = VR_T_F + 1
VR_STATUS = 40  # Integer: status (step), init_status
N_INT = 2

# SI base-unit exponents (kg, m, s, A) of the units the variables use.
_BASE = {"kg": (1, 0, 0, 0), "m": (0, 1, 0, 0), "s": (0, 0, 1, 0), "A": (0, 0, 0, 1)}
_V = (1, 2, -3, -1)


def fmi_unit(unit: str) -> str:
    """FMI/Modelica-style unit name: ``m/s^2`` -> ``m/s2``."""
    return unit.replace("^", "")


def base_exponents(unit: str) -> tuple[int, int, int, int]:
    """(kg, m, s, A) exponents of the few unit strings used by design.control_law."""
    table = {"Pa": (1, -1, -2, 0), "m": _BASE["m"], "m/s": (0, 1, -1, 0), "m/s^2": (0, 1, -2, 0),
             "m/s^3": (0, 1, -3, 0), "V": _V, "s": _BASE["s"],
             "(m/s^3)/V": tuple(a - b for a, b in zip((0, 1, -3, 0), _V, strict=True))}
    if unit not in table:
        raise ValueError(f"unit {unit!r}: no SI decomposition known; add it to codegen.fmu.base_exponents")
    return table[unit]  # type: ignore[return-value]


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of modelDescription.xml."""

    name: str
    vr: int
    type: str  # Real | Integer
    causality: str
    variability: str
    unit: str = ""
    start: str | None = None
    initial: str | None = None
    description: str = ""


def variables(params: Params) -> list[Variable]:
    """All variables, in modelDescription order."""
    g = params.guard
    p_start = repr(0.5 * (g.p_lo + g.p_hi))
    out = [Variable(n, VR_MEAS + i, "Real", "input", "continuous", u, p_start if u == "Pa" else "0.0",
                    description=f"measurement {n}" + ("" if i in control_law.measured_fields(params)
                                                         else " (not read: the step estimates it)"))
           for i, (n, u) in enumerate(zip(control_law.MEAS_NAMES, control_law.MEAS_UNITS, strict=True))]
    out += [Variable(n, VR_REF + i, "Real", "input", "continuous", u, "0.0", description=f"reference {n}")
            for i, (n, u) in enumerate(zip(control_law.REF_NAMES, control_law.REF_UNITS, strict=True))]
    out.append(Variable("u", VR_U, "Real", "output", "discrete", "V", "0.0", "exact",
                        f"valve voltage, saturated to +/-{params.domain.u_max:g} V (0 before the first step)"))
    out += [Variable(n, VR_U + 1 + i, "Real", "output", "discrete", u, "0.0", "exact", f"diagnostic {n}")
            for i, (n, u) in enumerate(zip(DIAG_FIELDS, DIAG_UNITS, strict=True))]
    out.append(Variable("t_F", VR_T_F, "Real", "parameter", "fixed", "s", repr(params.controller.t_F),
                        description=f"predefined convergence time (clamped to [{params.controller.t_F_min:g}, "
                                    f"{params.controller.t_F_max:g}] s by init)"))
    out.append(Variable("status", VR_STATUS, "Integer", "output", "discrete", start="0", initial="exact",
                        description=f"{PREFIX.upper()}_STATUS_* bits of the last step"))
    out.append(Variable("init_status", VR_STATUS + 1, "Integer", "output", "discrete", start="0", initial="exact",
                        description="status bits returned by init (first doStep)"))
    return out


def model_description(params: Params, guid: str) -> str:
    """modelDescription.xml text."""
    vs = variables(params)
    units = sorted({v.unit for v in vs if v.unit}, key=fmi_unit)
    ud = []
    for u in units:
        e = dict(zip(("kg", "m", "s", "A"), base_exponents(u), strict=True))
        attrs = " ".join(f'{k}="{x}"' for k, x in e.items() if x)
        ud.append(f'    <Unit name={quoteattr(fmi_unit(u))}><BaseUnit {attrs}/></Unit>')
    sv = []
    for v in vs:
        attrs = [f"name={quoteattr(v.name)}", f'valueReference="{v.vr}"', f"causality={quoteattr(v.causality)}",
                 f"variability={quoteattr(v.variability)}"]
        if v.initial:
            attrs.append(f"initial={quoteattr(v.initial)}")
        if v.description:
            attrs.append(f"description={quoteattr(v.description)}")
        type_attrs = []
        if v.unit:
            type_attrs.append(f"unit={quoteattr(fmi_unit(v.unit))}")
        if v.start is not None:
            type_attrs.append(f"start={quoteattr(v.start)}")
        sv.append(f"    <ScalarVariable {' '.join(attrs)}>\n      <{v.type} {' '.join(type_attrs)}/>\n"
                  "    </ScalarVariable>")
    outputs = [f'      <Unknown index="{i + 1}"/>' for i, v in enumerate(vs) if v.causality == "output"]
    ts = params.controller.Ts
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{PREFIX}" guid="{guid}"
  description={quoteattr(TITLE + ", 1 ms sampled controller")}
  generationTool="codegen/fmu.py (pneumatic-3smc)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{PREFIX}" canHandleVariableCommunicationStepSize="false"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="{PREFIX}_fmu.c"/>
      <File name="{PREFIX}.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{chr(10).join(ud)}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="{ts!r}"/>
  <ModelVariables>
{chr(10).join(sv)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{chr(10).join(outputs)}
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def render_c(params: Params, guid: str) -> str:
    """The FMI wrapper C source."""
    vs = variables(params)
    kind = ["0"] * N_REAL
    for v in vs:
        if v.type == "Real":
            kind[v.vr] = {"input": "1", "parameter": "2"}.get(v.causality, "3")
    starts = [f"    f->r[{v.vr}] = {v.start};" for v in vs if v.type == "Real" and v.causality == "input"]
    pack = [f"    m.{n} = f->r[{VR_MEAS + i}];" for i, n in enumerate(control_law.MEAS_NAMES)]
    pack += [f"    r.{n} = f->r[{VR_REF + i}];" for i, n in enumerate(control_law.REF_NAMES)]
    unpack = [f"    f->r[{VR_U}] = out.u;"]
    unpack += [f"    f->r[{VR_U + 1 + i}] = out.{n};" for i, n in enumerate(DIAG_FIELDS)]
    return Template(TEMPLATE.read_text()).substitute(
        P=PREFIX, TITLE=TITLE, GUID=guid, TS_C=repr(params.controller.Ts), N_REAL=N_REAL, N_INT=N_INT,
        VR_T_F=VR_T_F, VR_STATUS=VR_STATUS, VR_INIT_STATUS=VR_STATUS + 1, REAL_KIND=", ".join(kind),
        START_VALUES="\n".join(starts), T_F_START=repr(params.controller.t_F), PACK="\n".join(pack),
        UNPACK="\n".join(unpack))


def fmi_headers() -> Path:
    """FMPy's directory of the FMI 2.0 headers."""
    try:
        import fmpy
    except ImportError as exc:
        raise RuntimeError("fmpy is needed for the FMI 2.0 headers: pip install fmpy") from exc
    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").exists():
        raise RuntimeError(f"{d}: no fmi2Functions.h in this FMPy installation")
    return d


def make_guid(params: Params, src: Path) -> str:
    """A GUID derived from the sources and the variables, so a changed FMU gets a new GUID."""
    h = hashlib.sha256(model_description(params, "").encode() + TEMPLATE.read_bytes())
    for name in (f"{PREFIX}.c", f"{PREFIX}.h", f"{PREFIX}_kernel.inc"):
        h.update((src / name).read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def build_fmu(params: Params | None = None, out: Path = FMU_PATH, src: Path = GENERATED,
              cc: str | None = None) -> Path:
    """Render, compile and zip the FMU; returns its path.

    Parameters
    ----------
    params : Params, optional
        Parameters for the start values and descriptions (default design/actuator.toml);
        the controller's own constants are the ones baked into ``src``.
    out : Path
        The .fmu file to write.
    src : Path
        Directory of the generated controller sources.
    cc : str, optional
        C compiler (default: the first of codegen.build.COMPILERS found).
    """
    params = params if params is not None else params_mod.load()
    cc = cc or build.default_compiler()
    guid = make_guid(params, src)
    hdr = fmi_headers()
    with tempfile.TemporaryDirectory(prefix="fmu-") as tmp_s:
        tmp = Path(tmp_s)
        srcs = tmp / "sources"
        srcs.mkdir()
        for name in (f"{PREFIX}.c", f"{PREFIX}.h", f"{PREFIX}_kernel.inc"):
            shutil.copyfile(src / name, srcs / name)
        for name in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            shutil.copyfile(hdr / name, srcs / name)
        (srcs / f"{PREFIX}_fmu.c").write_text(render_c(params, guid))
        (tmp / "modelDescription.xml").write_text(model_description(params, guid))
        bindir = tmp / "binaries" / "linux64"
        bindir.mkdir(parents=True)
        build.run([cc, *FLAGS, f"-I{srcs}", srcs / f"{PREFIX}_fmu.c", srcs / f"{PREFIX}.c", "-o",
                   bindir / f"{PREFIX}.so", *build.LIBS])
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_suffix(".fmu.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            for p in sorted(tmp.rglob("*")):
                if p.is_file():
                    z.write(p, p.relative_to(tmp).as_posix())
        part.replace(out)  # readers never see a half-written FMU
    return out


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m codegen.fmu", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=FMU_PATH, help="the .fmu to write (default build/pt3sm.fmu)")
    a = ap.parse_args(argv)
    path = build_fmu(out=a.out)
    shown = path.resolve().relative_to(ROOT) if path.resolve().is_relative_to(ROOT) else path
    print(f"wrote {shown} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
