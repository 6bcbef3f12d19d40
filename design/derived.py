"""Phi, Psi and Lambda of the actuator, derived by the Lie-derivative engine.

.. math::

    \\sigma''' = \\Psi(x) + \\Lambda(F_{ext}, \\dot F_{ext}) + \\Phi(x, \\operatorname{sign} u)\\, u

Here ``Psi`` excludes :math:`-y_{ref}'''`; the control law subtracts it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from design.lie import NormalForm, normal_form
from design.params import Params
from design.plant import ControlAffine, actuator


@dataclass(frozen=True)
class ActuatorTerms:
    """Normal-form terms of the actuator as expressions and Functions.

    ``Phi(x, su)``, ``Psi(x)`` and ``Lambda(F, dF)`` with x = [p_N, p_P, v, y] [Pa, Pa, m/s, m],
    su = sign u, F [N], dF [N/s]; results in m/s^3 per V (Phi) or m/s^3.
    """

    model: ControlAffine
    nf: NormalForm
    Phi: ca.Function
    Psi: ca.Function
    Lambda: ca.Function


def actuator_terms(params: Params) -> ActuatorTerms:
    """Run the Lie engine on eq. (1) with h = y and the F_ext direction d."""
    m = actuator(params)
    nf = normal_form(m.f, m.g, m.h, m.x, d=m.d)
    if nf.r != 3:
        raise ValueError(f"relative degree = {nf.r}: the actuator model must have relative degree 3")
    F, dF = nf.w[0], nf.w[1]
    return ActuatorTerms(
        model=m,
        nf=nf,
        Phi=ca.Function("Phi", [m.x, m.su], [nf.Phi], ["x", "su"], ["Phi"]),
        Psi=ca.Function("Psi", [m.x], [nf.Psi], ["x"], ["Psi"]),
        Lambda=ca.Function("Lambda", [ca.vertcat(F, dF)],
                           [ca.substitute(nf.Lambda, nf.w[2:], ca.SX.zeros(nf.w.numel() - 2))], ["F"], ["Lambda"]),
    )
