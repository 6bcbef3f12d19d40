"""The driver's record protocol (codegen/pil/driver.c): input records out, answer lines back, bits exact."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from codegen.pil.common import NDIAG, NIN, NX


def _bits(values: np.ndarray, precision: str) -> np.ndarray:
    """IEEE-754 bit patterns of ``values`` rounded to ``precision`` (float: round to nearest, as a C cast)."""
    a = np.asarray(values, dtype=np.float64)
    if precision == "double":
        return a.view(np.uint64)
    with np.errstate(over="ignore"):  # beyond FLT_MAX -> +/-Inf, as the IEEE conversion (and ctypes) does
        return a.astype(np.float32).view(np.uint32)


def _width(precision: str) -> int:
    return 16 if precision == "double" else 8


def _record(kind: str, n: int, reals: np.ndarray, precision: str) -> str:
    w = _width(precision)
    b = _bits(np.asarray(reals, dtype=np.float64), precision)
    fields = "".join(f" {int(v):0{w}x}" for v in b)
    fields += f" {0:0{w}x}" * (NIN - len(b))
    return f"{kind} {n:08x}{fields}\n"


def init_record(t_F: float, meas: np.ndarray, ref: np.ndarray, precision: str) -> str:
    """The driver's ``I`` record.

    Parameters
    ----------
    t_F : float
        Predefined convergence time [s].
    meas : numpy.ndarray
        meas[5] (Pa, Pa, m/s, m, m/s^2).
    ref : numpy.ndarray
        ref[4] (m, m/s, m/s^2, m/s^3).
    precision : str
        "double" or "float": the bit patterns' width (inputs rounded to float like a C cast).

    Returns
    -------
    str
        One fixed-length line.
    """
    return _record("I", 0, np.concatenate([[t_F], meas, ref]), precision)


def step_record(meas: np.ndarray, ref: np.ndarray, precision: str, reps: int = 1) -> str:
    """The driver's ``S`` record.

    Parameters
    ----------
    meas : numpy.ndarray
        meas[5] (Pa, Pa, m/s, m, m/s^2).
    ref : numpy.ndarray
        ref[4] (m, m/s, m/s^2, m/s^3).
    precision : str
        "double" or "float".
    reps : int
        Repetitions from the same state, for the instruction count (1 .. 1000).

    Returns
    -------
    str
        One fixed-length line.
    """
    if not 1 <= reps <= 1000:
        raise ValueError(f"reps = {reps!r}: allowed range is 1 .. 1000")
    return _record("S", reps, np.concatenate([meas, ref]), precision)


def records(t_F: float, meas: np.ndarray, ref: np.ndarray, precision: str, reps: int = 1,
            calibrate: int = 0) -> str:
    """The whole input file: optional calibration, init from the first sample, one step per sample, quit.

    The harness initialises with the first sample and steps that same sample next; so does this.

    Parameters
    ----------
    t_F : float
        Predefined convergence time [s].
    meas : numpy.ndarray
        meas[N, 5] (Pa, Pa, m/s, m, m/s^2).
    ref : numpy.ndarray
        ref[N, 4] (m, m/s, m/s^2, m/s^3).
    precision : str
        "double" or "float".
    reps : int
        Repetitions per step record.
    calibrate : int
        Iterations of the calibration loop (2 instructions each); 0: no calibration record.

    Returns
    -------
    str
    """
    out = [_record("C", calibrate, np.zeros(0), precision)] if calibrate else []
    out.append(init_record(t_F, meas[0], ref[0], precision))
    out += [step_record(m, r, precision, reps) for m, r in zip(meas, ref, strict=True)]
    out.append(_record("Q", 0, np.zeros(0), precision))
    return "".join(out)


@dataclass
class Output:
    """The driver's answer to one input file, as bit patterns and values."""

    precision: str
    init_status: int = 0
    init_ticks: int = 0
    init_x: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))  # bits
    ticks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    base: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    out: np.ndarray = field(default_factory=lambda: np.zeros((0, 1 + NDIAG), np.uint64))  # u, diag: bits
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, NX), np.uint64))  # state after each step: bits
    calib_ticks: int = 0

    def values(self, bits: np.ndarray) -> np.ndarray:
        """Bit patterns -> float64 values.

        Parameters
        ----------
        bits : numpy.ndarray
            IEEE-754 patterns of this output's precision (uint64 holding 32-bit patterns for float).

        Returns
        -------
        numpy.ndarray
            The values, widened to float64.
        """
        if self.precision == "double":
            return np.asarray(bits, dtype=np.uint64).view(np.float64)
        return np.asarray(bits, dtype=np.uint64).astype(np.uint32).view(np.float32).astype(np.float64)

    @property
    def u(self) -> np.ndarray:
        """u of every step.

        Returns
        -------
        numpy.ndarray
            [V].
        """
        return self.values(self.out[:, 0])


def parse_output(text: str, precision: str) -> Output:
    """Parse pil.out (codegen/pil/driver.c's lines) into an :class:`Output`.

    Parameters
    ----------
    text : str
        The driver's answer lines.
    precision : str
        "double" or "float".

    Returns
    -------
    Output

    Raises
    ------
    ValueError
        On an unknown record type.
    """
    o = Output(precision)
    ticks, base, status, outs, xs = [], [], [], [], []
    for line in text.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "I":
            o.init_ticks, o.init_status = int(f[1], 16), int(f[2], 16)
            o.init_x = np.array([int(v, 16) for v in f[3:]], dtype=np.uint64)
        elif f[0] == "S":
            ticks.append(int(f[1], 16))
            base.append(int(f[2], 16))
            status.append(int(f[3], 16))
            vals = [int(v, 16) for v in f[4:]]
            outs.append(vals[:1 + NDIAG])
            xs.append(vals[1 + NDIAG:])
        elif f[0] == "C":
            o.calib_ticks = int(f[1], 16)
        elif f[0] != "Q":
            raise ValueError(f"pil.out: unknown record {line[:40]!r}")
    o.ticks, o.base, o.status = (np.array(v, dtype=np.int64) for v in (ticks, base, status))
    o.out = np.array(outs, dtype=np.uint64).reshape(-1, 1 + NDIAG)
    o.x = np.array(xs, dtype=np.uint64).reshape(-1, NX)
    return o

