"""Closed-loop simulation: a sampled controller driving the continuous truth plant.

The plant is integrated between samples by CVODES (BDF, Newton), an
error-controlled integrator suited to the stiff pressure dynamics, with
``RTOL`` and ``ATOL`` below. The input is held over each sample (ZOH).
Any controller with ``init(t_F, meas, ref)`` and ``step(meas, ref) -> (u, diag)``
plugs in: the symbolic CasADi step (``SymbolicController(kind, params=...)``, from
harness.symbolic), or the compiled C step (harness.sil). The figures of a run (:func:`metrics`) are
those of harness.metrics, the definition the fast simulator accumulates in its loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Protocol

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from design import control_law
from design.params import Params
from design.plant import lugre_truth_rhs, truth_rhs
from harness import metrics as _metrics
from harness.symbolic import SymbolicController  # noqa: F401  (re-exported: the default controller)

# Integrator tolerances of the reference harness; closed-loop comparisons derive theirs from these.
RTOL = 1e-10
ATOL = 1e-12  # in SI units of each state; pressures (~1e5 Pa) are governed by RTOL


class ControllerLike(Protocol):
    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> None: ...

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]: ...


@dataclass(frozen=True)
class Reference:
    """y_ref(t) = offset + amp sin(omega t) [m]; amp = 0 with offset gives a constant."""

    amp: float = 0.04
    omega: float = 1.0
    offset: float = 0.0

    def __call__(self, t: float) -> np.ndarray:
        a, w = self.amp, self.omega
        s, c = np.sin(w * t), np.cos(w * t)
        return np.array([self.offset + a * s, a * w * c, -a * w**2 * s, -a * w**3 * c])


SINE = Reference(0.04, 1.0, 0.0)
CONSTANT = Reference(0.0, 1.0, 0.04)


@dataclass(frozen=True)
class Force:
    """F_ext(t) = amp sin(omega t) + pulse w(t) [N].

    w rises from 0 to 1 over ``pulse_ramp`` s from ``pulse_start`` and falls back over
    ``pulse_ramp`` s from ``pulse_end`` (raised-cosine edges, so F_ext' stays finite).
    """

    amp: float = 500.0        # N
    omega: float = 0.5        # rad/s
    pulse: float = 0.0        # N
    pulse_start: float = 0.0  # s
    pulse_end: float = 0.0    # s
    pulse_ramp: float = 0.05  # s

    def __post_init__(self) -> None:
        if self.pulse != 0.0 and not (self.pulse_ramp > 0 and self.pulse_end >= self.pulse_start + self.pulse_ramp):
            raise ValueError(f"pulse_end = {self.pulse_end!r} s: must be >= pulse_start + pulse_ramp = "
                             f"{self.pulse_start + self.pulse_ramp!r} s (and pulse_ramp > 0)")

    def _edges(self, t: Any, cos: Callable[[Any], Any], sin: Callable[[Any], Any],
               clip: Callable[[Any], Any]) -> tuple[Any, Any]:
        up, down = clip((t - self.pulse_start) / self.pulse_ramp), clip((t - self.pulse_end) / self.pulse_ramp)
        w = 0.5 * (cos(np.pi * down) - cos(np.pi * up))
        dw = 0.5 * np.pi / self.pulse_ramp * (sin(np.pi * up) - sin(np.pi * down))
        return w, dw

    def sx(self, t: ca.SX) -> ca.SX:
        w, _ = self._edges(t, ca.cos, ca.sin, lambda x: ca.fmin(ca.fmax(x, 0.0), 1.0))
        return self.amp * ca.sin(self.omega * t) + self.pulse * w

    def value(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        w, _ = self._edges(t, np.cos, np.sin, lambda x: np.clip(x, 0.0, 1.0))
        return self.amp * np.sin(self.omega * t) + self.pulse * w

    def rate(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        _, dw = self._edges(t, np.cos, np.sin, lambda x: np.clip(x, 0.0, 1.0))
        return self.amp * self.omega * np.cos(self.omega * t) + self.pulse * dw


PAPER_FORCE = Force(500.0, 0.5)
NO_FORCE = Force(0.0, 0.5)


SENSOR_KINDS = ("ideal", "bench")


@dataclass
class Sensors:
    """What the controller reads from the simulated bench, as MEAS_NAMES = (p_N, p_P, v, y, a).

    ``kind = "ideal"``: exact p_N, p_P, v, y and the acceleration dv/dt at the sample.
    ``kind = "bench"``: the bench's own measurement set (``[sensors]`` of the parameter
    file, :meth:`bench`): y with white noise ``y_noise`` [m, std] quantised to ``y_quant`` [m];
    p_N, p_P with white noise ``p_noise`` [Pa, std] and calibration offsets
    ``-p_offset``, ``+p_offset`` [Pa]; no velocity or acceleration sensor (those fields are NaN,
    which only the ``measured`` estimator would read). ``delay`` [samples] delays every field.
    Per sample the generator draws one normal for y, then two for the pressures.
    """

    kind: str = "ideal"
    y_noise: float = 0.0
    y_quant: float = 0.0
    p_noise: float = 0.0
    p_offset: float = 0.0
    delay: int = 0
    seed: int = 0
    rng: np.random.Generator = field(init=False)
    _past: list[np.ndarray] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_KINDS:
            raise ValueError(f"Sensors.kind = {self.kind!r}: allowed values are {list(SENSOR_KINDS)}")
        for name in ("y_noise", "y_quant", "p_noise"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"Sensors.{name} = {getattr(self, name)!r}: allowed range is [0, inf)")
        if not np.isfinite(self.p_offset):
            raise ValueError(f"Sensors.p_offset = {self.p_offset!r} Pa: allowed range is (-inf, inf)")
        if not (isinstance(self.delay, int) and 0 <= self.delay <= 10):
            raise ValueError(f"Sensors.delay = {self.delay!r} samples: allowed range is 0 .. 10")
        self.rng = np.random.default_rng(self.seed)

    @classmethod
    def bench(cls, params: Params, *, scale: float = 1.0, seed: int = 0, delay: int | None = None,
              p_offset: float | None = None) -> Sensors:
        """The bench sensors of ``params.sensors``, with the noise levels times ``scale``."""
        sp = params.sensors
        return cls(kind="bench", y_noise=scale * sp.y_noise, y_quant=sp.y_quant, p_noise=scale * sp.p_noise,
                   p_offset=sp.p_offset if p_offset is None else p_offset,
                   delay=sp.delay if delay is None else delay, seed=seed)

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._past = []

    def measure(self, x: np.ndarray, accel: float) -> np.ndarray:
        if self.kind == "ideal":
            m = np.array([x[0], x[1], x[2], x[3], accel])
        else:
            y = x[3] + self.y_noise * self.rng.standard_normal()
            if self.y_quant > 0:
                y = self.y_quant * np.round(y / self.y_quant)
            p = x[:2] + self.p_noise * self.rng.standard_normal(2) + np.array([-self.p_offset, self.p_offset])
            m = np.array([p[0], p[1], np.nan, y, np.nan])
        self._past.append(m)
        if len(self._past) > self.delay + 1:
            self._past.pop(0)
        return self._past[0].copy()  # the sample from `delay` samples ago (the first one until then)


@dataclass(frozen=True)
class LuGre:
    """Dynamic LuGre seal friction for the truth plant (``simulate(..., friction=LuGre(...))``).

    The bristle deflection z [m] becomes a fifth plant state (initial 0); the friction is
    sigma0 z + sigma1 dz/dt + b_v v with dz/dt = v - sigma0 abs(v) z / g(v), g(v) = F_c + (F_s - F_c)
    exp(-(v / v_s)^2) (``design.plant.lugre_friction``), with b_v, F_c, F_s, v_s from the spread (or
    ``[plant]``); F_c and F_s must be > 0. Stiff: sigma0 / M = 2.9e4 1/s^2 at the defaults (3e5 at
    sigma0 = 1e6), which CVODES's BDF handles. The fast simulator runs the same truth with the spread keys
    sigma0, sigma1 (``harness.fastsim``).

    References
    ----------
    .. [1] C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, "A new model for control of
       systems with friction", IEEE Transactions on Automatic Control 40(3), 419-425, 1995.
    """

    sigma0: float = 1.0e5  # N/m     bristle stiffness (the paper's example: 1e5)
    sigma1: float = 300.0  # N s/m   bristle damping: ratio 300 / (2 sqrt(sigma0 M)) = 0.26 at 3.4 kg

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sigma0) and self.sigma0 > 0):
            raise ValueError(f"LuGre.sigma0 = {self.sigma0!r} N/m: allowed range is (0, inf)")
        if not (np.isfinite(self.sigma1) and self.sigma1 >= 0):
            raise ValueError(f"LuGre.sigma1 = {self.sigma1!r} N s/m: allowed range is [0, inf)")


def _rhs(params: Params, x: ca.SX, u: ca.SX, F: ca.SX, valve: str, spread: dict[str, float],
         friction: LuGre | None) -> ca.SX:
    """The truth's dx/dt: design.plant.truth_rhs (4 states), or its LuGre form (5 states, z last)."""
    if friction is None:
        return truth_rhs(params, x, u, F, valve, spread=spread)
    return lugre_truth_rhs(params, x, u, F, valve, spread=spread, sigma0=friction.sigma0, sigma1=friction.sigma1)


@lru_cache(maxsize=16)
def _plant(params: Params, valve: str, force: Force, spread: tuple[tuple[str, float], ...] = (),
           friction: LuGre | None = None) -> tuple[ca.Function, ca.Function]:
    x = ca.SX.sym("x", 4 if friction is None else 5)
    p = ca.SX.sym("p", 2)  # [u, t_k]
    tau = ca.SX.sym("tau")
    rhs = _rhs(params, x, p[0], force.sx(p[1] + tau), valve, dict(spread), friction)
    opts = {"reltol": RTOL, "abstol": ATOL, "max_num_steps": 100000}
    integ = ca.integrator("plant", "cvodes", {"x": x, "p": p, "t": tau, "ode": rhs}, 0.0, params.controller.Ts, opts)
    F = ca.SX.sym("F")
    u = ca.SX.sym("u")
    accel = ca.Function("accel", [x, u, F], [_rhs(params, x, u, F, valve, dict(spread), friction)[2]])
    return integ, accel


def leak_equilibrium(params: Params, valve: str, spread: dict[str, float] | None = None) -> float:
    """Chamber pressure [Pa] at which the truth valve's flow at u = 0 vanishes."""
    x = ca.SX.sym("x", 4)
    f = ca.Function("dp", [x], [truth_rhs(params, x, 0.0, 0.0, valve, spread=spread)[1]])
    p_s = float((spread or {}).get("p_s", params.valve.p_s))
    return float(brentq(lambda p: float(f([p, p, 0.0, 0.0])), 2e5, p_s - 1e3, xtol=1e-9))


@dataclass(frozen=True)
class Run:
    """A closed-loop run, sampled at Ts. Units: SI; see ``control_law`` for names."""

    t: np.ndarray  # s
    x: np.ndarray  # (N, 4) plant state at the samples [Pa, Pa, m/s, m]
    meas: np.ndarray  # (N, 5)
    ref: np.ndarray  # (N, 4)
    u: np.ndarray  # V
    diag: np.ndarray  # (N, len(DIAG_NAMES))
    F: np.ndarray  # N
    Lambda: np.ndarray  # m/s^3, b_v F / M^2 - F' / M at the samples
    t_F: float
    label: str
    z: np.ndarray | None = None  # (N,) LuGre bristle deflection at the samples [m]; None for the static friction

    def d(self, name: str) -> np.ndarray:
        return self.diag[:, control_law.DIAG_NAMES.index(name)]


def simulate(params: Params, controller: ControllerLike, *, t_F: float, duration: float,
             reference: Callable[[float], np.ndarray] = SINE, force: Force = PAPER_FORCE,
             valve: str = "poly", sensors: Sensors | None = None, label: str = "",
             progress: bool = False, fault: Callable[[int, np.ndarray], np.ndarray] | None = None,
             spread: dict[str, float] | None = None, friction: LuGre | None = None) -> Run:
    """Run the closed loop from rest at the leak equilibrium for ``duration`` seconds.

    Parameters
    ----------
    params : Params
        Design and truth-plant parameters.
    controller : ControllerLike
        ``init(t_F, meas, ref)`` and ``step(meas, ref) -> (u, diag)``.
    t_F : float
        Predefined convergence time passed to ``init`` [s].
    duration : float
        Simulated time [s].
    reference : callable
        t [s] -> [y_ref, dy_ref, ddy_ref, dddy_ref] [m, m/s, m/s^2, m/s^3].
    force : Force
        External force F_ext(t) [N].
    valve : str
        Truth valve, ``"poly"`` or ``"iso"``.
    sensors : Sensors, optional
        What the controller reads (default: ideal).
    label : str
        Name of the run (progress bar, errors).
    progress : bool
        Show a progress bar.
    fault : callable, optional
        ``fault(k, meas)`` returns the measurement the controller sees at sample k: stuck or dropped
        sensors, noise bursts, stale samples.
    spread : dict of str to float, optional
        Changes the truth plant only (design.plant.truth_rhs: M [kg], V0 [m^3], S [m^2], T [K], the
        seal friction b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s], phi_scale, psi_scale [1]), for
        robustness studies.
    friction : LuGre, optional
        Replaces the truth's static friction map by the dynamic LuGre model with bristle state z
        (initial 0); its F_c, F_s, v_s and b_v are the spread's (or ``[plant]``'s), v_w is unused.

    Returns
    -------
    Run
        Every sample; ``Run.x`` holds the 4 physical states, ``Run.z`` the LuGre bristle deflection [m]
        (None for the static friction).
    """
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration = {duration!r} s: allowed range is (0, inf)")
    if not np.isfinite(t_F) or t_F <= 0:
        raise ValueError(f"t_F = {t_F!r} s: allowed range is (0, inf)")
    Ts = params.controller.Ts
    n = int(round(duration / Ts))
    spread_key = tuple(sorted((spread or {}).items()))
    integ, accel = _plant(params, valve, force, spread_key, friction)
    sensors = sensors or Sensors()
    if sensors.kind == "bench" and params.estimator.kind == "measured":
        raise ValueError("sensors.kind = 'bench' has no velocity or acceleration sensor: estimator.kind = 'measured' "
                         "needs sensors 'ideal' (an accelerometer); choose estimator 'levant' or 'eso'")
    p0 = leak_equilibrium(params, valve, spread)
    x = np.array([p0, p0, 0.0, 0.0] + ([] if friction is None else [0.0]))  # LuGre: bristles at rest
    sensors.reset()
    rec_x, rec_m, rec_r, rec_u, rec_d = (np.zeros((n, k)) for k in (4, 5, 4, 1, len(control_law.DIAG_NAMES)))
    rec_z = np.zeros(n)
    it = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=label or "closed loop", unit="sample", mininterval=1.0)
    for k in it:
        t = k * Ts
        a = float(accel(x, 0.0, force.value(t)))  # a does not depend on u
        meas = sensors.measure(x, a)
        if fault is not None:
            meas = fault(k, meas)
        ref = reference(t)
        if k == 0:
            controller.init(t_F, meas, ref)
        u, diag = controller.step(meas, ref)
        rec_x[k], rec_m[k], rec_r[k], rec_u[k], rec_d[k] = x[:4], meas, ref, u, diag
        rec_z[k] = x[4] if friction is not None else 0.0
        x = np.asarray(integ(x0=x, p=[u, t])["xf"]).ravel()
        # The true flows vanish as a chamber empties; CVODES can still overshoot 0 by
        # rounding (~1e-25 Pa), which is projected away rather than fed back.
        x[:2] = np.maximum(x[:2], 0.0)
        if not np.all(np.isfinite(x)):
            raise RuntimeError(f"{label}: plant state became non-finite at t = {t:.3f} s")
    tt = np.arange(n) * Ts
    pl = params.plant
    Fv = force.value(tt)
    Lam = pl.b_v * Fv / pl.M**2 - force.rate(tt) / pl.M
    return Run(t=tt, x=rec_x, meas=rec_m, ref=rec_r, u=rec_u[:, 0], diag=rec_d, F=Fv, Lambda=Lam, t_F=t_F,
               label=label, z=None if friction is None else rec_z)


def metrics(run: Run, Ts: float) -> dict[str, float]:
    """The paper-comparison figures of one run (harness.metrics, as the fast simulator accumulates them).

    Parameters
    ----------
    run : Run
        A closed-loop run (every sample recorded).
    Ts : float
        Sample time [s].

    Returns
    -------
    dict
        ``harness.metrics.METRIC_NAMES`` -> value, SI units (sigma in m, u in V, times in s, p in Pa).
    """
    xs = run.diag[:, [control_law.DIAG_NAMES.index(n) for n in ("sigma", "dsigma", "ddsigma")]]
    return _metrics.from_samples(run.x, run.u, run.ref[:, 0], run.d("status"), xs, t_F=run.t_F, Ts=Ts)
