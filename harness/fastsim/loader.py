"""Loading a compiled fast simulator and running it: :class:`FastSim` (ctypes) and :class:`FastRun` (results).

The library is called through ctypes on CasADi's C API (casadi.external would convert the inputs to
DM, which costs more than the run): one call from Python simulates one run.
"""

from __future__ import annotations

import ctypes
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from design import tunable
from design.params import Params
from harness import metrics as run_metrics

from .cache import CACHE_DIR, compile_library
from .layout import NOISE_NAMES, PARAM_NAMES, Config, c_param_names, input_names, n_force


@dataclass(frozen=True)
class FastRun:
    """One run of the fast simulator. ``rec``: (n_samples / decimation, len(rec_names)), SI units."""

    rec: np.ndarray
    final: np.ndarray
    rec_names: tuple[str, ...]
    state_names: tuple[str, ...]
    Ts: float
    t_F: float

    def r(self, name: str) -> np.ndarray:
        """A recorded column by name (see :func:`rec_names`)."""
        return self.rec[:, self.rec_names.index(name)]

    def acc(self, name: str) -> float:
        """A final state entry / accumulator by name (see :func:`state_names`)."""
        return float(self.final[self.state_names.index(name)])

    @property
    def t(self) -> np.ndarray:
        return self.r("t")

    @property
    def y(self) -> np.ndarray:
        return self.r("y")

    @property
    def sim_failed(self) -> bool:
        """True if a sample failed a :data:`SIM_FAIL_CRITERIA` check: the run's figures are not data."""
        return self.acc("n_sim_fail") > 0

    def metrics(self) -> dict[str, float]:
        """The figures of harness.metrics (as ``harness.simulate.metrics``), from the every-sample accumulators.

        Returns
        -------
        dict
            ``harness.metrics.METRIC_NAMES`` [m, V, V^2 s, s, Pa] (NaN for all of them when the
            simulator failed: a blown-up integration is never kept as a result), and the failure
            record: ``sim_failure`` (1.0 or 0.0), ``n_sim_fail`` (failing samples), ``t_sim_fail`` (time
            of the first one [s], NaN if none), ``sim_fail_bits`` (criteria it failed, see
            ``describe_sim_fail``) and ``n_nonfinite`` (samples with a non-finite plant state).
        """
        nan = float("nan")
        m = run_metrics.finish({n: self.acc(n) for n in run_metrics.ACC_NAMES}, self.Ts)
        failed = self.sim_failed
        if failed:
            # why: libm fmax/fmin drop NaN, so after a blow-up the accumulators hold finite but meaningless
            # values (e.g. the largest |y| before the state went NaN); none of them describes the controller.
            m = dict.fromkeys(m, nan)
        k_fail = self.acc("k_sim_fail")
        m.update(sim_failure=1.0 if failed else 0.0, n_sim_fail=self.acc("n_sim_fail"),
                 t_sim_fail=k_fail * self.Ts if k_fail >= 0 else nan, sim_fail_bits=self.acc("sim_fail_bits"),
                 n_nonfinite=self.acc("n_nonfinite"))
        return m


class FastSim:
    """A loaded fast-simulator library; construct with :meth:`load` (compile + load) or :meth:`from_path`.

    Each process loads its own copy (casadi Functions are not pickled): pass the library path.
    """

    def __init__(self, lib: Path | str) -> None:
        lib = Path(lib)
        meta = json.loads((lib.parent / "meta.json").read_text())
        self.lib = lib
        self.config = Config(**meta["config"])
        self.Ts = float(meta["Ts"])
        self.state_names = tuple(meta["state_names"])
        self.rec_names = tuple(meta["rec_names"])
        self.par = np.array(meta.get("par", []), dtype=float)  # the controller's par of the parameter file
        self.tunables = tuple((str(n), int(k)) for n, k in meta.get("tunables", []))
        if (tuple(meta["param_names"]) != c_param_names(self.config)
                or tuple(meta["noise_names"]) != input_names(self.config)):
            raise ValueError(f"{lib}: built for another input layout; rebuild it")
        self._zeros: np.ndarray | None = None
        self._bind(lib)

    def _bind(self, lib: Path) -> None:
        # ctypes on the generated C API, not casadi.external: converting a 12 x 20000 numpy array to
        # a DM costs more than the simulation itself (28 ms vs 17 ms for 20 s).
        dll = ctypes.CDLL(str(lib))
        self._dll = dll
        ci = ctypes.c_longlong
        dll.fastsim_run_sparsity_in.restype = ctypes.POINTER(ci)
        dll.fastsim_run_sparsity_out.restype = ctypes.POINTER(ci)
        dll.fastsim_run_sparsity_in.argtypes = dll.fastsim_run_sparsity_out.argtypes = [ci]

        def shape(sp: ctypes._Pointer) -> tuple[int, int]:
            nrow, ncol = int(sp[0]), int(sp[1])
            # CasADi writes dense patterns compactly as {nrow, ncol, 1} (a CCS colind starts with 0).
            if int(sp[2]) != 1 and int(sp[2 + ncol]) != nrow * ncol:
                raise ValueError(f"{lib}: expected dense inputs/outputs")
            return nrow, ncol

        self._in_shapes = [shape(dll.fastsim_run_sparsity_in(i)) for i in range(3)]
        self._out_shapes = [shape(dll.fastsim_run_sparsity_out(i)) for i in range(2)]
        sz = [ci() for _ in range(4)]
        dll.fastsim_run_work(*[ctypes.byref(v) for v in sz])
        n_arg, n_res, n_iw, n_w = (int(v.value) for v in sz)
        self._arg = (ctypes.c_void_p * max(n_arg, 3))()
        self._res = (ctypes.c_void_p * max(n_res, 2))()
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        dll.fastsim_run.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        dll.fastsim_run.restype = ctypes.c_int

    def call(self, pc: np.ndarray, par: np.ndarray, Wt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Call the generated function on (C parameters, controller par, n x nw inputs): (X_final, REC n_rec x m)."""
        pc = np.ascontiguousarray(pc, dtype=float)
        par = np.ascontiguousarray(par, dtype=float)
        Wt = np.ascontiguousarray(Wt, dtype=float)  # row-major n x nw is the column-major nw x n it reads
        if (pc.size != self._in_shapes[0][0] or par.size != self._in_shapes[1][0]
                or Wt.shape != self._in_shapes[2][::-1]):
            raise ValueError(f"inputs {pc.shape}, {par.shape}, {Wt.shape}: expected {self._in_shapes}")
        Xf = np.zeros(self._out_shapes[0][0])
        REC = np.zeros(self._out_shapes[1][::-1])
        self._arg[0], self._arg[1], self._arg[2] = pc.ctypes.data, par.ctypes.data, Wt.ctypes.data
        self._res[0], self._res[1] = Xf.ctypes.data, REC.ctypes.data
        if self._dll.fastsim_run(self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data, 0):
            raise RuntimeError(f"{self.lib}: fastsim_run returned an error")
        return Xf, REC.T

    def retuned(self, params: Params, tunables: dict[str, float]) -> np.ndarray:
        """The controller's ``par`` with scalar tunables replaced (``design.tunable.replaced``).

        Parameters
        ----------
        params : Params
            The parameter file the library was built for (the tunables' ranges).
        tunables : dict of str to float
            Name -> value in the entry's unit, e.g. ``{"F_c": 50.0, "p_s": 6e5}``.

        Raises
        ------
        ValueError
            A name that is not a scalar tunable, a value outside its range, a broken cross-field order
            (``design.tunable.orders``), or ``params`` whose layout is not the library's.
        """
        entries = tunable.table(params, self.config.kind)
        if tuple((t.name, t.size) for t in entries) != self.tunables:
            raise ValueError(f"{self.lib}: built for another run-time parameter layout than these params")
        return tunable.replaced(entries, self.par, tunables, tunable.orders(params, self.config.kind))

    @classmethod
    def load(cls, params: Params, cfg: Config, cache_dir: Path = CACHE_DIR) -> FastSim:
        """Compile (or reuse from the cache) and load the simulator for ``cfg``."""
        return cls(compile_library(params, cfg, cache_dir))

    @classmethod
    def from_path(cls, lib: Path | str) -> FastSim:
        """Load an already compiled library (what a worker process does)."""
        return cls(lib)

    @property
    def duration(self) -> float:
        return self.config.n_samples * self.Ts

    def inputs(self, p: np.ndarray, noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The generated code's inputs for ``p`` (:data:`PARAM_NAMES`): C parameters, (n x nw) array.

        Rows of the array are samples, columns :func:`input_names`.
        """
        p = np.asarray(p, dtype=float).ravel()
        if p.size != len(PARAM_NAMES):
            raise ValueError(f"p has {p.size} entries: expected {len(PARAM_NAMES)} ({', '.join(PARAM_NAMES)})")
        cfg = self.config
        n = cfg.n_samples
        if noise is None:
            if self._zeros is None:
                self._zeros = np.zeros((n, len(NOISE_NAMES)))
            noise = self._zeros
        noise = np.asarray(noise, dtype=float)
        if noise.shape != (n, len(NOISE_NAMES)):
            raise ValueError(f"noise shape {noise.shape}: expected {(n, len(NOISE_NAMES))}")
        P = dict(zip(PARAM_NAMES, p, strict=True))
        d = P["delay"]
        if not (d == int(d) and 0 <= d <= cfg.max_delay):
            raise ValueError(f"delay = {d!r} samples: allowed are the integers 0 .. {cfg.max_delay} "
                             f"(Config.max_delay of this library)")
        Ts = self.Ts
        P.update(ref_rot_c=np.cos(P["ref_omega"] * Ts), ref_rot_s=np.sin(P["ref_omega"] * Ts),
                 F_rot_c=np.cos(P["F_omega"] * Ts), F_rot_s=np.sin(P["F_omega"] * Ts))
        for j in range(1, n_force(cfg)):
            tau = j * Ts / cfg.max_substeps / 2.0  # the finest stage grid (see n_force)
            P[f"F_tau_c{j}"], P[f"F_tau_s{j}"] = np.cos(P["F_omega"] * tau), np.sin(P["F_omega"] * tau)
        return np.array([P[k] for k in c_param_names(cfg)]), noise

    def run(self, p: np.ndarray, noise: np.ndarray | None = None, par: np.ndarray | None = None) -> FastRun:
        """Simulate one run with runtime inputs ``p`` (:data:`PARAM_NAMES`), ``noise`` (n_samples x 3,
        :data:`NOISE_NAMES`; None: zero) and the controller's ``par`` (None: the parameter file's,
        :attr:`par`; :meth:`retuned` or ``design.tunable.vector`` of other parameters)."""
        pc, Wt = self.inputs(p, noise)
        Xf, REC = self.call(pc, self.par if par is None else par, Wt)
        return FastRun(rec=REC.T, final=Xf, rec_names=self.rec_names,
                       state_names=self.state_names, Ts=self.Ts, t_F=float(p[PARAM_NAMES.index("t_F")]))
