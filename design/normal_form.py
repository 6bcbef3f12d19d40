"""Normal form of a control-affine SISO system with an exogenous disturbance.

For :math:`\\dot x = f(x) + g(x) u + d(x) w`, :math:`y = h(x)` of relative degree r [1]_:

.. math::

    y^{(r)} = \\Psi(x) + \\Lambda(x, w, \\dot w, \\dots) + \\Phi(x) u, \\qquad
    \\Phi = L_g L_f^{r-1} h, \\quad \\Psi = L_f^r h

The disturbance terms come from extending the state with the exogenous chain
:math:`w_0 = w, \\dot w_i = w_{i+1}` and differentiating along the extended drift.

Which part of :math:`y^{(r)}` counts as :math:`\\Psi` and which as :math:`\\Lambda` is a design
choice: :func:`normal_form` uses the model of every state derivative (:math:`\\Psi = L_f^r h`),
:func:`normal_form_with_signals` uses an available (measured or estimated) signal for the derivative
of chosen state components in the last differentiation, which moves the part of the disturbance
that signal already contains out of :math:`\\Lambda`.

Units: with h in [h] and u in [u], Psi and Lambda are in [h]/s^r, Phi in [h]/(s^r [u]); for the
actuator (h = y, r = 3, u in V) m/s^3 and (m/s^3)/V, the paper's eq. (3) [2]_.

References
----------
.. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1 (normal form).
.. [2] docs/specification.md, section 3, eq. (3).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca

from design.exact_zero import is_identically_zero, zero_test
from design.lie_derivative import lie, lie_k, relative_degree


@dataclass(frozen=True)
class NormalForm:
    """Output derivatives up to the relative degree and the normal-form terms.

    Units below for an output h in [h] and an input u in [u]; the actuator's (h = y in m,
    u in V, r = 3) in parentheses.

    Attributes
    ----------
    r : int
        Relative degree (dimensionless; 3).
    lf : tuple of casadi.SX
        ``lf[k]`` = :math:`L_f^k h`, k = 0..r, in [h]/s^k (m, m/s, m/s^2, m/s^3).
    lglf : tuple of casadi.SX
        ``lglf[k]`` = :math:`L_g L_f^k h`, k = 0..r-1, in [h]/(s^(k+1) [u]).
    Phi : casadi.SX
        :math:`L_g L_f^{r-1} h`, in [h]/(s^r [u]) ((m/s^3)/V).
    Psi : casadi.SX
        :math:`L_f^r h` (:func:`normal_form`); with signals (:func:`normal_form_with_signals`)
        the w-free part of :math:`y^{(r)}`, in x and ``signals``; [h]/s^r (m/s^3).
    Lambda : casadi.SX
        Disturbance part of :math:`y^{(r)}`, in ``w`` (w and its derivatives); [h]/s^r (m/s^3).
    w : casadi.SX
        Exogenous symbols ``[w, w', ..., w^{(r-1)}]``, r x 1, in [w]/s^i (F_ext: N, N/s, N/s^2).
    signals : casadi.SX
        Symbols of the available signals, shape (len(available), 1), each in the unit of the
        derivative it stands for (acceleration a: m/s^2); empty (0 x 1) when the
        model of every state derivative is used.
    available : tuple of int
        ``available[j]`` = index i of the state component whose derivative
        :math:`\\dot x_i` the signal ``signals[j]`` stands for (ascending); ``()`` for the model.

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1.
    """

    r: int
    lf: tuple[ca.SX, ...]
    lglf: tuple[ca.SX, ...]
    Phi: ca.SX
    Psi: ca.SX
    Lambda: ca.SX
    w: ca.SX
    signals: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    available: tuple[int, ...] = ()


def _extended(f: ca.SX, g: ca.SX, d: ca.SX, x: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Extended state :math:`[x; w]`, drift :math:`[f + d w_0; w_1; ...; w_{r-1}; 0]` and input field.

    The chain :math:`\\dot w_i = w_{i+1}` ends with :math:`\\dot w_{r-1} := 0`, never reached
    because at most r derivatives are taken.
    """
    xe = ca.vertcat(x, w)
    fe = ca.vertcat(f + d * w[0], w[1:], 0) if w.numel() > 1 else ca.vertcat(f + d * w[0], 0)
    ge = ca.vertcat(g, ca.SX.zeros(w.numel()))
    return xe, fe, ge


def normal_form(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, d: ca.SX | None = None) -> NormalForm:
    """Relative degree and :math:`\\Phi, \\Psi, \\Lambda` of :math:`y^{(r)}`.

    The disturbance direction ``d`` (optional) carries an exogenous signal w;
    Lambda is expressed in the symbols ``w[i]`` = :math:`w^{(i)}`.

    Parameters
    ----------
    f, g, h, x : casadi.SX
        As for :func:`~design.lie_derivative.relative_degree`: drift in [x]/s, input field in
        [x]/(s [u]), scalar output in [h] and state symbols (actuator, eq. (1): h = y in m,
        x = [p_N, p_P, v, y] in Pa, Pa, m/s, m).
    d : casadi.SX, optional
        Disturbance direction, n x 1, in [x]/(s [w]) (actuator: [0, 0, -1/M, 0] in (m/s^2)/N).

    Returns
    -------
    NormalForm
        r, the Lie derivatives, Phi in [h]/(s^r [u]) and Psi, Lambda in [h]/s^r (actuator:
        (m/s^3)/V and m/s^3, eq. (3)).

    Raises
    ------
    ValueError
        As :func:`~design.lie_derivative.relative_degree` does; or if u appears in a derivative
        below the r-th once w acts (the relative degree along the extended drift differs).

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1.
    .. [2] docs/specification.md, section 3, eq. (3): Phi, Psi, Lambda of the actuator.
    """
    r = relative_degree(f, g, h, x)
    lf = tuple(lie_k(h, f, x, k) for k in range(r + 1))
    lglf = tuple(lie(lf[k], g, x) for k in range(r))
    w = ca.SX.sym("w", max(r, 1))
    if d is None:
        return NormalForm(r=r, lf=lf, lglf=lglf, Phi=lglf[r - 1], Psi=lf[r], Lambda=ca.SX(0), w=w)
    xe, fe, ge = _extended(f, g, d, x, w)
    ye = h
    for k in range(r):
        if k < r - 1 and not is_identically_zero(lie(ye, ge, xe), xe):
            raise ValueError(f"normal form: u appears in y^({k + 1}) once w acts; relative degree differs from {r}")
        ye = lie(ye, fe, xe)
    # Lambda is what w adds; subtracting the same graph at w = 0 makes Lambda(w=0) exactly 0.
    Psi = lf[r]
    Lambda = ca.simplify(ye - ca.substitute(ye, w, ca.SX.zeros(w.numel())))
    return NormalForm(r=r, lf=lf, lglf=lglf, Phi=lglf[r - 1], Psi=Psi, Lambda=Lambda, w=w)


def normal_form_with_signals(f: ca.SX, g: ca.SX, h: ca.SX, x: ca.SX, d: ca.SX | None = None,
                             available: Mapping[int, ca.SX] | None = None) -> NormalForm:
    """Normal form in which available signals replace the model of chosen state derivatives.

    The last differentiation of the output is taken along the true motion of the
    extended state :math:`[x; w]`, with the chain :math:`\\dot w_j = w_{j+1}`:

    .. math::

        y^{(r)} = \\frac{d}{dt} L_{f_e}^{r-1} h(x, w)
                = \\sum_i \\frac{\\partial L_{f_e}^{r-1} h}{\\partial x_i} \\dot x_i
                + \\sum_j \\frac{\\partial L_{f_e}^{r-1} h}{\\partial w_j} w_{j+1},
        \\qquad
        \\dot x_i = \\begin{cases} s_i & i \\in \\mathcal A \\\\
                                   f_i + g_i u + d_i w_0 & i \\notin \\mathcal A \\end{cases}

    where :math:`f_e = [f + d w_0; w_1; \\dots]` and :math:`s_i` is the signal (measured or
    estimated) that stands for :math:`\\dot x_i`, i in the set :math:`\\mathcal A` of available
    components. The signal contains whatever drives :math:`\\dot x_i`, the disturbance
    :math:`d_i w_0` included, so that part leaves :math:`\\Lambda`. Splitting
    :math:`y^{(r)} = \\Psi(x, s) + \\Lambda(x, s, w, \\dot w, \\dots) + \\Phi(x) u`:

    .. math::

        \\Phi = L_g L_f^{r-1} h, \\qquad
        \\Psi = L_{f_s} L_f^{r-1} h = y^{(r)}\\big|_{u = 0,\\, w = 0}, \\qquad
        \\Lambda = y^{(r)}\\big|_{u = 0} - \\Psi

    with :math:`f_s` the drift f whose entries :math:`i \\in \\mathcal A` are replaced by
    :math:`s_i`. Only the last derivative uses the signals: :math:`y, \\dots, y^{(r-1)}` and the
    relative degree are those of :func:`normal_form`. For every signal :math:`g_i \\equiv 0` is
    required (checked with :func:`zero_test`): a signal for a derivative that contains u would
    hide the input, and Phi would no longer be the u coefficient. Then Phi is unchanged.
    With ``available`` empty the result is :func:`normal_form`'s (:math:`\\Psi = L_f^r h`).
    A signal for a component that :math:`L_{f_e}^{r-1} h` does not depend on is allowed and
    simply does not appear.

    Parameters
    ----------
    f, g, h, x, d : casadi.SX
        As for :func:`normal_form`: drift [x]/s, input field [x]/(s [u]), output [h], state
        symbols [x], optional disturbance direction [x]/(s [w]).
    available : mapping of int to casadi.SX, optional
        ``{i: s_i}``: state index i (0 <= i < n) to a scalar, purely symbolic SX that is
        none of x's symbols, in the unit of :math:`\\dot x_i` (acceleration for i = 2 of the
        actuator: m/s^2); distinct signals for distinct indices. Default: none.

    Returns
    -------
    NormalForm
        ``Psi`` in x and ``signals``, ``Lambda`` in w (and x, signals if the disturbance
        direction depends on them), ``signals`` = the symbols ordered by ascending index,
        ``available`` = those indices.

    Raises
    ------
    ValueError
        For an index out of range, a signal that is not one fresh scalar symbol, a signal used
        for two indices, or a component with :math:`g_i \\not\\equiv 0`; and as
        :func:`normal_form` does (relative degree).

    References
    ----------
    .. [1] A. Isidori, *Nonlinear Control Systems*, 3rd ed., Springer, 1995, section 4.1
       (normal form, :math:`y^{(r)} = L_f^r h + L_g L_f^{r-1} h\\, u`).
    """
    base = normal_form(f, g, h, x, d)
    avail = dict(available or {})
    if not avail:
        return base
    n = x.numel()
    for i in avail:
        if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n:
            raise ValueError(f"available[{i!r}]: not a state index; allowed are the integers 0..{n - 1}")
    seen: dict[str, int] = {}
    for i in sorted(avail):
        s = ca.SX(avail[i])
        if s.numel() != 1 or not s.is_symbolic():
            raise ValueError(f"available[{i}]: the signal must be one scalar symbol (ca.SX.sym); got {s}")
        if ca.depends_on(s, x) or ca.depends_on(s, base.w):
            raise ValueError(f"available[{i}]: the signal {s} is a state or disturbance symbol; use a fresh symbol")
        if s.name() in seen:
            raise ValueError(f"available[{i}]: the signal {s} is already used for available[{seen[s.name()]}]")
        seen[s.name()] = i
        gi = zero_test(g[i], x)
        if not gi.zero:
            raise ValueError(f"available[{i}]: g[{i}] is not identically zero, so the signal for dx_{i}/dt would "
                             "contain u and hide the input; allowed are components with g_i = 0")
    idx = tuple(sorted(avail))
    sig = ca.vertcat(*(ca.SX(avail[i]) for i in idx))
    r, w = base.r, base.w
    # Drift with the available derivatives replaced by their signals.
    fs = ca.vertcat(*(ca.SX(avail[i]) if i in avail else f[i] for i in range(n)))
    Psi = lie(base.lf[r - 1], fs, x)
    if d is None:
        return NormalForm(r=r, lf=base.lf, lglf=base.lglf, Phi=base.Phi, Psi=Psi, Lambda=ca.SX(0), w=w,
                          signals=sig, available=idx)
    # The same along the extended drift: a signal replaces f_i + d_i w0 (it contains the disturbance).
    xe, fe, _ = _extended(f, g, d, x, w)
    fes = ca.vertcat(*(ca.SX(avail[i]) if i in avail else fe[i] for i in range(n)), fe[n:])
    yr = lie(lie_k(h, fe, xe, r - 1), fes, xe)
    Lambda = ca.simplify(yr - ca.substitute(yr, w, ca.SX.zeros(w.numel())))
    return NormalForm(r=r, lf=base.lf, lglf=base.lglf, Phi=base.Phi, Psi=Psi, Lambda=Lambda, w=w, signals=sig,
                      available=idx)
