"""modelDescription.xml of the FMU: unit definitions, the ScalarVariables, co-simulation capabilities."""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from codegen.fmu.units import base_exponents, fmi_unit
from codegen.fmu.variables import PREFIX, TITLE, variables
from design.params import Params


def model_description(params: Params, guid: str) -> str:
    """modelDescription.xml text.

    Parameters
    ----------
    params : Params
        Loaded parameters: start values, descriptions, ranges and the sample time Ts [s] of the experiment.
    guid : str
        The FMU's GUID; :func:`~codegen.fmu.build.make_guid` hashes the text with an empty one.

    Returns
    -------
    str
        The XML document (FMI 2.0, co-simulation).
    """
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
        if v.min is not None:
            type_attrs.append(f"min={quoteattr(v.min)}")
        if v.max is not None:
            type_attrs.append(f"max={quoteattr(v.max)}")
        sv.append(f"    <ScalarVariable {' '.join(attrs)}>\n      <{v.type} {' '.join(type_attrs)}/>\n"
                  "    </ScalarVariable>")
    outputs = [f'      <Unknown index="{i + 1}"/>' for i, v in enumerate(vs) if v.causality == "output"]
    ts = params.controller.Ts
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{PREFIX}" guid="{guid}"
  description={quoteattr(TITLE + ", 1 ms sampled controller")}
  generationTool="codegen/fmu (pneumatic-3smc)" variableNamingConvention="flat" numberOfEventIndicators="0">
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
