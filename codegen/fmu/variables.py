"""The FMU's variables: value references, the tunable parameters of ``P_params`` and the ScalarVariable table."""

from __future__ import annotations

import math
from dataclasses import dataclass

from codegen.fmu.units import known
from codegen.generate import TARGETS
from design import control_law, tunable
from design.params import Params

KIND = "proposed"
PREFIX = {t.kind: t.prefix for t in TARGETS}[KIND]
TITLE = {t.kind: t.title for t in TARGETS}[KIND]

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
VR_PAR = 100  # Reals: the tunable parameters, one per real of P_params, in struct order


@dataclass(frozen=True)
class Tunable:
    """One FMI parameter for one real of ``P_params``: its struct field, index in it and C member designator."""

    name: str  # FMI name: k1, E_delta[1] (1-based, struct order)
    field: str  # P_params member
    index: int  # 0-based index in the member (0 for a scalar)
    unit: str  # of this entry (design.tunable's unit, split per entry for vectors)
    start: float  # the default (design.tunable.values)
    lo: float
    hi: float
    lo_open: bool
    doc: str

    @property
    def member(self) -> str:
        """C member designator for ``offsetof``: ``k1``, ``E_delta[0]``."""
        return self.field if self.name == self.field else f"{self.field}[{self.index}]"


def tunables(params: Params) -> list[Tunable]:
    """The tunable parameters of the FMU: every real of ``P_params``, in struct order.

    Parameters
    ----------
    params : Params
        Loaded parameters; fix the fields (design.tunable.table) and the start values.

    Returns
    -------
    list of Tunable
        One per real; vector and matrix fields give ``name[1]`` ... ``name[n]`` (column-major).
    """
    vals = tunable.values(params, KIND)
    out = []
    for t in tunable.table(params, KIND):
        units = [u.strip() for u in t.unit.split(",")]
        if len(units) != t.size:
            units = [t.unit] * t.size
        for i in range(t.size):
            name = t.name if t.size == 1 else f"{t.name}[{i + 1}]"
            out.append(Tunable(name, t.name, i, units[i], float(vals[t.name][i]), t.lo, t.hi, t.lo_open, t.doc))
    return out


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
    min: str | None = None
    max: str | None = None


def _range_text(t: Tunable) -> str:
    lo = "(" if t.lo_open else "["
    return f"{lo}{t.lo:g}, {t.hi:g}]"


def tunable_variable(t: Tunable, vr: int) -> Variable:
    """The ScalarVariable of one tunable parameter (unit attribute where FMI can express it).

    Parameters
    ----------
    t : Tunable
        The parameter: name, unit, default and allowed range.
    vr : int
        Its value reference, from :data:`VR_PAR` on in struct order.

    Returns
    -------
    Variable
    """
    unit = t.unit if known(t.unit) else ""
    desc = t.doc if unit or t.unit == "1" else f"{t.doc} [{t.unit}]"
    if any(math.isfinite(b) for b in (t.lo, t.hi)):
        desc += f"; allowed {_range_text(t)}"
    closed_lo = math.isfinite(t.lo) and not t.lo_open
    return Variable(t.name, vr, "Real", "parameter", "tunable", unit, repr(t.start), "exact", desc,
                    min=repr(t.lo) if closed_lo else None, max=repr(t.hi) if math.isfinite(t.hi) else None)


def variables(params: Params) -> list[Variable]:
    """All variables, in modelDescription order.

    Parameters
    ----------
    params : Params
        Loaded parameters (start values, descriptions, the tunables).

    Returns
    -------
    list of Variable
        Inputs, outputs, t_F, the Integer outputs, then the tunable parameters (from :data:`VR_PAR`).
    """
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
    out += [tunable_variable(t, VR_PAR + i) for i, t in enumerate(tunables(params))]
    return out

