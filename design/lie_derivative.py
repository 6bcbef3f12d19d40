"""Lie derivatives and the relative degree of a control-affine SISO system.

For :math:`\\dot x = f(x) + g(x) u`, :math:`y = h(x)` ([1]_, [2]_):

.. math::

    L_f h = \\frac{\\partial h}{\\partial x} f, \\qquad
    L_f^k h = L_f (L_f^{k-1} h), \\qquad
    r = \\min\\{k : L_g L_f^{k-1} h \\not\\equiv 0\\}

Units: a Lie derivative along a vector field carries the unit of the expression times that of
the field divided by the state's: along the drift f (unit of :math:`\\dot x`) each derivative
adds 1/s, so :math:`L_f^k h` is in [h]/s^k and :math:`L_g L_f^{k-1} h` in [h]/(s^k [u]).

References
----------
.. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1
   (Lie derivative, relative degree).
.. [2] docs/specification.md, section 3, eqs. (2)-(3) (relative degree 3 of the actuator).
"""

from __future__ import annotations

import casadi as ca

from design.exact_zero import is_identically_zero


def lie(expr: ca.SX, field: ca.SX, x: ca.SX) -> ca.SX:
    """Lie derivative :math:`L_{field}\\, expr = (\\partial expr/\\partial x)\\, field`.

    Parameters
    ----------
    expr : casadi.SX
        Scalar or column expression in ``x``, unit [E] (e.g. h = y in m).
    field : casadi.SX
        Vector field, n x 1, unit [x]/s per component for a drift (f: Pa/s, Pa/s, m/s^2, m/s for
        the actuator), [x]/(s V) for the input field g.
    x : casadi.SX
        State symbols, n x 1 (actuator: [p_N, p_P, v, y] in Pa, Pa, m/s, m).

    Returns
    -------
    casadi.SX
        :math:`(\\partial expr/\\partial x)\\, field`, same rows as ``expr``; unit [E]/s along a drift,
        [E]/(s V) along the input field.

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1.
    """
    return ca.mtimes(ca.jacobian(expr, x), field)


def lie_k(expr: ca.SX, field: ca.SX, x: ca.SX, k: int) -> ca.SX:
    """k-fold Lie derivative :math:`L_{field}^k expr` (k >= 0).

    Parameters
    ----------
    expr : casadi.SX
        Expression in ``x``, unit [E].
    field : casadi.SX
        Vector field, n x 1, unit [x]/s (see :func:`lie`).
    x : casadi.SX
        State symbols, n x 1.
    k : int
        Number of derivatives, k >= 0 (dimensionless); k = 0 returns ``expr`` itself.

    Returns
    -------
    casadi.SX
        :math:`L_{field}^k expr`, unit [E]/s^k along a drift (k = 3, h = y: m/s^3).

    Raises
    ------
    ValueError
        If k < 0.
    """
    if k < 0:
        raise ValueError(f"k = {k}: allowed range is k >= 0")
    for _ in range(k):
        expr = lie(expr, field, x)
    return expr


def relative_degree(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, max_order: int | None = None) -> int:
    """Generic relative degree: the first k with :math:`L_g L_f^{k-1} h \\not\\equiv 0`.

    Each :math:`L_g L_f^{k} h` goes through :func:`~design.exact_zero.zero_test`, which never reports
    a true zero as nonzero, so r is never underestimated; overestimation needs a
    false "zero", of probability at most ``p_false_zero`` per test.

    Parameters
    ----------
    f : casadi.SX
        Drift, n x 1, unit [x]/s (actuator, eq. (1): Pa/s, Pa/s, m/s^2, m/s).
    g : casadi.SX
        Input field, n x 1, unit [x]/(s [u]) (actuator: Pa/(s V), Pa/(s V), 0, 0).
    h : casadi.SX
        Scalar output in x, unit [h] (actuator: y in m).
    x : casadi.SX
        State symbols, n x 1 (actuator: [p_N, p_P, v, y] in Pa, Pa, m/s, m).
    max_order : int, optional
        Largest relative degree searched (dimensionless); default n = ``x.numel()``.

    Returns
    -------
    int
        The relative degree r, 1 <= r <= max_order (dimensionless; 3 for the actuator).

    Raises
    ------
    ValueError
        If :math:`L_g L_f^{k} h \\equiv 0` for every k < max_order (default n):
        the output is not influenced by the input; or from :func:`~design.exact_zero.zero_test`, if a
        Lie derivative that ``ca.simplify`` does not fold is not rational.

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1.
    .. [2] docs/specification.md, section 3 (r = 3 for the actuator, eqs. (2)-(3)).
    """
    n = x.numel()
    max_order = n if max_order is None else max_order
    lfh = h
    for k in range(max_order):
        if not is_identically_zero(lie(lfh, g, x), x):
            return k + 1
        lfh = lie(lfh, f, x)
    raise ValueError(f"relative degree: L_g L_f^k h is identically zero for all k < {max_order}; u does not reach y")


def relative_degree_at(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, x0: list[float], tol: float = 0.0) -> int | None:
    """Relative degree at the point ``x0``, or None where it is not well defined.

    It is defined at x0 when :math:`L_g L_f^{k} h \\equiv 0` near x0 for k < r-1
    and :math:`L_g L_f^{r-1} h(x0) \\ne 0`. The identically-zero part is decided
    by :func:`relative_degree` (hence :func:`~design.exact_zero.zero_test`).

    Parameters
    ----------
    f, g, h, x : casadi.SX
        Drift [x]/s, input field [x]/(s [u]), output [h] and state symbols, as for
        :func:`relative_degree`.
    x0 : list of float
        The point, one value per state in the unit of that state (actuator: Pa, Pa, m/s, m).
    tol : float, optional
        :math:`|L_g L_f^{r-1} h(x_0)|` must exceed this, in [h]/(s^r [u]) (actuator: (m/s^3)/V).

    Returns
    -------
    int or None
        r (dimensionless) where :math:`|L_g L_f^{r-1} h(x_0)| > tol`, else None.

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1
       (relative degree at a point).
    """
    r = relative_degree(f, g, h, x)
    val = float(ca.Function("lglf", [x], [lie(lie_k(h, f, x, r - 1), g, x)])(x0))
    return r if abs(val) > tol else None
