"""The identification excitation: velocity plateaus at log-spaced speeds, both directions.

Each speed level v runs -v, +v, -v (from y = 0 back to y = 0), so a level covers both directions
and its travel is centred on mid-stroke; between plateaus the velocity follows a septic smoothstep,
so y is C^4 and y''' is continuous and bounded (the controller reads y_ref up to y_ref''').
"""

from __future__ import annotations

import bisect
import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from design.params import Params

REF_COLUMNS = ("t", "y_ref", "dy_ref", "ddy_ref", "dddy_ref")
REF_UNITS = ("s", "m", "m/s", "m/s^2", "m/s^3")

# Septic smoothstep s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7: s', s'', s''' vanish at both ends.
S1_MAX = 140.0 / 64.0  # max s'(tau), at tau = 1/2
S2_MAX = 7.5132  # max |s''(tau)|, at tau = (1 -+ 1/sqrt(5)) / 2 (7.51319..., rounded up)
# int_0^(1/2) (1 - 2 s(tau)) dtau: the travel beyond a plateau's end while a reversal v -> -v decelerates,
# in units of v T_reversal.
REVERSAL_OVERSHOOT = 0.5 - 2.0 * (7 / 32 - 14 / 64 + 10 / 128 - 2.5 / 256)

# Defaults: 8 speeds from 2 mm/s (creep, Stribeck region) to 0.3 m/s (viscous slope), ratio 2.05.
V_MIN, V_MAX, N_SPEEDS = 2.0e-3, 0.3, 8
T_HOLD = 0.5  # s    plateau time per direction (shorter where the stroke limits it)
T_HOLD_MIN = 0.1  # s  shortest plateau --duration may ask for: the loop needs ~50 ms to settle after a transition
A_MAX = 10.0  # m/s^2  peak reference acceleration (34 N on 3.4 kg: small next to the friction)
J_MAX = 1000.0  # m/s^3  peak reference jerk
T_TRANSITION = 0.05  # s  shortest transition (the low speeds' reversals: 4 mm/s in 50 ms, 0.18 m/s^2)
Y_LIM = 0.06  # m    |y_ref| bound (the domain's stroke is 72 mm; 12 mm to the end stops' contact zone)
T_REST = 0.2  # s    at rest before the first and after the last level


def _smooth(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Integral, value, first and second derivative of the septic smoothstep at tau in [0, 1]."""
    t2 = tau * tau
    t4 = t2 * t2
    om = 1.0 - tau
    integ = t4 * tau * (7.0 - 14.0 * tau + 10.0 * t2 - 2.5 * t2 * tau)
    s = t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t2 * tau)
    ds = 140.0 * t2 * tau * om**3
    dds = 420.0 * t2 * om * om * (1.0 - 2.0 * tau)
    return integ, s, ds, dds


@dataclass(frozen=True)
class Excitation:
    """Velocity plateaus at ``speeds``, -v, +v, -v each, joined by septic smoothsteps.

    A callable reference for :func:`harness.simulate.simulate` (``reference=``): ``t -> [y, y', y'', y''']``.

    Parameters
    ----------
    speeds : tuple of float
        Plateau speeds [m/s], > 0, in the order run.
    t_hold : float
        Plateau time per direction [s]; shortened where the stroke ``y_lim`` would be exceeded.
    a_max, j_max : float
        Peak acceleration [m/s^2] and jerk [m/s^3] of a transition.
    t_transition : float
        Shortest transition [s].
    y_lim : float
        Bound on abs(y_ref) [m].
    t_rest : float
        Rest at y = 0 before the first and after the last level [s].
    """

    speeds: tuple[float, ...] = tuple(float(v) for v in np.geomspace(V_MIN, V_MAX, N_SPEEDS))
    t_hold: float = T_HOLD
    a_max: float = A_MAX
    j_max: float = J_MAX
    t_transition: float = T_TRANSITION
    y_lim: float = Y_LIM
    t_rest: float = T_REST
    _seg: np.ndarray = field(init=False, repr=False, compare=False)
    _t0: list[float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("t_hold", "a_max", "j_max", "t_transition", "y_lim", "t_rest"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Excitation.{name} = {value!r}: allowed range is (0, inf)")
        if not self.speeds or not all(np.isfinite(v) and v > 0 for v in self.speeds):
            raise ValueError(f"Excitation.speeds = {self.speeds!r}: expected one or more speeds > 0 m/s")
        rows: list[tuple[float, float, float, float, float]] = []  # (t0 [s], T [s], v0, v1 [m/s], y0 [m])
        t = y = v = 0.0

        def t_move(dv: float) -> float:
            return max(self.t_transition, S1_MAX * dv / self.a_max, float(np.sqrt(S2_MAX * dv / self.j_max)))

        def add(T: float, v1: float) -> None:
            nonlocal t, y, v
            rows.append((t, T, v, v1, y))
            y += T * 0.5 * (v + v1)  # exact: the smoothstep's mean over [0, 1] is 1/2
            t += T
            v = v1

        add(self.t_rest, 0.0)
        for sp in self.speeds:
            # -v for T1, +v for T, -v for T1 with T1 = (T - T_a) / 2: the level returns to y = 0 and spans
            # +-(v T / 2 + the reversal's overshoot)
            T_a, T_rev = t_move(sp), t_move(2.0 * sp)
            T = min(self.t_hold, 2.0 * (self.y_lim - REVERSAL_OVERSHOOT * sp * T_rev) / sp)
            T1 = 0.5 * (T - T_a)
            if T1 < 0:
                raise ValueError(f"speed {sp!r} m/s: no plateau fits in the stroke +-{self.y_lim:g} m at "
                                 f"a_max = {self.a_max:g} m/s^2 (lower the speed or raise a_max)")
            for T_k, v_k in ((t_move(sp), -sp), (T1, -sp), (T_rev, sp), (T, sp), (T_rev, -sp), (T1, -sp),
                             (T_a, 0.0)):
                if T_k > 0:  # T1 = 0 when the plateau is as short as the start and stop transitions
                    add(T_k, v_k)
        add(self.t_rest, 0.0)
        object.__setattr__(self, "_seg", np.array(rows))
        object.__setattr__(self, "_t0", [r[0] for r in rows])

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return float(self._seg[-1, 0] + self._seg[-1, 1])

    def evaluate(self, t: np.ndarray | float) -> np.ndarray:
        """The reference at times ``t``.

        Parameters
        ----------
        t : numpy.ndarray or float
            Times [s]; before 0 and after :attr:`duration` the reference rests at its end value.

        Returns
        -------
        numpy.ndarray
            Shape (len(t), 4): y_ref [m], y_ref' [m/s], y_ref'' [m/s^2], y_ref''' [m/s^3].
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        seg = self._seg
        k = np.clip(np.searchsorted(seg[:, 0], t, side="right") - 1, 0, len(seg) - 1)
        t0, T, v0, v1, y0 = seg[k].T
        tau = np.clip((t - t0) / T, 0.0, 1.0)
        integ, s, ds, dds = _smooth(tau)
        dv = v1 - v0
        return np.stack([y0 + T * (v0 * tau + dv * integ), v0 + dv * s, dv * ds / T, dv * dds / T**2], axis=-1)

    def __call__(self, t: float) -> np.ndarray:
        """The reference at one time (the ``reference=`` argument of :func:`harness.simulate.simulate`).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        numpy.ndarray
            [y_ref [m], y_ref' [m/s], y_ref'' [m/s^2], y_ref''' [m/s^3]].
        """
        # Scalar path: the closed loop calls this once per sample, and numpy's per-call overhead is ~10x the work.
        seg = self._seg
        k = min(max(bisect.bisect_right(self._t0, t) - 1, 0), len(seg) - 1)
        t0, T, v0, v1, y0 = (float(x) for x in seg[k])
        tau = min(max((t - t0) / T, 0.0), 1.0)
        t2 = tau * tau
        t4, om = t2 * t2, 1.0 - tau
        dv = v1 - v0
        integ = t4 * tau * (7.0 - 14.0 * tau + 10.0 * t2 - 2.5 * t2 * tau)
        s = t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t2 * tau)
        return np.array([y0 + T * (v0 * tau + dv * integ), v0 + dv * s, dv * 140.0 * t2 * tau * om**3 / T,
                         dv * 420.0 * t2 * om * om * (1.0 - 2.0 * tau) / T**2])

    def table(self, Ts: float) -> np.ndarray:
        """One row per sample: t and the reference, :data:`REF_COLUMNS`.

        Parameters
        ----------
        Ts : float
            Sample period [s].

        Returns
        -------
        numpy.ndarray
            Shape (n, 5), t = k Ts for k = 0 .. floor(duration / Ts) [s, m, m/s, m/s^2, m/s^3].
        """
        t = Ts * np.arange(int(np.floor(self.duration / Ts + 1e-9)) + 1)
        return np.column_stack([t, self.evaluate(t)])

    def check(self, params: Params) -> None:
        """Check the reference against the stroke and the guard limits of ``params``.

        Parameters
        ----------
        params : Params
            ``domain.y_max`` [m] and ``guard`` (y_ref_abs [m], dy_ref_abs [m/s], ddy_ref_abs [m/s^2],
            dddy_ref_abs [m/s^3]).

        Raises
        ------
        ValueError
            Naming the limit and the reference's peak, when a peak exceeds it.
        """
        peak = np.abs(self.table(params.controller.Ts / 10.0)[:, 1:]).max(axis=0)
        g = params.guard
        limits = (("domain.y_max", params.domain.y_max), ("guard.y_ref_abs", g.y_ref_abs),
                  ("guard.dy_ref_abs", g.dy_ref_abs), ("guard.ddy_ref_abs", g.ddy_ref_abs),
                  ("guard.dddy_ref_abs", g.dddy_ref_abs))
        for i, (name, lim) in enumerate(limits):
            got = peak[max(0, i - 1)]
            if got >= lim if i == 0 else got > lim:
                raise ValueError(f"{name} = {lim:g} {REF_UNITS[max(1, i)]}: the excitation's peak "
                                 f"{REF_COLUMNS[max(1, i)]} is {got:.6g}")


def design(params: Params, duration: float | None = None) -> Excitation:
    """The default excitation, checked against ``params``; with ``duration``, its plateaus stretched to it.

    Parameters
    ----------
    params : Params
        The parameter file (stroke, guard limits, Ts).
    duration : float, optional
        Total duration [s]; the plateau time per direction is chosen (bisection) so the excitation lasts
        this long. Default: plateaus of :data:`T_HOLD` s.

    Returns
    -------
    Excitation
        The excitation.

    Raises
    ------
    ValueError
        When ``duration`` is shorter than the excitation with plateaus of :data:`T_HOLD_MIN` s, or the
        excitation exceeds a guard limit.
    """
    exc = Excitation()
    if duration is not None:
        shortest = Excitation(t_hold=T_HOLD_MIN).duration
        if not (np.isfinite(duration) and duration >= shortest):
            raise ValueError(f"duration = {duration!r} s: allowed range is [{shortest:.3f}, inf) s "
                             f"(plateaus of at least {T_HOLD_MIN:g} s)")
        lo, hi = T_HOLD_MIN, T_HOLD_MIN
        while Excitation(t_hold=hi).duration < duration:
            lo, hi = hi, 2.0 * hi
        for _ in range(60):  # duration is continuous and non-decreasing in t_hold
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if Excitation(t_hold=mid).duration < duration else (lo, mid)
        exc = Excitation(t_hold=hi)
    exc.check(params)
    return exc


def write_reference(path: Path | str, exc: Excitation, Ts: float) -> int:
    """Write the excitation as CSV, header :data:`REF_COLUMNS`, one row per sample.

    Parameters
    ----------
    path : pathlib.Path or str
        The CSV file (its directory is created).
    exc : Excitation
        The excitation.
    Ts : float
        Sample period [s].

    Returns
    -------
    int
        Number of rows written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tab = exc.table(Ts)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(REF_COLUMNS)
        w.writerows([[f"{v:.12g}" for v in row] for row in tab])
    return len(tab)


@dataclass(frozen=True)
class TableReference:
    """A sampled reference (a ``reference`` CSV) as a callable: linear interpolation, exact at the samples.

    Parameters
    ----------
    table : numpy.ndarray
        Shape (n, 5), :data:`REF_COLUMNS` [s, m, m/s, m/s^2, m/s^3], t increasing.
    """

    table: np.ndarray

    @property
    def duration(self) -> float:
        """Time of the last row [s]."""
        return float(self.table[-1, 0])

    def __call__(self, t: float) -> np.ndarray:
        """The reference at ``t`` (held at its first and last rows outside the table).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        numpy.ndarray
            [y_ref [m], y_ref' [m/s], y_ref'' [m/s^2], y_ref''' [m/s^3]].
        """
        tab = self.table
        return np.array([np.interp(t, tab[:, 0], tab[:, i]) for i in range(1, 5)])


def read_reference(path: Path | str) -> TableReference:
    """Read a ``reference`` CSV back.

    Parameters
    ----------
    path : pathlib.Path or str
        The CSV file, header :data:`REF_COLUMNS`.

    Returns
    -------
    TableReference
        The sampled reference.

    Raises
    ------
    ValueError
        For another header, a value that is not a finite number, or t not increasing.
    """
    from harness.identify.logfile import read_columns

    cols = read_columns(path, REF_COLUMNS, "reference")
    return TableReference(np.column_stack([cols[c] for c in REF_COLUMNS]))
