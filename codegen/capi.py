"""ctypes bindings of the generated C API, built from the layout the generator writes.

Every struct mirror comes from :func:`codegen.generate.layout`, the table the header is
rendered from, so the two cannot drift apart; every function gets explicit argtypes and
restype. :class:`CController` has the interface ``harness.simulate`` expects
(``init(t_F, meas[5], ref[4])``, ``step(meas, ref) -> (u, diag)``), for the double library
(generated/) and for the float one (``codegen.single``), whose symbols carry ``_f32``.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from codegen.generate import ID_LEN, READY_WORD, REALS, TARGETS, params_digest
from codegen.layout import Field, layout
from design import control_law
from design import params as params_mod
from design.params import Params

PREFIX = {t.kind: t.prefix for t in TARGETS}
CTYPE = {"double": ctypes.c_double, "float": ctypes.c_float}


def _struct(name: str, fields: list[tuple[str, type]]) -> type[ctypes.Structure]:
    return type(name, (ctypes.Structure,), {"_fields_": fields})


def as_vector(name: str, v: np.ndarray | list[float], n: int) -> np.ndarray:
    """``v`` (any shape with ``n`` entries) as a float vector.

    Parameters
    ----------
    name : str
        The argument's name, for the error.
    v : array_like
        The values (any shape).
    n : int
        How many there must be.

    Returns
    -------
    numpy.ndarray
        Shape (n,), float.

    Raises
    ------
    ValueError
        Naming ``name``, the expected count and the shape given.
    """
    try:
        return np.asarray(v, dtype=float).reshape(n)
    except ValueError:
        raise ValueError(f"{name}: expected {n} numbers, got shape {np.shape(v)}") from None


class CApi:
    """The structs and functions of one controller in a loaded library.

    Parameters
    ----------
    dll : ctypes.CDLL
        The loaded library.
    params : Params
        The parameters the library was generated from (they fix the layout).
    kind : str
        "proposed" or "ism".
    real : str
        "double" or "float".
    """

    def __init__(self, dll: ctypes.CDLL, params: Params, kind: str, real: str = "double") -> None:
        if real not in REALS:
            raise ValueError(f"real = {real!r}: allowed values are {list(REALS)}")
        if kind not in PREFIX:
            raise ValueError(f"kind = {kind!r}: allowed values are {sorted(PREFIX)}")
        self.prefix = p = PREFIX[kind]
        self.real = real
        rt = CTYPE[real]
        lay = layout(params, kind)
        self.layout = lay

        def fields(fs: tuple[Field, ...]) -> list[tuple[str, type]]:
            return [(f.name, rt * f.size if f.size > 1 else rt) for f in fs]

        x_fields = [f for f in lay.x if not f.integer] + [f for f in lay.x if f.integer]  # as P.h orders them

        self.Meas = _struct(f"{p}_meas", fields(lay.meas))
        self.Ref = _struct(f"{p}_ref", fields(lay.ref))
        self.X = _struct(f"{p}_x", [(f.name, ctypes.c_uint32) if f.integer else (f.name, rt * f.size if f.size > 1
                                                                                        else rt) for f in x_fields])
        self.Params = _struct(f"{p}_params", fields(lay.par))
        self.State = _struct(f"{p}_state", [("x", self.X), ("par", ctypes.POINTER(self.Params)),
                                            ("ready", ctypes.c_uint32)])
        self.Output = _struct(f"{p}_output", [*fields(lay.out), ("status", ctypes.c_uint32)])
        self.Identity = _struct(f"{p}_identity", [
            ("generator_version", ctypes.c_char * ID_LEN), ("casadi_version", ctypes.c_char * ID_LEN),
            ("params_digest", ctypes.c_char * ID_LEN), ("real_bits", ctypes.c_uint32), ("state_bytes", ctypes.c_uint32),
            ("ops_normal", ctypes.c_uint32), ("ops_full", ctypes.c_uint32)])
        sym = p if real == "double" else f"{p}_f32"
        P = ctypes.POINTER
        u32 = ctypes.c_uint32
        self.init = self._fn(dll, f"{sym}_init", u32, [P(self.State), P(self.Params), rt, P(self.Meas), P(self.Ref)])
        self.set_params = self._fn(dll, f"{sym}_set_params", u32, [P(self.State), P(self.Params)])
        self.step = self._fn(dll, f"{sym}_step", u32, [P(self.State), P(self.Meas), P(self.Ref), P(self.Output)])
        self.params_check = self._fn(dll, f"{sym}_params_check", u32, [P(self.Params)])
        self.x_reals = self._fn(dll, f"{sym}_x_reals", u32, [P(self.X), P(rt)])
        self.identify = self._fn(dll, f"{sym}_identify", P(self.Identity), [])
        self.params_default = self.Params.in_dll(dll, f"{sym}_params_default")

    @staticmethod
    def _fn(dll: ctypes.CDLL, name: str, restype: type, argtypes: list[type]) -> ctypes._CFuncPtr:
        f = dll[name]  # a new function object: getattr(dll, name) is shared by every binding of the library
        f.restype, f.argtypes = restype, argtypes
        return f


def params_struct(api: CApi, values: dict[str, np.ndarray]) -> ctypes.Structure:
    """A ``P_params`` filled from ``design.tunable.values`` (name -> array).

    Parameters
    ----------
    api : CApi
        The controller's bindings (its layout names the fields).
    values : dict of str to numpy.ndarray
        Entry name -> values, each in its entry's unit (``design.tunable.table``), matrices
        column-major.

    Returns
    -------
    ctypes.Structure
        A new ``P_params``.

    Raises
    ------
    ValueError
        If an entry has the wrong number of values.
    """
    out = api.Params()
    for f in api.layout.par:
        v = np.asarray(values[f.name], dtype=float).reshape(-1)
        if v.size != f.size:
            raise ValueError(f"params.{f.name}: expected {f.size} values, got {v.size}")
        if f.size == 1:
            setattr(out, f.name, float(v[0]))
        else:
            getattr(out, f.name)[:] = [float(x) for x in v]
    return out


class CController:
    """A compiled C controller through ctypes, with the interface of ``harness.simulate``.

    Parameters
    ----------
    dll : ctypes.CDLL
        The loaded library (generated/ built by ``codegen.build``, or the float build).
    kind : str
        "proposed" or "ism".
    params : Params, optional
        The parameters the library was generated from (checked against the library's digest);
        default: design/actuator.toml.
    real : str
        "double" or "float": inputs are rounded to it at the call, outputs widened back.
    """

    def __init__(self, dll: ctypes.CDLL, kind: str = "proposed", *, params: Params | None = None,
                 real: str = "double") -> None:
        params = params if params is not None else params_mod.load()
        self.kind = kind
        self.api = api = CApi(dll, params, kind, real)
        self.prefix = api.prefix
        ident = api.identify().contents
        if ident.params_digest.decode() != params_digest(params):
            raise ValueError(f"{api.prefix}: library generated for parameter digest "
                             f"{ident.params_digest.decode()}, not {params_digest(params)} of "
                             f"{params.source or 'these parameters'}; regenerate: `python -m codegen --params FILE`")
        self._dll = dll  # keep the library loaded as long as the controller lives
        self.par = api.Params()
        ctypes.memmove(ctypes.byref(self.par), ctypes.byref(api.params_default), ctypes.sizeof(self.par))  # a copy
        self._state, self._meas, self._ref, self._out = api.State(), api.Meas(), api.Ref(), api.Output()
        self._sp, self._mp, self._rp, self._op, self._pp = (
            ctypes.byref(o) for o in (self._state, self._meas, self._ref, self._out, self.par))
        rt = CTYPE[real]
        # numpy views on the structs' memory: one vector copy per call instead of a setattr per field.
        dt = np.float64 if real == "double" else np.float32
        nm, nr, nx = len(control_law.MEAS_NAMES), len(control_law.REF_NAMES), len(control_law.STATE_NAMES)
        self._mv = np.frombuffer((rt * nm).from_buffer(self._meas), dtype=dt)
        self._rv = np.frombuffer((rt * nr).from_buffer(self._ref), dtype=dt)
        self._ov = np.frombuffer((rt * len(api.layout.out)).from_buffer(self._out), dtype=dt)
        self._xr = (rt * nx)()  # the state as P_x_reals gives it
        self._xv = np.frombuffer(self._xr, dtype=dt)
        self._xp = ctypes.byref(self._state.x)

    def _load_inputs(self, meas: np.ndarray, ref: np.ndarray) -> None:
        self._mv[:] = as_vector("meas", meas, len(control_law.MEAS_NAMES))
        self._rv[:] = as_vector("ref", ref, len(control_law.REF_NAMES))

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> int:
        """Initialise from the first sample with ``self.par``; returns the status word.

        Parameters
        ----------
        t_F : float
            Predefined convergence time [s] (clamped by the library to [T_F_MIN, T_F_MAX]).
        meas : numpy.ndarray
            Measurements [p_N, p_P, v, y, a] (5,) [Pa, Pa, m/s, m, m/s^2].
        ref : numpy.ndarray
            Reference [y_ref, dy_ref, ddy_ref, dddy_ref] (4,) [m, m/s, m/s^2, m/s^3].

        Returns
        -------
        int
            ``P_init``'s status word (``P_STATUS_*`` bits).

        Raises
        ------
        ValueError
            If ``meas`` or ``ref`` does not have 5 or 4 entries.
        """
        self._load_inputs(meas, ref)
        return int(self.api.init(self._sp, self._pp, float(t_F), self._mp, self._rp))

    def retune(self, values: dict[str, np.ndarray]) -> int:
        """Set the parameters (name -> values, as ``design.tunable.values``) through ``P_set_params``.

        Parameters
        ----------
        values : dict of str to numpy.ndarray
            Entry name -> values, each in its entry's unit (``design.tunable.table``).

        Returns
        -------
        int
            ``P_set_params``'s status word: 0 if accepted (``self.par`` then holds them), else the
            rejection bits (e.g. ``P_STATUS_PARAM_INVALID``) and the old parameters stay.

        Raises
        ------
        ValueError
            If an entry has the wrong number of values.
        """
        new = params_struct(self.api, values)
        status = int(self.api.set_params(self._sp, ctypes.byref(new)))
        if status == 0:
            self.par = new  # the state points at it: keep it alive
            self._pp = ctypes.byref(self.par)
        return status

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        """One sample: (u [V], diag in DIAG_NAMES order, status as float last).

        Parameters
        ----------
        meas, ref : numpy.ndarray
            This sample's measurements and reference, laid out as for :meth:`init`.

        Returns
        -------
        u : float
            Control voltage [V], saturated to [-U_MAX, U_MAX].
        diag : numpy.ndarray
            The diagnostics in ``DIAG_NAMES`` order with their ``DIAG_UNITS`` (sigma [m], ...,
            u_raw [V]), the status word last (as a float).

        Raises
        ------
        ValueError
            On wrongly sized inputs (the check of :meth:`init`).
        """
        self._load_inputs(meas, ref)
        status = self.api.step(self._sp, self._mp, self._rp, self._op)
        diag = np.empty(len(control_law.DIAG_NAMES))
        diag[:-1] = self._ov[1:]
        diag[-1] = float(status)
        return float(self._ov[0]), diag

    def step_full(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, dict[str, float], int]:
        """One sample: (u [V], diagnostics by name, status word).

        Parameters
        ----------
        meas, ref : numpy.ndarray
            Passed on to :meth:`step` unchanged.

        Returns
        -------
        u : float
            Control voltage [V].
        diag : dict of str to float
            ``DIAG_NAMES`` -> value, in ``DIAG_UNITS``.
        status : int
            The status word (``P_STATUS_*`` bits).

        Raises
        ------
        ValueError
            From :meth:`step`.
        """
        u, d = self.step(meas, ref)
        return u, dict(zip(control_law.DIAG_NAMES, (float(v) for v in d), strict=True)), int(self._out.status)

    @property
    def x(self) -> np.ndarray:
        """The controller state vector (a copy, widened to double), STATE_NAMES order, from ``P_x_reals``."""
        self.api.x_reals(self._xp, self._xr)
        return self._xv.astype(float)

    @x.setter
    def x(self, value: np.ndarray) -> None:
        """Set the state directly (tests start from arbitrary states) after a successful init.

        Parameters
        ----------
        value : numpy.ndarray
            The state in ``STATE_NAMES`` order with its ``STATE_UNITS`` (16,).

        Raises
        ------
        ValueError
            If the state is not initialised, ``value`` has the wrong size, or an integer field (k, N_F,
            mode: ``uint32_t``) is not a whole number in [0, 2^32).
        """
        if self._state.ready != READY_WORD:
            raise ValueError(f"{self.prefix}: the state is not initialised (ready = {self._state.ready:#x}); "
                             "call init first, then set x")
        v = as_vector("x", value, len(control_law.STATE_NAMES))
        off = 0
        for f in self.api.layout.x:
            part = v[off:off + f.size]
            off += f.size
            if f.integer:
                n = float(part[0])
                if not (0.0 <= n < 2.0**32 and n == np.floor(n)):
                    raise ValueError(f"x.{f.name} = {n!r}: an integer field (uint32_t), allowed whole numbers "
                                     "in [0, 4294967295]")
                setattr(self._state.x, f.name, int(n))
            elif f.size > 1:
                getattr(self._state.x, f.name)[:] = [float(c) for c in part]
            else:
                setattr(self._state.x, f.name, float(part[0]))


def library(path: Path | str) -> ctypes.CDLL:
    """Load a shared library by path.

    Parameters
    ----------
    path : Path or str
        The shared library (e.g. built by ``codegen.build``).

    Returns
    -------
    ctypes.CDLL
        The loaded library.
    """
    return ctypes.CDLL(str(path))
