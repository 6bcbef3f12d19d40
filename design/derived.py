"""Phi, Psi and Lambda of the actuator, derived by the Lie-derivative engine.

.. math::

    \\sigma''' = \\Psi(x) + \\Lambda(F_{ext}, \\dot F_{ext}) + \\Phi(x, \\operatorname{sign} u)\\, u

Here ``Psi`` excludes :math:`-y_{ref}'''`; the control law subtracts it.

How :math:`y'''` is split between Psi and Lambda is a design choice (:data:`DECOMPOSITIONS`):

* ``"model"``: the paper's eq. (3), every state derivative from the model,
  :math:`\\Psi = L_f^3 h`, :math:`\\Lambda = b_v F_{ext}/M^2 - \\dot F_{ext}/M`.
* ``"acceleration"``: the acceleration signal a (measured or estimated; it contains
  :math:`F_{ext}`) replaces the model of :math:`\\dot v` in the last derivative,

  .. math::

      \\Psi_a(x, a) = \\frac{S k r T}{M}\\Big(\\frac{\\varphi(p_P)}{V_P} - \\frac{\\varphi(p_N)}{V_N}\\Big)
                    - \\frac{k S^2 v}{M}\\Big(\\frac{p_P}{V_P} + \\frac{p_N}{V_N}\\Big) - \\frac{b_v}{M} a,
      \\qquad \\Lambda_a = -\\dot F_{ext}/M

  (derived by :func:`design.lie.normal_form_with_signals`, not written here).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from design.lie import NormalForm, normal_form, normal_form_with_signals
from design.params import Params
from design.plant import STATE_NAMES, ControlAffine, actuator

# decomposition -> {signal name: name of the state component whose time derivative it stands for}
DECOMPOSITIONS: dict[str, dict[str, str]] = {
    "model": {},
    "acceleration": {"a": "v"},
}


@dataclass(frozen=True)
class ActuatorTerms:
    """Normal-form terms of the actuator as expressions and Functions.

    ``Phi(x, su)``, ``Psi(x)`` and ``Lambda([F, dF], x)`` with x = [p_N, p_P, v, y] [Pa, Pa, m/s, m],
    su = sign u, F [N], dF [N/s]; results in m/s^3 per V (Phi) or m/s^3. Built with friction symbols,
    each also takes them as a last input ``friction``.

    For a decomposition with signals, ``Psi`` takes them after x, in the order of ``signals``:
    ``Psi(x, a)`` with a [m/s^2] for ``"acceleration"``; ``nf.Psi`` is then an SX in ``model.x``
    and ``nf.signals`` (see :attr:`a`), for the caller to substitute. ``Phi`` and the signature of
    ``Lambda`` are the same for every decomposition.

    Attributes
    ----------
    model : ControlAffine
        The actuator of eq. (1) (:func:`design.plant.actuator`).
    nf : NormalForm
        The Lie engine's result, r = 3.
    Phi : casadi.Function
        (x [Pa, Pa, m/s, m], su [1]) -> Phi [(m/s^3)/V].
    Psi : casadi.Function
        (x, signals) -> Psi [m/s^3], without :math:`-y_{ref}^{(3)}`.
    Lambda : casadi.Function
        ([F [N], dF [N/s]], x) -> Lambda [m/s^3] (x matters with nonlinear friction and eq. (3)).
    decomposition : str
        Key of :data:`DECOMPOSITIONS`.
    signals : tuple of str
        Names of the signals Psi takes after x (``("a",)`` [m/s^2] for ``"acceleration"``).

    References
    ----------
    .. [1] docs/specification.md, section 3, eq. (3).
    """

    model: ControlAffine
    nf: NormalForm
    Phi: ca.Function
    Psi: ca.Function
    Lambda: ca.Function
    decomposition: str = "model"
    signals: tuple[str, ...] = ()

    def signal(self, name: str) -> ca.SX:
        """The SX symbol of the signal ``name`` (an entry of ``signals``) in ``nf.Psi``.

        Parameters
        ----------
        name : str
            An entry of ``signals``.

        Returns
        -------
        casadi.SX
            The symbol, in the unit of the derivative it stands for (a: m/s^2).

        Raises
        ------
        ValueError
            If ``name`` is not a signal of this decomposition.
        """
        if name not in self.signals:
            raise ValueError(f"signal = {name!r}: not a signal of decomposition {self.decomposition!r}; "
                             f"allowed values are {list(self.signals)}")
        return self.nf.signals[self.signals.index(name)]

    @property
    def a(self) -> ca.SX:
        """The acceleration symbol a [m/s^2] of the ``"acceleration"`` decomposition.

        Returns
        -------
        casadi.SX
            a, m/s^2.
        """
        return self.signal("a")


def actuator_terms(params: Params, decomposition: str = "model",
                   friction: dict[str, ca.SX] | None = None, p_s: ca.SX | None = None) -> ActuatorTerms:
    """Run the Lie engine on eq. (1) with h = y and the F_ext direction d.

    Parameters
    ----------
    params : Params
        Plant constants, friction and flow fits.
    decomposition : str, optional
        A key of :data:`DECOMPOSITIONS`: ``"model"`` (default, the paper's eq. (3)) or
        ``"acceleration"`` (a signal for dv/dt is available).
    friction : dict of str to casadi.SX, optional
        Symbols for the friction parameters (:data:`design.plant.FRICTION_NAMES`), as the step's
        run-time parameters; the Functions then take them as a last input ``friction``. Default: the
        file's numbers.
    p_s : casadi.SX, optional
        A symbol for the supply pressure [Pa] (:func:`design.plant.supply_flows`), taken by the Functions
        after the friction as ``p_s``. Default: the fit's supply.

    Returns
    -------
    ActuatorTerms
        Phi [(m/s^3)/V], Psi [m/s^3] and Lambda [m/s^3] as expressions and Functions.

    Raises
    ------
    ValueError
        For an unknown ``decomposition``, or if the model's relative degree is not 3.

    References
    ----------
    .. [1] docs/specification.md, section 3, eqs. (2)-(3).
    .. [2] The paper, eq. (3).
    """
    if decomposition not in DECOMPOSITIONS:
        raise ValueError(f"decomposition = {decomposition!r}: allowed values are {sorted(DECOMPOSITIONS)}")
    m = actuator(params, friction, p_s)
    if decomposition == "model":
        nf = normal_form(m.f, m.g, m.h, m.x, d=m.d)
    else:
        uses = DECOMPOSITIONS[decomposition]
        syms = {name: ca.SX.sym(name) for name in uses}
        nf = normal_form_with_signals(m.f, m.g, m.h, m.x, d=m.d,
                                      available={STATE_NAMES.index(comp): syms[name] for name, comp in uses.items()})
    if nf.r != 3:
        raise ValueError(f"relative degree = {nf.r}: the actuator model must have relative degree 3")
    # Signal names in the order of nf.signals (ascending state index).
    names = tuple(nf.signals[j].name() for j in range(nf.signals.numel()))
    F, dF = nf.w[0], nf.w[1]
    th_in, th_name = ([ca.vertcat(*friction.values())], ["friction"]) if friction else ([], [])
    if p_s is not None:
        th_in, th_name = [*th_in, p_s], [*th_name, "p_s"]
    return ActuatorTerms(
        model=m,
        nf=nf,
        Phi=ca.Function("Phi", [m.x, m.su, *th_in], [nf.Phi], ["x", "su", *th_name], ["Phi"]),
        Psi=ca.Function("Psi", [m.x, *(nf.signals[j] for j in range(len(names))), *th_in], [nf.Psi],
                        ["x", *names, *th_name], ["Psi"]),
        # With nonlinear friction, eq. (3)'s Lambda = (b_v + F_f'(v)) F/M^2 - F'/M depends on v.
        Lambda=ca.Function("Lambda", [ca.vertcat(F, dF), m.x, *th_in],
                           [ca.substitute(nf.Lambda, nf.w[2:], ca.SX.zeros(nf.w.numel() - 2))],
                           ["F", "x", *th_name], ["Lambda"]),
        decomposition=decomposition,
        signals=names,
    )
