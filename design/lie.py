"""Lie derivatives, relative degree and normal form of control-affine SISO systems.

For :math:`\\dot x = f(x) + g(x) u + d(x) w`, :math:`y = h(x)` ([1]_, [2]_):

.. math::

    L_f h = \\frac{\\partial h}{\\partial x} f, \\qquad
    L_f^k h = L_f (L_f^{k-1} h), \\qquad
    r = \\min\\{k : L_g L_f^{k-1} h \\not\\equiv 0\\}

and :math:`y^{(r)} = \\Psi(x) + \\Lambda(x, w, \\dot w, \\dots) + \\Phi(x) u` with
:math:`\\Phi = L_g L_f^{r-1} h`, :math:`\\Psi = L_f^r h` (how the split between Psi and Lambda
is chosen: :mod:`design.normal_form`).

The engine is three modules of one concept each; this module gathers their public names, so
``from design.lie import ...`` and ``design.lie.<name>`` keep working:

* :mod:`design.lie_derivative`: :func:`lie`, :func:`lie_k`, :func:`relative_degree`,
  :func:`relative_degree_at`;
* :mod:`design.exact_zero`: the exact-rational zero test :func:`zero_test` (:class:`ZeroTest`)
  and :func:`is_identically_zero`;
* :mod:`design.normal_form`: :class:`NormalForm`, :func:`normal_form`,
  :func:`normal_form_with_signals`.

References
----------
.. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1
   (relative degree and normal form).
.. [2] docs/specification.md, section 3, eqs. (2)-(3): the actuator's relative
   degree 3 and :math:`\\sigma''' = \\Psi + \\Lambda + \\Phi u`.
"""

from __future__ import annotations

from design.exact_zero import MAX_EXPONENT, MAX_REDRAWS, ZeroTest, is_identically_zero, zero_test
from design.lie_derivative import lie, lie_k, relative_degree, relative_degree_at
from design.normal_form import NormalForm, normal_form, normal_form_with_signals

__all__ = [
    "MAX_EXPONENT",
    "MAX_REDRAWS",
    "NormalForm",
    "ZeroTest",
    "is_identically_zero",
    "lie",
    "lie_k",
    "normal_form",
    "normal_form_with_signals",
    "relative_degree",
    "relative_degree_at",
    "zero_test",
]
