"""The bench log: one row per sample, header ``t,u,y,p_N,p_P`` [s, V, m, Pa, Pa], measured values."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from harness.simulate import Run

LOG_COLUMNS = ("t", "u", "y", "p_N", "p_P")
LOG_UNITS = ("s", "V", "m", "Pa", "Pa")
# Plausible magnitudes: a log in mm or bar fails here instead of fitting nonsense.
Y_ABS_MAX = 1.0  # m
P_RANGE = (1.0e3, 5.0e6)  # Pa
SPACING_TOL = 0.01  # relative deviation of a sample spacing from the median the filters tolerate


@dataclass(frozen=True)
class Log:
    """A bench log, :data:`LOG_COLUMNS`.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times [s], uniformly spaced.
    u : numpy.ndarray
        Valve voltage [V].
    y : numpy.ndarray
        Measured position [m].
    p_N, p_P : numpy.ndarray
        Measured chamber pressures [Pa].
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    p_N: np.ndarray
    p_P: np.ndarray

    @property
    def Ts(self) -> float:
        """Median sample spacing [s]."""
        return float(np.median(np.diff(self.t)))


def read_columns(path: Path | str, columns: Sequence[str], what: str) -> dict[str, np.ndarray]:
    """The named columns of a CSV file as float arrays, checked.

    Parameters
    ----------
    path : pathlib.Path or str
        The CSV file; its header must hold every name of ``columns`` (other columns are ignored).
    columns : sequence of str
        Required column names; the first is the time [s], which must increase strictly.
    what : str
        What the file is, for the messages (``"log"``).

    Returns
    -------
    dict of str to numpy.ndarray
        One array per name of ``columns``.

    Raises
    ------
    ValueError
        One line naming the file, the field and the value: unreadable file, missing column, a value
        that is not a finite number (NaN rows included), fewer than 2 rows, or t not increasing.
    """
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} {str(path)!r}: cannot be read ({exc})") from None
    if not rows:
        raise ValueError(f"{what} {path}: empty; expected the header {','.join(columns)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in columns if c not in header]
    if missing:
        raise ValueError(f"{what} {path}: column {missing[0]!r} missing (header {','.join(header)}; "
                         f"expected {','.join(columns)})")
    idx = [header.index(c) for c in columns]
    data = np.empty((len(rows) - 1, len(columns)))
    for r, row in enumerate(rows[1:]):
        for j, (c, i) in enumerate(zip(columns, idx, strict=True)):
            text = row[i].strip() if i < len(row) else ""
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise ValueError(f"{what} {path}: row {r + 2}: {c} = {text!r} is not a finite number")
            data[r, j] = value
    if len(data) < 2:
        raise ValueError(f"{what} {path}: {len(data)} data rows; at least 2 needed")
    t = data[:, 0]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise ValueError(f"{what} {path}: row {k + 2}: {columns[0]} = {float(t[k])!r} s is not after the previous "
                         f"{float(t[k - 1])!r} s ({columns[0]} must increase)")
    return {c: data[:, j] for j, c in enumerate(columns)}


def read_log(path: Path | str) -> Log:
    """Read and check a bench log.

    Parameters
    ----------
    path : pathlib.Path or str
        The CSV file, header :data:`LOG_COLUMNS` (any order; extra columns ignored).

    Returns
    -------
    Log
        The log.

    Raises
    ------
    ValueError
        As :func:`read_columns`, and for a non-uniform sample spacing (the smoothing filters assume a
        uniform one) or an implausible magnitude (y beyond +-1 m, a pressure outside [1e3, 5e6] Pa: a
        log in mm or bar).
    """
    cols = read_columns(path, LOG_COLUMNS, "log")
    t = cols["t"]
    dt = np.diff(t)
    med = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - med) > SPACING_TOL * med)
    if off.size:
        k = int(off[0]) + 1
        raise ValueError(f"log {path}: row {k + 2}: t = {float(t[k])!r} s is {dt[k - 1]:.6g} s after the previous row; "
                         f"the log's sample spacing is {med:.6g} s (uniform sampling needed)")
    checks = (("y", -Y_ABS_MAX, Y_ABS_MAX, "m"), ("p_N", *P_RANGE, "Pa"), ("p_P", *P_RANGE, "Pa"))
    for name, lo, hi, unit in checks:
        out = np.flatnonzero((cols[name] < lo) | (cols[name] > hi))
        if out.size:
            k = int(out[0])
            raise ValueError(f"log {path}: row {k + 2}: {name} = {float(cols[name][k])!r} is outside [{lo:g}, {hi:g}] "
                             f"{unit}: is the log in {unit}?")
    return Log(**cols)


def log_from_run(run: Run) -> Log:
    """What the bench would record of a simulated run: the measurements the controller saw, and u.

    Parameters
    ----------
    run : harness.simulate.Run
        A closed-loop run; ``meas`` columns p_N, p_P, v, y, a [Pa, Pa, m/s, m, m/s^2].

    Returns
    -------
    Log
        t [s], u [V], y [m], p_N, p_P [Pa] (v and a are not measured on the bench).
    """
    meas = np.asarray(run.meas)
    return Log(t=np.asarray(run.t, dtype=float), u=np.asarray(run.u, dtype=float), y=meas[:, 3].copy(),
               p_N=meas[:, 0].copy(), p_P=meas[:, 1].copy())


def write_log(path: Path | str, log: Log) -> int:
    """Write a log as CSV, header :data:`LOG_COLUMNS`.

    Parameters
    ----------
    path : pathlib.Path or str
        The CSV file (its directory is created).
    log : Log
        The log.

    Returns
    -------
    int
        Number of rows written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(LOG_COLUMNS)
        for row in zip(log.t, log.u, log.y, log.p_N, log.p_P, strict=True):
            w.writerow([f"{v:.12g}" for v in row])
    return len(log.t)
