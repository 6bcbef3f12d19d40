"""The symbolic controller: the CasADi init/step Functions of ``design.control_law`` with the state in Python.

The twin of the compiled C controller (``harness.sil.CController``) and the controller the CVODES
harness (``harness.simulate``) plugs in by default; same interface: ``init(t_F, meas[5], ref[4])``
and ``step(meas, ref) -> (u, diag)`` with ``diag`` in ``control_law.DIAG_NAMES`` order (status as a
float in the last slot).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from codegen.capi import as_vector
from design import control_law, tunable
from design import params as params_mod
from design.params import Params


class Evaluator:
    """Numeric evaluation of a CasADi Function through numpy buffers bound once.

    Same SX virtual machine as ``Function.call``, without the per-call numpy <-> DM
    conversions, which cost ~20x the evaluation itself.
    """

    def __init__(self, f: ca.Function) -> None:
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"{f.name()}: input {f.name_in(i)} is sparse; Evaluator needs dense inputs")
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._buf, self._eval = f.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args: float | np.ndarray) -> list[np.ndarray]:
        for dst, src in zip(self.args, args, strict=True):
            dst[:] = src
        self._eval()
        return [r.copy() for r in self.res]


class SymbolicController:
    """The CasADi init/step Functions of ``kind``, with the state kept in Python.

    Parameters
    ----------
    kind : str
        ``"proposed"`` or ``"ism"`` (the reference [18]), as ``control_law.build``.
    params : Params, optional
        Design parameters; default: the parameter file (``design.params.load()``).
    tunables : dict of str to float, optional
        Run-time parameters to retune (scalar entries of ``design.tunable``, e.g. ``F_c`` [N], ``p_s`` [Pa]),
        in their units; the rest keep the file's values.
    """

    def __init__(self, kind: str = "proposed", *, params: Params | None = None,
                 tunables: dict[str, float] | None = None) -> None:
        if not isinstance(kind, str):  # why: the old (params, kind) order must fail loudly, not build a default
            raise TypeError(f"kind = {type(kind).__name__}: SymbolicController(kind, *, params=...) takes the "
                            "kind first and the parameters by keyword")
        self.kind = kind
        self.ctrl = control_law.build(params if params is not None else params_mod.load(), kind)
        if tunables:
            # A retuned controller, as set_params retunes the C library: the same kernels, other par values.
            par = retuned(self.ctrl, tunables)
            init_p, step_p = Evaluator(self.ctrl.init_p), Evaluator(self.ctrl.step_p)
            self._init = lambda *a: init_p(*a, par)  # type: ignore[assignment]
            self._step = lambda *a: step_p(*a, par)  # type: ignore[assignment]
        else:
            self._init, self._step = Evaluator(self.ctrl.init), Evaluator(self.ctrl.step)
        self._x = np.zeros(len(control_law.STATE_NAMES))

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> int:
        """Initialise from the first sample.

        Parameters
        ----------
        t_F : float
            Predefined convergence time [s]; init clamps it to [t_F_min, t_F_max] (``STATUS_TF_CLAMP``).
        meas : numpy.ndarray
            Measurement, ``control_law.MEAS_NAMES`` [Pa, Pa, m/s, m, m/s^2].
        ref : numpy.ndarray
            Reference and its derivatives, ``control_law.REF_NAMES`` [m, m/s, m/s^2, m/s^3].

        Returns
        -------
        int
            The status word of init.
        """
        m = as_vector("meas", meas, len(control_law.MEAS_NAMES))
        r = as_vector("ref", ref, len(control_law.REF_NAMES))
        state, status = self._init(float(t_F), m, r)
        self._x = state
        return int(status[0])

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        """One sample (as :meth:`init` for the arguments).

        Returns
        -------
        tuple
            u [V] and the diagnostics in ``control_law.DIAG_NAMES`` order (status as a float last).
        """
        m = as_vector("meas", meas, len(control_law.MEAS_NAMES))
        r = as_vector("ref", ref, len(control_law.REF_NAMES))
        u, nxt, diag = self._step(self._x, m, r)
        self._x = nxt
        return float(u[0]), diag

    def step_full(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, dict[str, float], int]:
        """One sample: (u [V], diagnostics by name, status word)."""
        u, d = self.step(meas, ref)
        return u, dict(zip(control_law.DIAG_NAMES, (float(v) for v in d), strict=True)), int(d[-1])

    @property
    def x(self) -> np.ndarray:
        """The controller state vector (a copy), ``control_law.STATE_NAMES`` order."""
        return self._x.copy()

    @x.setter
    def x(self, value: np.ndarray) -> None:
        self._x = as_vector("x", value, len(control_law.STATE_NAMES)).copy()


def retuned(ctrl: control_law.Controller, tunables: dict[str, float]) -> np.ndarray:
    """The controller's ``par`` vector with scalar tunables replaced, each checked against its range.

    Parameters
    ----------
    ctrl : design.control_law.Controller
        The built controller (its ``tunables`` table and default ``par``).
    tunables : dict of str to float
        Name -> value, in the entry's unit (``design.tunable.Tunable.unit``).

    Returns
    -------
    numpy.ndarray
        The new ``par``.

    Raises
    ------
    ValueError
        For an unknown or non-scalar name, or a value outside the entry's range.
    """
    return tunable.replaced(ctrl.tunables, ctrl.par, tunables, ctrl.orders)
