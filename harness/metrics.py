"""The closed-loop figures of one run, defined once for both simulators.

A metric is an accumulator updated at every sample (:func:`accumulate`, CasADi SX) and a closing
formula (:func:`finish`). The compiled fast simulator (``harness.fastsim``) carries the accumulators
in its loop state; the CVODES harness (``harness.simulate.metrics``) folds the same accumulator over
a recorded run (:func:`from_samples`, a CasADi ``mapaccum``). So both report the same definition,
sample for sample: the error ``sigma = y - y_ref`` at t_F, its maxima and RMS after t_F (and after
t_F + 0.1 s), the total variation and energy of u, the time saturated or on the Phi floor, the
pressure range and the largest abs(y).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache

import casadi as ca
import numpy as np

from design import control_law

# Accumulators, in the order the fast simulator stores them in its state.
ACC_NAMES = (
    "u_last", "tv_u", "energy_u2", "n_sat", "n_phi_floor", "max_sigma", "max_sigma_after_tF",
    "max_sigma_after_tF_0.1", "ssq_after_tF", "n_after_tF", "sigma_tF", "xs_tF_norm", "p_min", "p_max",
    "y_absmax",
)
# What :func:`finish` returns (SI units: m, V, V^2 s, s, Pa).
METRIC_NAMES = (
    "sigma_tF", "xs_tF_norm", "max_sigma_after_tF", "max_sigma_after_tF_0.1", "rms_sigma_after_tF",
    "total_variation_u", "energy_u2", "time_saturated", "p_min", "p_max", "max_sigma", "y_absmax",
    "time_phi_floor",
)
SETTLE = 0.1  # s: the "after t_F + 0.1 s" window
# One recorded sample as :func:`from_samples` folds it: index, plant state, u, y_ref, status, xs.
_SAMPLE = ("k", "p_N", "p_P", "v", "y", "u", "y_ref", "status", "sigma", "dsigma", "ddsigma")


def initial() -> dict[str, float]:
    """The accumulators before the first sample.

    Returns
    -------
    dict
        :data:`ACC_NAMES` -> value: 0, except ``p_min`` = +inf and ``p_max`` = -inf.
    """
    acc = dict.fromkeys(ACC_NAMES, 0.0)
    acc.update(p_min=math.inf, p_max=-math.inf)
    return acc


def _status_bit(status: ca.SX, bit: int) -> ca.SX:
    # why not a bitwise and: SX has none; status is a non-negative integer stored as a double
    return ca.fmod(ca.floor(status / bit), 2) >= 1


def accumulate(A: Mapping[str, ca.SX], *, k: ca.SX, x: ca.SX, u: ca.SX, y_ref: ca.SX, status: ca.SX,
               xs: ca.SX, t_F: ca.SX | float, Ts: ca.SX | float, n_samples: ca.SX | float) -> dict[str, ca.SX]:
    """The accumulators after sample ``k``, from the state the sample starts at.

    Parameters
    ----------
    A : Mapping
        :data:`ACC_NAMES` -> accumulator before the sample.
    k : casadi.SX
        Sample index (t = k Ts).
    x : casadi.SX
        Plant state (p_N [Pa], p_P [Pa], v [m/s], y [m]) at the sample.
    u : casadi.SX
        Controller output [V] at the sample.
    y_ref : casadi.SX
        Reference position [m] at the sample.
    status : casadi.SX
        Status word of the step (``control_law.STATUS_*`` bits, as a double).
    xs : casadi.SX
        (sigma [m], dsigma [m/s], ddsigma [m/s^2]) of the step's diagnostics.
    t_F : casadi.SX or float
        Predefined convergence time [s].
    Ts : casadi.SX or float
        Sample time [s].
    n_samples : casadi.SX or float
        Samples in the run (the t_F sample is clamped to the last one).

    Returns
    -------
    dict
        :data:`ACC_NAMES` -> accumulator after the sample.
    """
    t = k * Ts
    sigma = x[3] - y_ref
    asig = ca.fabs(sigma)
    after, after_settle = t > t_F, t > t_F + SETTLE
    at_tf = k == ca.fmin(ca.floor(t_F / Ts + 0.5), n_samples - 1)
    return {
        "u_last": u,
        "tv_u": A["tv_u"] + ca.if_else(k > 0, ca.fabs(u - A["u_last"]), 0.0),
        "energy_u2": A["energy_u2"] + Ts * u * u,
        "n_sat": A["n_sat"] + ca.if_else(_status_bit(status, control_law.STATUS_SATURATED), 1.0, 0.0),
        "n_phi_floor": A["n_phi_floor"] + ca.if_else(_status_bit(status, control_law.STATUS_PHI_FLOOR), 1.0, 0.0),
        "max_sigma": ca.fmax(A["max_sigma"], asig),
        "max_sigma_after_tF": ca.if_else(after, ca.fmax(A["max_sigma_after_tF"], asig), A["max_sigma_after_tF"]),
        "max_sigma_after_tF_0.1": ca.if_else(after_settle, ca.fmax(A["max_sigma_after_tF_0.1"], asig),
                                             A["max_sigma_after_tF_0.1"]),
        "ssq_after_tF": A["ssq_after_tF"] + ca.if_else(after, sigma * sigma, 0.0),
        "n_after_tF": A["n_after_tF"] + ca.if_else(after, 1.0, 0.0),
        "sigma_tF": ca.if_else(at_tf, asig, A["sigma_tF"]),
        "xs_tF_norm": ca.if_else(at_tf, ca.norm_2(xs), A["xs_tF_norm"]),
        "p_min": ca.fmin(A["p_min"], ca.fmin(x[0], x[1])),
        "p_max": ca.fmax(A["p_max"], ca.fmax(x[0], x[1])),
        # why not fmax: a libm call, and if_else keeps the largest *finite* |y| (NaN compares false)
        "y_absmax": ca.if_else(ca.fabs(x[3]) > A["y_absmax"], ca.fabs(x[3]), A["y_absmax"]),
    }


def finish(acc: Mapping[str, float], Ts: float) -> dict[str, float]:
    """The figures of a run from its final accumulators.

    Parameters
    ----------
    acc : Mapping
        :data:`ACC_NAMES` -> value after the last sample.
    Ts : float
        Sample time [s].

    Returns
    -------
    dict
        :data:`METRIC_NAMES` -> value [m, V, V^2 s, s, Pa]; the after-t_F figures are NaN when the
        run ends before t_F.
    """
    n_after = float(acc["n_after_tF"])
    nan = math.nan

    def a(name: str) -> float:
        return float(acc[name])

    return {
        "sigma_tF": a("sigma_tF"),
        "xs_tF_norm": a("xs_tF_norm"),
        "max_sigma_after_tF": a("max_sigma_after_tF") if n_after > 0 else nan,
        "max_sigma_after_tF_0.1": a("max_sigma_after_tF_0.1") if n_after > 0 else nan,
        "rms_sigma_after_tF": math.sqrt(a("ssq_after_tF") / n_after) if n_after > 0 else nan,
        "total_variation_u": a("tv_u"),
        "energy_u2": a("energy_u2"),
        "time_saturated": a("n_sat") * Ts,
        "p_min": a("p_min"),
        "p_max": a("p_max"),
        "max_sigma": a("max_sigma"),
        "y_absmax": a("y_absmax"),
        "time_phi_floor": a("n_phi_floor") * Ts,
    }


@lru_cache(maxsize=8)
def _fold(n: int) -> ca.Function:
    """``(A0, S, q) -> A``: :func:`accumulate` over the n columns of S (:data:`_SAMPLE`), q = (t_F, Ts, n)."""
    A = ca.SX.sym("A", len(ACC_NAMES))
    s = ca.SX.sym("s", len(_SAMPLE))
    q = ca.SX.sym("q", 3)
    S = {name: s[i] for i, name in enumerate(_SAMPLE)}
    nxt = accumulate({name: A[i] for i, name in enumerate(ACC_NAMES)}, k=S["k"],
                     x=ca.vertcat(S["p_N"], S["p_P"], S["v"], S["y"]), u=S["u"], y_ref=S["y_ref"],
                     status=S["status"], xs=ca.vertcat(S["sigma"], S["dsigma"], S["ddsigma"]),
                     t_F=q[0], Ts=q[1], n_samples=q[2])
    step = ca.Function("metrics_step", [A, s, q], [ca.vertcat(*[nxt[name] for name in ACC_NAMES])])
    return step.mapaccum("metrics_fold", n)


def from_samples(x: np.ndarray, u: np.ndarray, y_ref: np.ndarray, status: np.ndarray, xs: np.ndarray, *,
                 t_F: float, Ts: float) -> dict[str, float]:
    """The figures of a recorded run (every sample), by the accumulators the fast simulator carries.

    Parameters
    ----------
    x : numpy.ndarray
        (N, 4) plant state at the samples [Pa, Pa, m/s, m].
    u : numpy.ndarray
        (N,) controller output [V].
    y_ref : numpy.ndarray
        (N,) reference position [m].
    status : numpy.ndarray
        (N,) status words (``control_law.STATUS_*`` bits).
    xs : numpy.ndarray
        (N, 3) sigma [m], dsigma [m/s], ddsigma [m/s^2] of the step's diagnostics.
    t_F : float
        Predefined convergence time [s].
    Ts : float
        Sample time [s]; sample k is at t = k Ts.

    Returns
    -------
    dict
        As :func:`finish`.
    """
    n = len(u)
    S = np.column_stack([np.arange(n, dtype=float), x, u, y_ref, status, xs]).T
    A0 = initial()
    A = _fold(n)([A0[name] for name in ACC_NAMES], S, [t_F, Ts, n])
    return finish(dict(zip(ACC_NAMES, np.asarray(A)[:, -1], strict=True)), Ts)
