"""Run-time tunable parameters of the embedded step: what an integrator may retune without regenerating.

The generated step reads these from a caller-owned parameter struct instead of baking them in,
so a retuned library runs exactly the arithmetic of a library regenerated with the same values.
What stays baked is structural: the plant model's geometry and flow fits (the certificate holds for
them only), the sample period, the t_F range the init's binary powering covers, and the estimator
and observer kinds. The seal friction is tunable: Phi does not depend on it (``design.certificate``
checks that), so the certificate holds for every value.

Four groups:

- gains and limits from the parameter file, with the range its loader enforces
  (``design.params``), e.g. ``k1``, ``guard.p_lo``;
- the nominal design's matrices, computed from ``controller.Q_diag`` and ``controller.Ts``
  (``design.nominal``): feedback gain, delta transition, the sampled loop's (A_cl, G S, S)
  for the init's plan, and the recovery re-plan gain and horizon;
- the ESO's steady-state Kalman gain (``design.estimator.eso_gain``) or Levant's L;
- the seal friction of the model (``design.plant.FRICTION_NAMES``: b_v, F_c, F_s, v_s, v_w), the
  pressure sensors' calibration offsets and the supply pressure, last, so identifying them on a bench
  (``python -m harness.identify``) or a shop's supply retunes the library without regenerating.

Matrices are stored column-major (CasADi's order), as ``values`` returns them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from design import estimator, nominal, plan
from design.params import RELATIONS, Controller, Guard, Params, Plant, Recovery, Relation, field_value
from design.plant import FRICTION_NAMES

KINDS = ("proposed", "ism")


@dataclass(frozen=True)
class Tunable:
    """One entry of the parameter struct: name, size (doubles), unit, allowed range, meaning.

    The range is closed, ``[lo, hi]``, or ``(lo, hi]`` when ``lo_open``; NaN and Inf are never allowed.
    """

    name: str
    size: int
    unit: str
    lo: float
    hi: float
    lo_open: bool
    doc: str

    def admits(self, v: float) -> bool:
        """Whether value ``v`` lies in the allowed range (False for NaN and +/-Inf).

        Parameters
        ----------
        v : float
            A candidate value, in the entry's ``unit``.

        Returns
        -------
        bool
            True if v is finite and in ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``).
        """
        if not math.isfinite(v):
            return False
        return (v > self.lo if self.lo_open else v >= self.lo) and v <= self.hi


def _field(cls: type, name: str, doc: str, prefix: str = "") -> Tunable:
    m = next(f for f in fields(cls) if f.name == name).metadata
    return Tunable(prefix + name, 1, m["unit"], m["lo"], m["hi"], m["lo_open"], doc)


def _matrix(name: str, n: int, unit: str, doc: str) -> Tunable:
    return Tunable(name, n, unit, -math.inf, math.inf, False, doc)


_FRICTION = tuple(_field(Plant, n, "seal friction of the model (design.plant.friction_force)") for n in FRICTION_NAMES)
_OFFSETS = tuple(_field(Controller, n, "pressure-sensor calibration, subtracted from the reading")
                 for n in ("p_N_offset", "p_P_offset"))
_GUARD = tuple(_field(Guard, f.name, "guard limit (design.control_law.validate)", "guard_") for f in fields(Guard))
_RECOVERY = tuple(_field(Recovery, n, "recovery law (design.recovery)", "rec_")
                  for n in ("k_p", "k_v", "k_a", "v_lim", "a_lim", "exit_sigma", "exit_dsigma", "exit_ddsigma",
                            "y_contact"))


def table(params: Params, kind: str) -> tuple[Tunable, ...]:
    """The tunable entries of controller ``kind`` ("proposed" or "ism"), in struct order.

    Parameters
    ----------
    params : Params
        Loaded parameters; the estimator kind decides which estimator entry exists.
    kind : str
        "proposed" (paper eqs. (4), (14), (15)) or "ism" (reference [18]).

    Returns
    -------
    tuple of Tunable
        One entry per struct field; ``size`` doubles each.
    """
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}: allowed values are {list(KINDS)}")
    ek = params.estimator.kind
    law: tuple[Tunable, ...]
    if kind == "proposed":
        law = (_field(Controller, "k1", "super-twisting gain, eq. (10)"),
               _field(Controller, "k2", "super-twisting gain, eq. (10)"),
               _field(Controller, "z_extrapolation", "linear extrapolation of z over the next sample"))
    else:
        law = (_field(Controller, "K_ism", "switching gain of [18]"),)
    out = law + (
        _field(Controller, "phi_floor", "Phi is divided by max(Phi, phi_floor)"),
        _matrix("K_fb", 3, "1/s^3, 1/s^2, 1/s", "nominal feedback u_n = -K_fb x_s + delta_3, K_fb = B^T M (eq. (14))"),
        _matrix("E_delta", 9, "1", "delta_{k+1} = E_delta delta_k, expm(-A_c^T Ts)"),
        _matrix("A_cl", 9, "1", "sampled nominal loop x_{k+1} = A_cl x_k + G delta_k (init's plan)"),
        _matrix("GS", 9, "1", "G S of the sampled loop (init's plan)"),
        _matrix("S", 9, "1", "S = expm(A_c^T Ts) (init's plan)"),
    )
    if kind == "proposed":
        out += (_matrix("K_replan", 9, "1", "delta = K_replan x_s when the recovery law re-plans"),
                Tunable("N_replan", 1, "samples", 1.0, 2.0**23, False, "horizon of the re-plan, integer"))
    if ek == "eso":
        out += (_matrix("L_eso", estimator.N_STATE, "1, 1/s, 1/s^2, 1/s^3, 1/s^4",
                        "ESO gain, x += L_eso (y - y_prior) (design.estimator.eso_gain)"),)
    elif ek == "levant":
        m = next(f for f in fields(type(params.estimator)) if f.name == "L").metadata
        out += (Tunable("L", 1, m["unit"], m["lo"], m["hi"], m["lo_open"], "Levant differentiator's L"),)
    # v_abs and a_abs bound measured v and a: with an estimator the step reads neither, so no limit applies.
    out += tuple(t for t in _GUARD if ek == "measured" or t.name not in ("guard_v_abs", "guard_a_abs"))
    if kind == "proposed":
        out += _RECOVERY
    vp = params.valve
    supply = Tunable("p_s", 1, "Pa", vp.p_s_min, vp.p_s, False,
                     "supply pressure of the flow model, in the certified [valve.p_s_min, valve.p_s]")
    return out + _FRICTION + _OFFSETS + (supply,)


@dataclass(frozen=True)
class Order:
    """A cross-field relation (:data:`design.params_schema.RELATIONS`) on the parameter struct.

    Each side is an entry name of :func:`table` or a constant of the parameter file (a baked quantity,
    e.g. ``plant.y_stop``); at least one side is an entry.
    """

    lo: str | float
    hi: str | float
    relation: Relation

    def holds(self, value: dict[str, float]) -> bool:
        """Whether the order holds for these entry values (name -> value; constants are held in the order).

        Parameters
        ----------
        value : dict of str to float
            Scalar entry name -> value, in the entry's unit.

        Returns
        -------
        bool
            The relation's test (False when a side is NaN).
        """
        def side(x: str | float) -> float:
            return value[x] if isinstance(x, str) else x

        return self.relation.holds(side(self.lo), side(self.hi))

    def message(self, value: dict[str, float]) -> str:
        """The ValueError text for a violation.

        Parameters
        ----------
        value : dict of str to float
            Scalar entry name -> value, as for :meth:`holds`.

        Returns
        -------
        str
            Both sides named with their values, and why the order matters.
        """
        def side(name: str, x: str | float) -> str:
            return f"{x} = {value[x]!r}" if isinstance(x, str) else f"{name} = {x!r}"

        r = self.relation
        return (f"tunables: {side(r.lo, self.lo)} must be {'below' if r.strict else 'at most'} "
                f"{side(r.hi, self.hi)} ({r.why})")


def _entry_of(name: str) -> str | None:
    """The entry a ``section.field`` becomes in the struct, or None for a quantity that is never tunable."""
    section, _, key = name.partition(".")
    if section == "guard":
        return "guard_" + key
    if section == "recovery":
        return "rec_" + key
    if section == "controller" or (section == "plant" and key in FRICTION_NAMES):
        return key
    return None


def orders(params: Params, kind: str) -> tuple[Order, ...]:
    """The relations of :data:`~design.params_schema.RELATIONS` that constrain controller ``kind``'s struct.

    A relation applies when a side is an entry of :func:`table`; its other side is an entry or, for a
    quantity that is never tunable, the parameter file's value. A relation on a tunable quantity this
    controller does not have (the recovery law of [18]) does not apply.

    Parameters
    ----------
    params : Params
        Loaded parameters (the constants' values).
    kind : str
        "proposed" or "ism".

    Returns
    -------
    tuple of Order
        In :data:`~design.params_schema.RELATIONS` order.
    """
    names = {t.name for t in table(params, kind) if t.size == 1}
    out = []
    for rel in RELATIONS:
        sides: list[str | float] = []
        for q in (rel.lo, rel.hi):
            e = _entry_of(q)
            if e is None:
                sides.append(field_value(params, q))
            elif e in names:
                sides.append(e)
            else:
                break
        if len(sides) == 2 and any(isinstance(x, str) for x in sides):
            out.append(Order(sides[0], sides[1], rel))
    return tuple(out)


def check_orders(entries: tuple[Tunable, ...], par: np.ndarray, orders_: tuple[Order, ...]) -> None:
    """Raise if ``par`` breaks one of ``orders_`` (what the generated ``P_params_check`` tests in C).

    Parameters
    ----------
    entries : tuple of Tunable
        The struct's layout (:func:`table`).
    par : numpy.ndarray
        The values in struct order (:func:`vector`).
    orders_ : tuple of Order
        :func:`orders` of the same parameters and controller.

    Raises
    ------
    ValueError
        Naming both sides of the first relation that does not hold, with their values.
    """
    value: dict[str, float] = {}
    i = 0
    for t in entries:
        if t.size == 1:
            value[t.name] = float(par[i])
        i += t.size
    for o in orders_:
        if not o.holds(value):
            raise ValueError(o.message(value))


def values(params: Params, kind: str) -> dict[str, np.ndarray]:
    """The values of :func:`table` for these parameters, each a float array of its ``size``.

    Parameters
    ----------
    params : Params
        Loaded parameters (design/actuator.toml by default).
    kind : str
        "proposed" or "ism".

    Returns
    -------
    dict of str to numpy.ndarray
        Name -> values, matrices flattened column-major.
    """
    cp, ep, rp = params.controller, params.estimator, params.recovery
    c = nominal.chain(3, np.diag(cp.Q_diag))
    Acl, G, S = plan.sampled_loop(c, cp.Ts)

    def col(m: np.ndarray) -> np.ndarray:
        return np.asarray(m, dtype=float).flatten(order="F")

    known: dict[str, np.ndarray] = {
        "K_fb": col(c.B.T @ c.M), "E_delta": col(nominal.delta_transition(c, cp.Ts)), "A_cl": col(Acl),
        "GS": col(G @ S), "S": col(S),
    }
    if kind == "proposed":
        known["K_replan"] = col(plan.plan_gain(c, rp.t_replan, cp.Ts))
        known["N_replan"] = np.array([plan.horizon_samples(rp.t_replan, cp.Ts)])
    if ep.kind == "eso":
        known["L_eso"] = col(estimator.eso_gain(ep, cp.Ts))
    out: dict[str, np.ndarray] = {}
    for t in table(params, kind):
        if t.name in known:
            v = known[t.name]
        elif t.name.startswith("guard_"):
            v = np.array([getattr(params.guard, t.name[6:])])
        elif t.name.startswith("rec_"):
            v = np.array([getattr(rp, t.name[4:])])
        elif t.name == "L":
            v = np.array([ep.L])
        elif t.name == "p_s":
            v = np.array([params.valve.p_s])
        elif t.name in FRICTION_NAMES:
            v = np.array([getattr(params.plant, t.name)])
        else:
            v = np.array([getattr(cp, t.name)])
        if v.shape != (t.size,):
            raise RuntimeError(f"tunable {t.name}: {v.size} values for a field of {t.size}")
        bad = [float(x) for x in v if not t.admits(float(x))]
        if bad:
            raise ValueError(f"tunable {t.name} = {bad[0]!r} [{t.unit}]: allowed range is "
                             f"{'(' if t.lo_open else '['}{t.lo:g}, {t.hi:g}], finite")
        out[t.name] = v
    return out


def vector(params: Params, kind: str) -> np.ndarray:
    """All values of :func:`values` concatenated in struct order (the step's ``par`` input).

    Parameters
    ----------
    params, kind : Params, str
        The parameters and the controller whose :func:`values` are concatenated.

    Returns
    -------
    numpy.ndarray
        The ``par`` vector (sum of the entries' sizes,), each entry in its own unit
        (:func:`table`), matrices column-major.

    Raises
    ------
    ValueError
        If ``kind`` is unknown or a value is outside its entry's range.
    """
    return np.concatenate([values(params, kind)[t.name] for t in table(params, kind)])


def replaced(entries: tuple[Tunable, ...], par: np.ndarray, new: dict[str, float],
             orders_: tuple[Order, ...]) -> np.ndarray:
    """``par`` with scalar entries replaced by name, each value checked against its range and the
    result against the cross-field ``orders_`` (the checks of the generated ``P_params_check``).

    Parameters
    ----------
    entries : tuple of Tunable
        The struct's layout (:func:`table`).
    par : numpy.ndarray
        The values in struct order (:func:`vector`).
    new : dict of str to float
        Name -> value, in the entry's unit (``Tunable.unit``).
    orders_ : tuple of Order
        :func:`orders` of the same parameters and controller.

    Returns
    -------
    numpy.ndarray
        A new ``par``; ``par`` itself is not changed.

    Raises
    ------
    ValueError
        For an unknown or non-scalar name, a value outside the entry's range, or a broken order.
    """
    out = np.array(par, dtype=float)
    offset: dict[str, tuple[int, Tunable]] = {}
    i = 0
    for t in entries:
        offset[t.name] = (i, t)
        i += t.size
    if out.shape != (i,):
        raise ValueError(f"par has shape {out.shape}: the layout holds {i} values")
    for name, value in new.items():
        if name not in offset or offset[name][1].size != 1:
            scalars = [t.name for t in entries if t.size == 1]
            raise ValueError(f"tunables[{name!r}]: not a scalar run-time parameter; allowed are {scalars}")
        j, t = offset[name]
        if not t.admits(float(value)):
            raise ValueError(f"tunables[{name!r}] = {value!r} {t.unit}: allowed range is "
                             f"{'(' if t.lo_open else '['}{t.lo:g}, {t.hi:g}]")
        out[j] = float(value)
    check_orders(entries, out, orders_)
    return out


def symbols(params: Params, kind: str) -> tuple[ca.SX, dict[str, ca.SX]]:
    """A symbolic ``par`` vector and its named views (matrices reshaped, column-major).

    Parameters
    ----------
    params, kind : Params, str
        As for :func:`table` (``kind`` "proposed" or "ism"); only the table's layout is used.

    Returns
    -------
    par : casadi.SX
        The symbolic ``par`` input (sum of the entries' sizes x 1).
    named : dict of str to casadi.SX
        Entry name -> its slice of ``par``; 9-element entries reshaped to 3 x 3.

    Raises
    ------
    ValueError
        If ``kind`` is not "proposed" or "ism".
    """
    tab = table(params, kind)
    par = ca.SX.sym("par", sum(t.size for t in tab))
    named: dict[str, ca.SX] = {}
    i = 0
    for t in tab:
        v = par[i:i + t.size]
        named[t.name] = ca.reshape(v, 3, 3) if t.size == 9 else v
        i += t.size
    return par, named
