"""Software-in-the-loop: the compiled C controller through ctypes, and its symbolic twin.

Both classes have the interface ``harness.simulate`` expects:
``init(t_F, meas[5], ref[4])`` and ``step(meas, ref) -> (u, diag)`` with ``diag`` a
numpy array in ``control_law.DIAG_NAMES`` order (status as a float in the last slot,
as the CasADi Function returns it). ``step_full`` also gives a dict and the status
word; ``x`` is the controller state vector.

The C side is ``build/<cc>/libpneu3smc.so``, compiled from generated/ on first use
(``codegen.build.ensure_built``); the ctypes bindings are ``codegen.capi``'s, built from the
layout the generator renders the header from. The library's default parameters come from one
parameter file: ``CController(kind, params=p)`` checks that generated/ was made from ``p``
(by digest) and refuses otherwise; ``retune`` switches the tunable ones at run time.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

from codegen import build, capi
from codegen.generate import TARGETS
from design import control_law
from design.params import Params
from harness.symbolic import Evaluator, SymbolicController  # noqa: F401  (re-exported)

PREFIX = {t.kind: t.prefix for t in TARGETS}
DIAG_FIELDS = tuple(n for n in control_law.DIAG_NAMES if n != "status")


@lru_cache(maxsize=8)
def load(cc: str | None = None, path: Path | None = None) -> tuple[ctypes.CDLL, Path]:
    """The shared library (built if stale) and its include directory."""
    if path is None:
        lib = build.ensure_built(cc)
        return ctypes.CDLL(str(lib.shared)), lib.include
    path = Path(path)
    return ctypes.CDLL(str(path)), path.parent / "include"


class CController(capi.CController):
    """The compiled double C controller ``kind`` ("proposed" or "ism") of generated/ through ctypes.

    Parameters
    ----------
    kind : str
        "proposed" or "ism".
    cc : str, optional
        Host compiler of the build (default: the first of ``codegen.build.COMPILERS`` found).
    lib_path : Path, optional
        A shared library to load instead of building generated/.
    params : Params, optional
        The parameters generated/ must have been made from (checked by digest; default the TOML).
    """

    def __init__(self, kind: str = "proposed", *, cc: str | None = None, lib_path: Path | None = None,
                 params: Params | None = None) -> None:
        dll, _ = load(cc, lib_path)
        super().__init__(dll, kind, params=params)
