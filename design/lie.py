"""Lie derivatives, relative degree and normal form of control-affine SISO systems.

For :math:`\\dot x = f(x) + g(x) u + d(x) w`, :math:`y = h(x)`:

.. math::

    L_f h = \\frac{\\partial h}{\\partial x} f, \\qquad
    L_f^k h = L_f (L_f^{k-1} h), \\qquad
    r = \\min\\{k : L_g L_f^{k-1} h \\not\\equiv 0\\}

and :math:`y^{(r)} = \\Psi(x) + \\Lambda(x, w, \\dot w, \\dots) + \\Phi(x) u` with
:math:`\\Phi = L_g L_f^{r-1} h`, :math:`\\Psi = L_f^r h`. The disturbance
terms come from extending the state with the exogenous chain
:math:`w_0 = w, \\dot w_i = w_{i+1}` and differentiating along the extended drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


def lie(expr: ca.SX, field: ca.SX, x: ca.SX) -> ca.SX:
    """Lie derivative :math:`L_{field}\\, expr = (\\partial expr/\\partial x)\\, field`."""
    return ca.mtimes(ca.jacobian(expr, x), field)


def lie_k(expr: ca.SX, field: ca.SX, x: ca.SX, k: int) -> ca.SX:
    """k-fold Lie derivative :math:`L_{field}^k expr` (k >= 0)."""
    if k < 0:
        raise ValueError(f"k = {k}: allowed range is k >= 0")
    for _ in range(k):
        expr = lie(expr, field, x)
    return expr


def is_identically_zero(expr: ca.SX) -> bool:
    """True when ``expr`` is zero as an expression, not merely at sample points.

    CasADi folds constants and drops structural zeros, so an expression that
    is zero for every x simplifies to the constant 0 here.
    """
    e = ca.simplify(ca.SX(expr))
    return bool(e.nnz() == 0 or e.is_zero())


@dataclass(frozen=True)
class NormalForm:
    """Output derivatives up to the relative degree and the normal-form terms.

    Attributes
    ----------
    r : relative degree
    lf : ``lf[k]`` = :math:`L_f^k h`, k = 0..r
    lglf : ``lglf[k]`` = :math:`L_g L_f^k h`, k = 0..r-1
    Phi : :math:`L_g L_f^{r-1} h`
    Psi : :math:`L_f^r h`
    Lambda : disturbance part of :math:`y^{(r)}`, in ``w`` (w and its derivatives)
    w : exogenous symbols ``[w, w', ..., w^{(r-1)}]``
    """

    r: int
    lf: tuple[ca.SX, ...]
    lglf: tuple[ca.SX, ...]
    Phi: ca.SX
    Psi: ca.SX
    Lambda: ca.SX
    w: ca.SX


def relative_degree(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, max_order: int | None = None) -> int:
    """Generic relative degree: the first k with :math:`L_g L_f^{k-1} h \\not\\equiv 0`.

    Raises
    ------
    ValueError
        If :math:`L_g L_f^{k} h \\equiv 0` for every k < max_order (default n):
        the output is not influenced by the input.
    """
    n = x.numel()
    max_order = n if max_order is None else max_order
    lfh = h
    for k in range(max_order):
        if not is_identically_zero(lie(lfh, g, x)):
            return k + 1
        lfh = lie(lfh, f, x)
    raise ValueError(f"relative degree: L_g L_f^k h is identically zero for all k < {max_order}; u does not reach y")


def relative_degree_at(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, x0: list[float], tol: float = 0.0) -> int | None:
    """Relative degree at the point ``x0``, or None where it is not well defined.

    It is defined at x0 when :math:`L_g L_f^{k} h \\equiv 0` near x0 for k < r-1
    and :math:`L_g L_f^{r-1} h(x0) \\ne 0`.
    """
    r = relative_degree(f, g, h, x)
    val = float(ca.Function("lglf", [x], [lie(lie_k(h, f, x, r - 1), g, x)])(x0))
    return r if abs(val) > tol else None


def normal_form(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, d: ca.SX | None = None) -> NormalForm:
    """Relative degree and :math:`\\Phi, \\Psi, \\Lambda` of :math:`y^{(r)}`.

    The disturbance direction ``d`` (optional) carries an exogenous signal w;
    Lambda is expressed in the symbols ``w[i]`` = :math:`w^{(i)}`.
    """
    r = relative_degree(f, g, h, x)
    lf = tuple(lie_k(h, f, x, k) for k in range(r + 1))
    lglf = tuple(lie(lf[k], g, x) for k in range(r))
    w = ca.SX.sym("w", max(r, 1))
    if d is None:
        return NormalForm(r=r, lf=lf, lglf=lglf, Phi=lglf[r - 1], Psi=lf[r], Lambda=ca.SX(0), w=w)
    # Extended state [x; w]: drift f + d w0, chain w_i' = w_{i+1} (w_r := 0 is never reached
    # because only r derivatives are taken).
    xe = ca.vertcat(x, w)
    fe = ca.vertcat(f + d * w[0], w[1:], 0) if r > 1 else ca.vertcat(f + d * w[0], 0)
    ge = ca.vertcat(g, ca.SX.zeros(w.numel()))
    ye = h
    for k in range(r):
        if k < r - 1 and not is_identically_zero(lie(ye, ge, xe)):
            raise ValueError(f"normal form: u appears in y^({k + 1}) once w acts; relative degree differs from {r}")
        ye = lie(ye, fe, xe)
    # Lambda is what w adds; subtracting the same graph at w = 0 makes Lambda(w=0) exactly 0.
    Psi = lf[r]
    Lambda = ca.simplify(ye - ca.substitute(ye, w, ca.SX.zeros(w.numel())))
    return NormalForm(r=r, lf=lf, lglf=lglf, Phi=lglf[r - 1], Psi=Psi, Lambda=Lambda, w=w)
