"""Software-in-the-loop: the compiled C controller through ctypes, and its symbolic twin.

Both classes have the interface ``harness.simulate`` expects:
``init(t_F, meas[5], ref[4])`` and ``step(meas, ref) -> (u, diag)`` with ``diag`` a
numpy array in ``control_law.DIAG_NAMES`` order (status as a float in the last slot,
as the CasADi Function returns it). ``step_full`` also gives a dict and the status
word; ``x`` is the controller state vector.

The C side is ``build/<cc>/libpneu3smc.so``, compiled from generated/ on first use
(``codegen.build.ensure_built``). The ctypes mirrors of the structs are built from
the same name tuples the generator uses, and their sizes from the header. The C has
its parameters baked in: ``CController(kind, params=p)`` checks that generated/ was
made from ``p`` (by digest) and refuses otherwise.
"""

from __future__ import annotations

import ctypes
import re
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from codegen import build
from codegen.build import header_sizes
from codegen.generate import TARGETS, params_digest
from design import control_law
from design import params as params_mod
from design.params import Params

PREFIX = {t.kind: t.prefix for t in TARGETS}
DIAG_FIELDS = tuple(n for n in control_law.DIAG_NAMES if n != "status")


def _check_kind(kind: str) -> str:
    if kind not in PREFIX:
        raise ValueError(f"kind = {kind!r}: allowed values are {sorted(PREFIX)}")
    return PREFIX[kind]


def _vector(name: str, v: np.ndarray | list[float], n: int) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers, got shape {np.shape(v)}")
    return a


def _struct(name: str, fields: list[tuple[str, type]]) -> type[ctypes.Structure]:
    """A ctypes.Structure class mirroring a C struct with these fields, in order."""
    return type(name, (ctypes.Structure,), {"_fields_": fields})


def _doubles(obj: ctypes.Structure, n: int) -> np.ndarray:
    """The first n doubles of a struct as a writable numpy view (the fields are all double there)."""
    return np.ctypeslib.as_array((ctypes.c_double * n).from_buffer(obj))


class CApi:
    """ctypes view of one prefix's API in a loaded library."""

    def __init__(self, dll: ctypes.CDLL, header: Path, prefix: str) -> None:
        sz = header_sizes(header, prefix)
        if sz["NX"] != len(control_law.STATE_NAMES):
            raise RuntimeError(f"{header}: {prefix.upper()}_NX = {sz['NX']} but design.control_law has "
                               f"{len(control_law.STATE_NAMES)} states; generated/ is stale: run `make codegen`")
        dbl = ctypes.c_double
        self.Meas = _struct(f"{prefix}_meas", [(n, dbl) for n in control_law.MEAS_NAMES])
        self.Ref = _struct(f"{prefix}_ref", [(n, dbl) for n in control_law.REF_NAMES])
        self.State = _struct(f"{prefix}_state", [
            ("x", dbl * sz["NX"]), ("w", dbl * sz["SZ_W"]), ("iw", ctypes.c_longlong * sz["SZ_IW"])])
        self.Output = _struct(f"{prefix}_output", [("u", dbl), *((n, dbl) for n in DIAG_FIELDS),
                                                   ("status", ctypes.c_uint32)])
        self.init = getattr(dll, f"{prefix}_init")
        self.init.argtypes = [ctypes.POINTER(self.State), dbl, ctypes.POINTER(self.Meas), ctypes.POINTER(self.Ref)]
        self.init.restype = ctypes.c_uint32
        self.step = getattr(dll, f"{prefix}_step")
        self.step.argtypes = [ctypes.POINTER(self.State), ctypes.POINTER(self.Meas), ctypes.POINTER(self.Ref),
                              ctypes.POINTER(self.Output)]
        self.step.restype = ctypes.c_uint32


@lru_cache(maxsize=8)
def load(cc: str | None = None, path: Path | None = None) -> tuple[ctypes.CDLL, Path]:
    """The shared library (built if stale) and its include directory."""
    if path is None:
        lib = build.ensure_built(cc)
        return ctypes.CDLL(str(lib.shared)), lib.include
    path = Path(path)
    return ctypes.CDLL(str(path)), path.parent / "include"


class CController:
    """The compiled C controller ``kind`` ("proposed" or "ism") through ctypes."""

    def __init__(self, kind: str = "proposed", *, cc: str | None = None, lib_path: Path | None = None,
                 params: Params | None = None) -> None:
        self.kind = kind
        self.prefix = _check_kind(kind)
        dll, include = load(cc, lib_path)
        header = include / f"{self.prefix}.h"
        if params is not None:  # the C has its parameters baked in: refuse to stand in for others
            m = re.search(r"digest ([0-9a-f]+)\.", header.read_text())
            if m is None or m.group(1) != params_digest(params):
                raise ValueError(f"{header}: generated for parameter digest {m.group(1) if m else '?'}, "
                                 f"not {params_digest(params)} of {params.source or 'these parameters'}; "
                                 "regenerate with `python -m codegen --params FILE`")
        self.api = CApi(dll, header, self.prefix)
        self._state = self.api.State()
        self._meas, self._ref, self._out = self.api.Meas(), self.api.Ref(), self.api.Output()
        self._sp, self._mp, self._rp, self._op = (ctypes.byref(o) for o in (self._state, self._meas, self._ref,
                                                                             self._out))
        # numpy views on the structs' memory: one vector copy per call instead of a setattr per field.
        self._mv = _doubles(self._meas, len(control_law.MEAS_NAMES))
        self._rv = _doubles(self._ref, len(control_law.REF_NAMES))
        self._ov = _doubles(self._out, 1 + len(DIAG_FIELDS))  # u, then the diag fields; status follows
        self._xv = np.ctypeslib.as_array(self._state.x)

    def _load_inputs(self, meas: np.ndarray, ref: np.ndarray) -> None:
        self._mv[:] = _vector("meas", meas, len(control_law.MEAS_NAMES))
        self._rv[:] = _vector("ref", ref, len(control_law.REF_NAMES))

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> int:
        """Initialise from the first sample; returns the status word."""
        self._load_inputs(meas, ref)
        return int(self.api.init(self._sp, float(t_F), self._mp, self._rp))

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        """One sample: (u [V], diag in DIAG_NAMES order, status as float last)."""
        self._load_inputs(meas, ref)
        status = self.api.step(self._sp, self._mp, self._rp, self._op)
        diag = np.empty(len(control_law.DIAG_NAMES))
        diag[:-1] = self._ov[1:]
        diag[-1] = float(status)
        return float(self._ov[0]), diag

    def step_full(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, dict[str, float], int]:
        """One sample: (u [V], diagnostics by name, status word)."""
        u, d = self.step(meas, ref)
        return u, dict(zip(control_law.DIAG_NAMES, (float(v) for v in d), strict=True)), int(self._out.status)

    @property
    def x(self) -> np.ndarray:
        """The controller state vector (a copy), STATE_NAMES order."""
        return self._xv.copy()

    @x.setter
    def x(self, value: np.ndarray) -> None:
        """Set the state directly (tests start from arbitrary states)."""
        self._xv[:] = _vector("x", value, len(control_law.STATE_NAMES))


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
    """The CasADi init/step Functions of ``kind``, with the state kept in Python."""

    def __init__(self, kind: str = "proposed", *, params: Params | None = None) -> None:
        _check_kind(kind)
        self.kind = kind
        self.ctrl = control_law.build(params if params is not None else params_mod.load(), kind)
        self._init, self._step = Evaluator(self.ctrl.init), Evaluator(self.ctrl.step)
        self._x = np.zeros(len(control_law.STATE_NAMES))

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> int:
        m = _vector("meas", meas, len(control_law.MEAS_NAMES))
        r = _vector("ref", ref, len(control_law.REF_NAMES))
        state, status = self._init(float(t_F), m, r)
        self._x = state
        return int(status[0])

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        m = _vector("meas", meas, len(control_law.MEAS_NAMES))
        r = _vector("ref", ref, len(control_law.REF_NAMES))
        u, nxt, diag = self._step(self._x, m, r)
        self._x = nxt
        return float(u[0]), diag

    def step_full(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, dict[str, float], int]:
        u, d = self.step(meas, ref)
        return u, dict(zip(control_law.DIAG_NAMES, (float(v) for v in d), strict=True)), int(d[-1])

    @property
    def x(self) -> np.ndarray:
        return self._x.copy()

    @x.setter
    def x(self, value: np.ndarray) -> None:
        self._x = _vector("x", value, len(control_law.STATE_NAMES)).copy()
