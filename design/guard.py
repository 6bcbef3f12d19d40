"""The step's input guard and the point where it evaluates its model.

:func:`validate` checks every measurement and reference field against ``[guard]`` before the
law uses it; :func:`model_point` clamps the plant state to the certified domain. The logic
helpers fold constant operands, so the normal path's kernel (``design.control_law``, where
the verdict makes ok, mode and contact constants) loses the branches it never takes.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

import casadi as ca

from design.params import Params
from design.signals import (
    MEAS_NAMES,
    REF_NAMES,
    STATUS_MEAS_NONFINITE,
    STATUS_MEAS_RANGE,
    STATUS_PRESSURE_BAND,
    STATUS_REF_INVALID,
    STATUS_STROKE,
)


def bits(*flags: tuple[ca.SX, int]) -> ca.SX:
    """The status word with each flag's bit set where its condition holds.

    Parameters
    ----------
    *flags : tuple of (casadi.SX, int)
        (condition, bit) pairs: a 0/1 condition and its status bit (``design.signals.STATUS_*``,
        distinct powers of 2).

    Returns
    -------
    casadi.SX
        The sum of the bits whose condition holds (a float-valued bit mask, dimensionless).
    """
    total = ca.SX(0)
    for cond, bit in flags:
        total = total + ca.if_else(cond, float(bit), 0.0)
    return total


def finite(v: ca.SX, limit: float = sys.float_info.max) -> ca.SX:
    """Whether ``v`` is finite and within +/- ``limit``.

    Parameters
    ----------
    v : casadi.SX
        The value to check (any unit).
    limit : float, optional
        Bound on abs(v) in the unit of v; default the largest double, so only NaN and +/-Inf fail.

    Returns
    -------
    casadi.SX
        1 where abs(v) <= limit, 0 otherwise (and for NaN).
    """
    # NaN fails every comparison, so this is false for NaN and +/-Inf; CasADi's
    # generated C keeps it (it folds x == x, not fabs(x) <= limit).
    return ca.fabs(v) <= limit


def _all(conds: list[ca.SX]) -> ca.SX:
    out = conds[0]
    for c in conds[1:]:
        out = ca.logic_and(out, c)
    return out


# Logic that folds a constant operand, so the normal path's kernel (constant ok, mode, contact)
# loses the branches it never takes; with symbolic operands these are CasADi's own ops.
def _fold(a: ca.SX, b: ca.SX, dominant: int, op: Any) -> ca.SX:
    """``op(a, b)``, or folded: ``dominant`` (0 for and, 1 for or) if a constant operand equals it, else the other."""
    for x, y in ((a, b), (b, a)):
        if x.is_constant():
            return ca.SX(dominant) if x.is_zero() == (dominant == 0) else y
    return op(a, b)


def land(a: ca.SX, b: ca.SX) -> ca.SX:
    """Logical and of ``a`` and ``b``, folded when either is a constant.

    Parameters
    ----------
    a, b : casadi.SX
        0/1 conditions (symbolic or constant).

    Returns
    -------
    casadi.SX
        a and b: 0 if either is the constant 0, the other operand if one is a nonzero constant.
    """
    return _fold(a, b, 0, ca.logic_and)


def lor(a: ca.SX, b: ca.SX) -> ca.SX:
    """Logical or of ``a`` and ``b``, folded like :func:`land`.

    Parameters
    ----------
    a, b : casadi.SX
        The two conditions, as for :func:`land`.

    Returns
    -------
    casadi.SX
        a or b: 1 if either is a nonzero constant, the other operand if one is the constant 0.
    """
    return _fold(a, b, 1, ca.logic_or)


def lnot(a: ca.SX) -> ca.SX:
    """Logical not of ``a``, folded when it is a constant.

    Parameters
    ----------
    a : casadi.SX
        A 0/1 condition (symbolic or constant).

    Returns
    -------
    casadi.SX
        not a (the constant 1 or 0 when a is a constant).
    """
    if a.is_constant():
        return ca.SX(1) if a.is_zero() else ca.SX(0)
    return ca.logic_not(a)


@dataclass(frozen=True)
class Guard:
    """Validated inputs: fault flags, and inputs replaced by safe values when bad."""

    meas_ok: ca.SX
    ref_ok: ca.SX
    bits: ca.SX
    meas: ca.SX
    ref: ca.SX


def measured_fields(params: Params) -> tuple[int, ...]:
    """Indices into MEAS_NAMES the configured step reads: v and a only when they are measured.

    Parameters
    ----------
    params : Params
        Loaded parameters; ``params.estimator.kind`` decides.

    Returns
    -------
    tuple of int
        (0, 1, 2, 3, 4) = p_N, p_P, v, y, a for "measured"; else (0, 1, 3) = p_N, p_P, y.
    """
    return (0, 1, 2, 3, 4) if params.estimator.kind == "measured" else (0, 1, 3)


def read(params: Params, meas: ca.SX) -> ca.SX:
    """The measurement vector with the fields the configuration does not read set to 0.

    Parameters
    ----------
    params : Params
        Loaded parameters (see :func:`measured_fields`).
    meas : casadi.SX
        Measurements [p_N, p_P, v, y, a] [Pa, Pa, m/s, m, m/s^2].

    Returns
    -------
    casadi.SX
        The same vector (5 x 1, same units) with the unread fields replaced by 0.
    """
    used = measured_fields(params)
    return ca.vertcat(*[meas[i] if i in used else ca.SX(0) for i in range(len(MEAS_NAMES))])


def validate(params: Params, meas: ca.SX, ref: ca.SX, g: Any = None) -> Guard:
    """Check every measurement and reference field before the law uses it.

    A bad field never reaches the arithmetic: the law runs on safe stand-ins
    (rest at the nominal pressure) and the caller's output is replaced by the
    fallback, so no NaN or Inf can enter the output or the state. Fields the
    configuration does not read (v and a with an estimator) are not checked: they
    are replaced by 0 and cannot reach the law. ``g``: the guard limits (default
    ``params.guard``; symbols when they are run-time parameters).

    Parameters
    ----------
    params : Params
        Loaded parameters (the estimator kind decides which fields are read).
    meas : casadi.SX
        Measurements [p_N, p_P, v, y, a] [Pa, Pa, m/s, m, m/s^2].
    ref : casadi.SX
        Reference [y_ref, dy_ref, ddy_ref, dddy_ref] [m, m/s, m/s^2, m/s^3].
    g : Guard or object with the same fields, optional
        Limits p_lo, p_hi [Pa], y_abs [m], v_abs [m/s], a_abs [m/s^2] and the reference bounds
        y_ref_abs [m], dy_ref_abs [m/s], ddy_ref_abs [m/s^2], dddy_ref_abs [m/s^3]; default
        ``params.guard``.

    Returns
    -------
    Guard
        meas_ok, ref_ok (0/1), the status bits (``STATUS_MEAS_NONFINITE``, ``STATUS_PRESSURE_BAND``,
        ``STATUS_STROKE``, ``STATUS_MEAS_RANGE``, ``STATUS_REF_INVALID``), and meas, ref: the inputs
        when both are good (unread fields 0), else the stand-ins (both chambers at
        (p_lo + p_hi) / 2 [Pa], at rest; reference 0).
    """
    g = params.guard if g is None else g
    used = measured_fields(params)
    nonfinite = ca.logic_not(_all([finite(meas[i]) for i in used]))
    band = ca.logic_not(_all([ca.logic_and(meas[i] >= g.p_lo, meas[i] <= g.p_hi) for i in (0, 1)]))
    stroke = ca.logic_not(ca.fabs(meas[3]) <= g.y_abs)
    rng = (ca.logic_not(ca.logic_and(ca.fabs(meas[2]) <= g.v_abs, ca.fabs(meas[4]) <= g.a_abs)) if 4 in used
           else ca.SX(0))
    limits = (g.y_ref_abs, g.dy_ref_abs, g.ddy_ref_abs, g.dddy_ref_abs)
    ref_bad = ca.logic_not(_all([ca.fabs(ref[i]) <= limits[i] for i in range(len(REF_NAMES))]))
    meas_ok = ca.logic_not(ca.logic_or(ca.logic_or(nonfinite, band), ca.logic_or(stroke, rng)))
    ref_ok = ca.logic_not(ref_bad)
    p_safe = 0.5 * (g.p_lo + g.p_hi)
    safe_meas = ca.vertcat(p_safe, p_safe, 0.0, 0.0, 0.0)
    safe_ref = ca.SX.zeros(len(REF_NAMES))
    ok_num = ca.logic_not(nonfinite)
    word = bits((nonfinite, STATUS_MEAS_NONFINITE), (ca.logic_and(band, ok_num), STATUS_PRESSURE_BAND),
                (ca.logic_and(stroke, ok_num), STATUS_STROKE),
                (ca.logic_and(rng, ok_num), STATUS_MEAS_RANGE), (ref_bad, STATUS_REF_INVALID))
    ok = ca.logic_and(meas_ok, ref_ok)
    return Guard(meas_ok=meas_ok, ref_ok=ref_ok, bits=word,
                 meas=ca.if_else(ok, read(params, meas), safe_meas), ref=ca.if_else(ok, ref, safe_ref))


def model_point(params: Params, x: ca.SX, p_s: ca.SX | float | None = None) -> ca.SX:
    """The plant state where the step evaluates its model: x = [p_N, p_P, v, y] with the
    pressures clamped to the model band (``design.certificate.model_band``: [domain.p_min, domain.p_max]
    [Pa], or the certified sub-band) and y to [-domain.y_max, domain.y_max] [m].

    The certificate (``design.certificate``) bounds Phi from below on that box, so the clamp
    carries the bound to every input the guard accepts. v is left as estimated: Phi does not
    depend on it and Psi's v terms are physics, not a fit.

    Parameters
    ----------
    params : Params
        Loaded parameters; ``params.domain`` gives p_min, p_max [Pa] and y_max [m].
    x : casadi.SX
        Plant state [p_N, p_P, v, y] [Pa, Pa, m/s, m] (eq. (1) order).
    p_s : casadi.SX or float, optional
        The model's supply pressure [Pa]: no chamber is above it, and the scaled supply polynomial
        (``design.plant.supply_flows``) is fitted up to it only. Default: no such bound.

    Returns
    -------
    casadi.SX
        The clamped state (4 x 1) [Pa, Pa, m/s, m].

    References
    ----------
    .. [1] The paper, eqs. (1), (3); docs/specification.md, sections 2-3
       (operating domain, Phi and the relative-degree certificate).
    """
    from design.certificate import model_band  # the certificate decides the band; it does not import the guard

    dom = params.domain
    p_lo, p_hi = model_band(params)
    if p_s is not None:
        p_hi = ca.fmin(p_hi, p_s)

    def clip(v: ca.SX, lo: float, hi: float) -> ca.SX:
        return ca.fmin(ca.fmax(v, lo), hi)

    return ca.vertcat(clip(x[0], p_lo, p_hi), clip(x[1], p_lo, p_hi), x[2], clip(x[3], -dom.y_max, dom.y_max))
