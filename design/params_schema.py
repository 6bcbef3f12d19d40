"""The parameter file's schema: one frozen dataclass per TOML section, units and ranges in the metadata.

Each field is declared once with its unit, allowed range and meaning (:func:`_f`, :func:`_pos`,
:func:`_choice`); :func:`_documented` writes the class's numpydoc Attributes section from that
metadata, and :mod:`design.params` validates a file against it. Units are SI (the flow polynomials'
argument is in bar). The sections follow the specification [1]_ and the valve model [2]_.

References
----------
.. [1] docs/specification.md, section 2 (Table I, operating domain) and sections 5-7
   (controller constants).
.. [2] docs/valve-model.md (bench valve, flow polynomials).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

INF = math.inf

# Hard limits on t_F [s]: the embedded init (design.plan.delta0_sx) is checked against the
# definition in long double to 1e-10 relative over the configured [t_F_min, t_F_max] of each
# profile (tests/test_model_domain.py); below 10 ms the plan's Gramian is near singular.
T_F_VERIFIED = (0.01, 10.0)

# Upper ends of the plant's physical ranges, in the units of [plant]: a 1000 kg carriage, a 0.1 m^2
# piston (357 mm bore), a 100 L half-chamber. A value beyond is a unit slip (340 for 340e-6 m^3).
PHYSICAL = {"M": 1.0e3, "S": 0.1, "V0": 0.1}
# V0 / S is the half-chamber's length at mid-stroke: more than the stroke y_max, and not more than this many
# strokes (dead volume and hoses included).
V0_LENGTH_STROKES = 10.0
UNIT_HINT = "a physical range: is the value in the unit shown?"


def _f(unit: str, lo: float = -INF, hi: float = INF, *, lo_open: bool = False, doc: str = "", hint: str = "",
       default: float | None = None) -> Any:
    """Field with unit, allowed range ``[lo, hi]`` (``(lo, hi]`` if lo_open), meaning ``doc`` and a ``hint``
    the range error adds; with ``default``, the key may be left out of the file."""
    meta = {"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "doc": doc, "hint": hint}
    if default is not None:
        meta["default"] = default
    return field(metadata=meta)


def _pos(unit: str, doc: str) -> Any:
    """Field of a strictly positive quantity: allowed range (0, inf)."""
    return _f(unit, 0.0, lo_open=True, doc=doc)


def _choice(choices: tuple[str, ...], doc: str, default: str | None = None) -> Any:
    """Field whose value is one of ``choices`` (no unit); with ``default``, the key may be left out of the file."""
    meta: dict[str, Any] = {"unit": "", "choices": choices, "doc": doc}
    if default is not None:
        meta["default"] = default
    return field(metadata=meta)


def _range(m: Any) -> str:
    if "choices" in m:
        dflt = f" (default {m['default']!r})" if "default" in m else ""
        return "one of " + ", ".join(repr(c) for c in m["choices"]) + dflt
    if "lo" not in m:
        return ""
    return f"{'(' if m['lo_open'] else '['}{m['lo']:g}, {m['hi']:g}]"


def _documented(cls: type) -> type:
    """Complete a section's docstring with a numpydoc Attributes section built from the field metadata.

    The unit and the allowed range are written once, in the metadata, and the docstring is made from
    them: ``name : type`` then the meaning, ``[unit]`` and the range.
    """
    lines = ["", "    Attributes", "    ----------"]
    for f in fields(cls):
        m = f.metadata
        doc, unit, rng = m.get("doc", ""), f" [{m['unit']}]" if m.get("unit") else "", _range(m)
        lines += [f"    {f.name} : {f.type}", f"        {doc[:1].upper()}{doc[1:]}{unit}{'; ' + rng if rng else ''}."]
    cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n" + "\n".join(lines) + "\n"
    return cls


@_documented
@dataclass(frozen=True)
class Plant:
    """Paper Table I.

    References
    ----------
    .. [1] The paper, Table I; docs/specification.md, section 2, Table I.
    """

    b_v: float = _f("N/(m/s)", 0.0, doc="viscous friction coefficient")
    F_c: float = _f("N", 0.0, 1.0e4, default=0.0, doc="Coulomb (sliding) friction force of the seals")
    F_s: float = _f("N", 0.0, 1.0e4, default=0.0, doc="static (breakaway) friction force, the Stribeck peak at v = 0")
    v_s: float = _f("m/s", 1.0e-4, 1.0, default=0.01, doc="Stribeck velocity: the peak F_s decays to F_c over it")
    v_w: float = _f("m/s", 1.0e-4, 0.1, default=2.0e-3, doc="width of the smooth sign v / sqrt(v^2 + v_w^2)")
    k: float = _f("1", 1.0, 1.67, doc="polytropic constant")
    r: float = _pos("J/(kg K)", "perfect gas constant")
    T: float = _pos("K", "supply temperature")
    M: float = _f("kg", 0.0, PHYSICAL["M"], lo_open=True, hint=UNIT_HINT, doc="moving mass")
    S: float = _f("m^2", 0.0, PHYSICAL["S"], lo_open=True, hint=UNIT_HINT, doc="piston surface")
    V0: float = _f("m^3", 0.0, PHYSICAL["V0"], lo_open=True, hint=UNIT_HINT, doc="half-cylinder volume")
    F_max: float = _pos("N", "maximum force of the main actuator")
    y_stop: float = _pos("m", "end stops of the simulated bench (truth only)")
    k_stop: float = _f("N/m", 0.0, doc="end-stop stiffness (truth only)")
    c_stop: float = _f("N/(m/s)", 0.0, doc="end-stop damping (truth only)")


@_documented
@dataclass(frozen=True)
class Domain:
    """Operating domain of the paper's section II.

    References
    ----------
    .. [1] docs/specification.md, section 2, "Operating domain (constraints)".
    """

    y_max: float = _pos("m", "stroke bound, |y| < y_max")
    v_max: float = _pos("m/s", "velocity bound, |v| < v_max")
    p_min: float = _pos("Pa", "chamber pressure lower bound")
    p_max: float = _pos("Pa", "chamber pressure upper bound")
    u_max: float = _pos("V", "input bound, |u| <= u_max")


@_documented
@dataclass(frozen=True)
class Valve:
    """ISO 6358 bench valve (valve-model.md).

    References
    ----------
    .. [1] docs/valve-model.md, "The bench valve (truth): ISO 6358 orifices".
    .. [2] ISO 6358-1:2013, *Pneumatic fluid power -- Determination of flow-rate characteristics
       of components using compressible fluids*.
    """

    p_s: float = _pos("Pa", "supply pressure (the bench valve's, and the one the flow fit was made at)")
    p_s_min: float = field(metadata={"unit": "Pa", "lo": 0.0, "hi": INF, "lo_open": True, "default_from": "p_s",
                                     "doc": "lowest supply the controller is certified for: its run-time p_s may "
                                            "lie in [p_s_min, p_s] (default p_s: a fixed supply)"})
    p_a: float = _pos("Pa", "exhaust (atmospheric) pressure")
    rho0: float = _pos("kg/m^3", "reference density")
    T0: float = _pos("K", "reference temperature")
    b: float = _f("1", 0.0, 1.0, lo_open=True, doc="critical pressure ratio")
    C_max: float = _pos("m^3/(s Pa)", "sonic conductance at full opening")
    C_leak: float = _f("m^3/(s Pa)", 0.0, doc="leakage conductance")


@_documented
@dataclass(frozen=True)
class Controller:
    """Design constants of the controller (paper sections III-IV).

    References
    ----------
    .. [1] docs/specification.md, sections 5-7: eq. (14) (t_F, Q), eqs. (11), (13)
       (k1, k2, rho), the 1 ms discrete controller (Ts).
    """

    Ts: float = _f("s", 0.0, 0.1, lo_open=True, doc="sample period")
    t_F: float = _pos("s", "predefined convergence time, eq. (14)")
    t_F_min: float = _f("s", T_F_VERIFIED[0], T_F_VERIFIED[1], doc="smallest t_F the embedded init accepts")
    t_F_max: float = _f("s", T_F_VERIFIED[0], T_F_VERIFIED[1], doc="largest t_F the embedded init accepts")
    Q_diag: tuple[float, float, float] = _pos("1", "Riccati state weight Q = diag(Q_diag), R = 1, eq. (14)")
    k1: float = _pos("(m/s^3)/(m/s^2)^(1/2)", "super-twisting gain k1, eq. (11)")
    k2: float = _pos("m/s^4", "super-twisting gain k2, eq. (11)")
    rho: float = _f("m/s^4", 0.0, doc="design bound on |Lambda'|, eq. (13)")
    observer: str = _choice(("implicit", "explicit"), "Euler discretisation of the super-twisting correction")
    z_extrapolation: float = _f("samples", 0.0, 2.0, doc="prediction of z over the sample delay (0: u_d = -z)")
    K_ism: float = _pos("m/s^3", "switching gain of the reference [18] controller")
    phi_floor: float = _pos("(m/s^3)/V", "smallest Phi the law divides by")
    decomposition: str = _choice(("model", "acceleration"), "what Psi contains (eq. (3) or a)")
    gain_condition: str = _choice(("enforce", "waive"), "eq. (13) on k1, k2, rho: a load error unless waived",
                                  default="enforce")
    p_N_offset: float = _f("Pa", -1.0e5, 1.0e5, default=0.0,
                           doc="calibration offset of the p_N sensor, subtracted from its reading")
    p_P_offset: float = _f("Pa", -1.0e5, 1.0e5, default=0.0,
                           doc="calibration offset of the p_P sensor, subtracted from its reading")


@_documented
@dataclass(frozen=True)
class Estimator:
    """The state estimator inside the step (design.estimator): what gives the law y', y''."""

    kind: str = _choice(("measured", "levant", "eso"), "what gives the law y', y''")
    L: float = _pos("m/s^3", "Levant: bound on |y'''| the differentiator is tuned for")
    q_w: float = _pos("(m/s^5)^2/Hz", "ESO: intensity of the white noise driving the disturbance rate")
    q_j: float = _f("(m/s^3)^2/Hz", 0.0, doc="ESO: intensity of the white jerk noise")
    sigma_y: float = _f("m", 0.0, doc="ESO: position noise std")
    q_y: float = _f("m", 0.0, doc="ESO: position quantisation step")


@_documented
@dataclass(frozen=True)
class Sensors:
    """The bench's sensors as the simulated bench produces them (truth side; harness.sensors)."""

    y_quant: float = _f("m", 0.0, doc="position sensor resolution")
    y_noise: float = _f("m", 0.0, doc="position noise std")
    p_noise: float = _f("Pa", 0.0, doc="pressure noise std (each chamber)")
    p_offset: float = _f("Pa", 0.0, doc="pressure calibration offset (p_P +, p_N -)")
    delay: int = _f("samples", 0, 10, doc="measurement delay")


@_documented
@dataclass(frozen=True)
class Recovery:
    """Saturation-aware recovery law, used while the predefined-time plan cannot be followed.

    Linear region: :math:`s^3 + k_a s^2 + k_a k_v s + k_a k_v k_p`; Hurwitz iff k_a > k_p.
    """

    k_p: float = _pos("1/s", "position loop gain")
    k_v: float = _pos("1/s", "velocity loop gain")
    k_a: float = _pos("1/s", "acceleration loop gain")
    v_lim: float = _pos("m/s", "velocity command limit")
    a_lim: float = _pos("m/s^2", "acceleration command limit")
    exit_sigma: float = _pos("m", "exit bound on |sigma|")
    exit_dsigma: float = _pos("m/s", "exit bound on |sigma'|")
    exit_ddsigma: float = _pos("m/s^2", "exit bound on |sigma''|")
    t_replan: float = _pos("s", "horizon of the plan restarted on exit")
    y_contact: float = _pos("m", "|y| beyond this is end-stop contact")


@_documented
@dataclass(frozen=True)
class Guard:
    """Plausibility limits the embedded step checks before using an input."""

    p_lo: float = _pos("Pa", "chamber pressure below this is a sensor fault")
    p_hi: float = _pos("Pa", "chamber pressure above this is a fault")
    y_abs: float = _pos("m", "|y| beyond this is a fault")
    v_abs: float = _pos("m/s", "|v| beyond this is a fault")
    a_abs: float = _pos("m/s^2", "|a| beyond this is a fault")
    y_ref_abs: float = _pos("m", "bound on |y_ref|")
    dy_ref_abs: float = _pos("m/s", "bound on |y_ref'|")
    ddy_ref_abs: float = _pos("m/s^2", "bound on |y_ref''|")
    dddy_ref_abs: float = _pos("m/s^3", "bound on |y_ref'''|")
    ref_jump: float = _pos("m", "reference jump that is flagged (the law continues)")


@_documented
@dataclass(frozen=True)
class Certificate:
    """Settings of the relative-degree certificate."""

    phi_min: float = _pos("(m/s^3)/V", "bound the certificate proves Phi stays above")
    grid: int = _f("1", 3, 401, doc="points per axis of the sampling check")
    boxes: int = _f("1", 2, 400, doc="starting boxes per axis (p_N, p_P, y) of the interval proof")
    model_band: str = _choice(("domain", "certified"), "pressure band the step clamps its model to: the domain "
                              "(the proof must cover it) or the certified sub-domain", default="domain")


@_documented
@dataclass(frozen=True)
class Residual:
    """Residual of one polynomial fit against the ISO 6358 characteristic."""

    max_abs: float = _f("kg/s or kg/(s V)", 0.0, doc="largest absolute residual")
    rms_abs: float = _f("kg/s or kg/(s V)", 0.0, doc="rms absolute residual")
    max_rel: float = _f("1", 0.0, doc="largest relative residual")
    rms_rel: float = _f("1", 0.0, doc="rms relative residual")


@_documented
@dataclass(frozen=True)
class Fit:
    """5th-order flow polynomials, ascending coefficients, argument p in bar.

    ``phi`` gives kg/s, ``psi_pos`` and ``psi_neg`` give kg/(s V).
    """

    phi: tuple[float, ...] = _f("kg/s per bar^i", doc="leakage flow phi(p), p in bar")
    psi_pos: tuple[float, ...] = _f("kg/(s V) per bar^i", doc="flow gain psi(p, +), u > 0 (supply port)")
    psi_neg: tuple[float, ...] = _f("kg/(s V) per bar^i", doc="flow gain psi(p, -), u < 0 (exhaust port)")
    residual_phi: Residual = field(metadata={"unit": "", "doc": "residual of the phi fit"})
    residual_psi_pos: Residual = field(metadata={"unit": "", "doc": "residual of the psi_pos fit"})
    residual_psi_neg: Residual = field(metadata={"unit": "", "doc": "residual of the psi_neg fit"})
    psi_positive_bar: tuple[float, float] = _f("bar", doc="pressure interval where both psi fits are positive")


@dataclass(frozen=True)
class Relation:
    """An order between two fields that no single range expresses: ``lo < hi`` (``lo <= hi`` if not strict).

    Declared once (:data:`RELATIONS`): the loader (:mod:`design.params`) checks it on the file, and where a
    side is a run-time parameter (:mod:`design.tunable`) the generated ``P_params_check`` checks it in C.
    """

    lo: str  # "section.field"
    hi: str
    strict: bool
    why: str

    def holds(self, a: float, b: float) -> bool:
        """Whether ``a`` (the value of :attr:`lo`) and ``b`` (of :attr:`hi`) are in order.

        Parameters
        ----------
        a, b : float
            The two fields' values, in their (common) unit.

        Returns
        -------
        bool
            ``a < b`` if :attr:`strict`, else ``a <= b``; False when either is NaN.
        """
        return a < b if self.strict else a <= b


RELATIONS: tuple[Relation, ...] = (
    Relation("guard.p_lo", "guard.p_hi", True, "an empty pressure band faults every sample"),
    Relation("plant.y_stop", "guard.y_abs", True, "a carriage resting on an end stop must not be a fault"),
    Relation("recovery.k_p", "recovery.k_a", True, "Routh: the recovery loop is unstable otherwise"),
    Relation("recovery.v_lim", "domain.v_max", True, "the recovery's velocity command stays in the domain"),
    Relation("guard.y_ref_abs", "recovery.y_contact", True, "tracking a legal reference must not read as contact"),
    Relation("recovery.y_contact", "plant.y_stop", False, "resting on an end stop must read as contact"),
)


@dataclass(frozen=True)
class Params:
    """Everything the design uses, as loaded from the TOML file.

    Attributes
    ----------
    plant, domain, valve, controller, recovery, guard, certificate, estimator, sensors
        The sections of the same names (units per field in each class).
    fit : Fit or None
        The flow polynomials; None when the file has no ``[fit]`` yet.
    source : str
        Path of the file it was loaded from (``"<dict>"`` for :func:`from_dict`).
    profile : str
        Name of the ``[profile.<name>]`` applied, ``""`` for none.
    """

    plant: Plant
    domain: Domain
    valve: Valve
    controller: Controller
    recovery: Recovery
    guard: Guard
    certificate: Certificate
    estimator: Estimator
    sensors: Sensors
    fit: Fit | None
    source: str = ""
    profile: str = ""
