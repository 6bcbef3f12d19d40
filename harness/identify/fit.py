"""The friction fit: force balance on the smoothed log, then bounded nonlinear least squares."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import least_squares, lsq_linear
from scipy.signal import savgol_filter

from design.params import Params
from design.params_schema import Plant
from design.plant import FRICTION_NAMES
from harness.identify.logfile import Log

WINDOW = 0.021  # s    Savitzky-Golay window (21 samples at 1 ms)
POLYORDER = 3  # the window's polynomial: a cubic passes a friction force F_f(v(t)) that bends within the window
# Quasi-steady samples: over one window the velocity changes by at most KAPPA (|v| + V_FLOOR), so the smoothed
# force and the force at the smoothed velocity agree (the slips of a stick-slip cycle are left out).
KAPPA = 0.5
V_FLOOR = 1.0e-3  # m/s
# Velocity coverage the fit needs, in each direction: creep and Stribeck speeds and the viscous slope.
V_LOW, V_HIGH = 5.0e-3, 0.1  # m/s
N_BAND_MIN = 100  # usable samples in each of the four bands (+-low, +-high)
# Likelihood-ratio threshold of the Stribeck term (F_s != F_c, 2 more parameters): chi^2(2) at 0.999.
LR_STRIBECK = 13.8
# Starting grid of the variable-projection search [m/s].
V_W_GRID = np.geomspace(2.0e-4, 2.0e-2, 9)
V_S_GRID = np.geomspace(1.0e-3, 0.3, 12)


@dataclass(frozen=True)
class FrictionFit:
    """The identified friction block and the fit's figures.

    Attributes
    ----------
    values : dict of str to float
        b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s] (:data:`design.plant.FRICTION_NAMES`); without a
        significant Stribeck term, F_s = F_c and v_s is the starting value (not identified).
    stderr : dict of str to float
        Standard errors, same units (NaN where not identified), from the Jacobian and the residual's
        variance and correlation time.
    bias : float
        Constant force bias S (o_P - o_N) [N] of the pressure sensors' offsets o_P, o_N.
    bias_stderr : float
        Its standard error [N].
    dp_offset : float
        Pressure offset difference o_P - o_N = bias / S [Pa].
    stribeck : bool
        Whether the Stribeck term (F_s != F_c) is significant, so that v_s is identified.
    lr : float
        Likelihood-ratio statistic of the Stribeck term [1] (significant above :data:`LR_STRIBECK`).
    rms, max_abs : float
        Residual of the fit on the samples used, rms and max abs [N].
    n_used, n_total : int
        Samples used (off the end stops, quasi-steady) and in the log.
    window : float
        Smoothing window [s].
    v, F : numpy.ndarray
        The samples used: smoothed velocity [m/s] and measured force S (p_P - p_N) - M a [N] (bias included).
    """

    values: dict[str, float]
    stderr: dict[str, float]
    bias: float
    bias_stderr: float
    dp_offset: float
    stribeck: bool
    lr: float
    rms: float
    max_abs: float
    n_used: int
    n_total: int
    window: float
    v: np.ndarray
    F: np.ndarray


def friction(v: np.ndarray, b_v: float, F_c: float, F_s: float, v_s: float, v_w: float) -> np.ndarray:
    """design.plant.friction_force in numpy.

    Parameters
    ----------
    v : numpy.ndarray
        Velocity [m/s].
    b_v : float
        Viscous coefficient [N/(m/s)].
    F_c, F_s : float
        Coulomb and static force [N].
    v_s, v_w : float
        Stribeck velocity and smooth-sign width [m/s].

    Returns
    -------
    numpy.ndarray
        Friction force [N].
    """
    return b_v * v + (F_c + (F_s - F_c) / (1.0 + (v / v_s) ** 2)) * v / np.sqrt(v * v + v_w * v_w)


def schema_bounds() -> dict[str, tuple[float, float]]:
    """The allowed ranges of the friction parameters, from the schema's metadata.

    Returns
    -------
    dict of str to (float, float)
        ``name -> (lo, hi)`` for :data:`design.plant.FRICTION_NAMES`, in their units.
    """
    meta = {f.name: f.metadata for f in fields(Plant)}
    return {n: (float(meta[n]["lo"]), float(meta[n]["hi"])) for n in FRICTION_NAMES}


def force_balance(log: Log, params: Params, window: float = WINDOW) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed velocity, measured friction force and the mask of usable samples.

    Parameters
    ----------
    log : Log
        The bench log.
    params : Params
        ``plant.M`` [kg], ``plant.S`` [m^2] and the end-stop contact ``recovery.y_contact`` [m].
    window : float
        Savitzky-Golay window [s] (rounded to an odd number of samples, at least 5).

    Returns
    -------
    v : numpy.ndarray
        Velocity [m/s] (Savitzky-Golay derivative of y).
    F : numpy.ndarray
        S (p_P - p_N) - M a [N], pressures smoothed by the same window (same phase and gain as a).
    use : numpy.ndarray of bool
        Off the log's ends and the end stops, and quasi-steady (:data:`KAPPA`).

    Raises
    ------
    ValueError
        When the log is shorter than 20 windows.
    """
    Ts, n = log.Ts, len(log.t)
    W = max(5, int(round(window / Ts)) | 1)
    if n < 20 * W:
        raise ValueError(f"t: the log has {n} samples ({log.t[-1] - log.t[0]:.3g} s); at least {20 * W} "
                         f"({20 * W * Ts:.3g} s, 20 smoothing windows) needed")
    pl = params.plant
    v = savgol_filter(log.y, W, POLYORDER, deriv=1, delta=Ts)
    a = savgol_filter(log.y, W, POLYORDER, deriv=2, delta=Ts)
    F = pl.S * savgol_filter(log.p_P - log.p_N, W, POLYORDER) - pl.M * a
    contact = np.abs(log.y) >= params.recovery.y_contact
    near = np.convolve(contact.astype(float), np.ones(2 * W + 1), mode="same") > 0
    use = ~near & (np.abs(a) * W * Ts <= KAPPA * (np.abs(v) + V_FLOOR))
    use[:W] = use[-W:] = False
    return v, F, use


def _check_coverage(v: np.ndarray) -> None:
    """Raise when the usable velocities miss a band the parameters need."""
    for sign, label in ((1.0, "v > 0"), (-1.0, "v < 0")):
        s = sign * v
        for name, m, need in (("creep/Stribeck", (s > 0) & (s <= V_LOW), f"0 < |v| <= {V_LOW:g} m/s"),
                              ("viscous", s >= V_HIGH, f"|v| >= {V_HIGH:g} m/s")):
            got = int(m.sum())
            if got < N_BAND_MIN:
                top = float(s[s > 0].max()) if np.any(s > 0) else 0.0
                raise ValueError(f"v: {got} usable samples with {label}, {need} ({name} range; the largest usable "
                                 f"|v| with {label} is {top:.3g} m/s); at least {N_BAND_MIN} needed: run the "
                                 "excitation of `python -m harness.identify reference`")


def _columns(v: np.ndarray, v_s: float, v_w: float) -> np.ndarray:
    """Regressors of (b_v, F_c, F_s, bias) for fixed v_s, v_w: the model is linear in them."""
    sgn = v / np.sqrt(v * v + v_w * v_w)
    g = 1.0 / (1.0 + (v / v_s) ** 2)
    return np.column_stack([v, sgn * (1.0 - g), sgn * g, np.ones_like(v)])


def _correlation_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time [samples] of the residual (initial positive sequence), >= 1."""
    x = r - r.mean()
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n] / (x @ x)
    tau = 1.0
    for k in range(1, min(n // 4, 2000)):
        if acf[k] <= 0:
            break
        tau += 2.0 * acf[k]
    return tau


def _fit(v: np.ndarray, F: np.ndarray, stribeck: bool, bounds: dict[str, tuple[float, float]]
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(b_v, F_c, F_s, ln v_s, ln v_w, bias), residual and Jacobian of one model (F_s = F_c unless stribeck).

    The Jacobian is with respect to the free variables: all six, or (b_v, F_c, ln v_w, bias) with F_s = F_c.
    """
    lo_lin = [bounds["b_v"][0], bounds["F_c"][0], bounds["F_s"][0], -np.inf]
    hi_lin = [bounds["b_v"][1], bounds["F_c"][1], bounds["F_s"][1], np.inf]
    best: tuple[float, float, float, np.ndarray] | None = None
    for v_w in V_W_GRID:
        for v_s in V_S_GRID if stribeck else V_S_GRID[:1]:
            A = _columns(v, v_s, v_w)
            if not stribeck:  # F_s = F_c: one Coulomb column
                A = np.column_stack([A[:, 0], A[:, 1] + A[:, 2], A[:, 3]])
                sol = lsq_linear(A, F, bounds=([lo_lin[0], lo_lin[1], -np.inf], [hi_lin[0], hi_lin[1], np.inf]))
                x = np.array([sol.x[0], sol.x[1], sol.x[1], sol.x[2]])
            else:
                x = lsq_linear(A, F, bounds=(lo_lin, hi_lin)).x
            cost = float(np.sum((_columns(v, v_s, v_w) @ x - F) ** 2))
            if best is None or cost < best[0]:
                best = (cost, v_s, v_w, x)
    assert best is not None
    _, v_s, v_w, x = best
    lnb = {n: (np.log(bounds[n][0]), np.log(bounds[n][1])) for n in ("v_s", "v_w")}
    if stribeck:
        z0 = np.array([x[0], x[1], x[2], np.log(v_s), np.log(v_w), x[3]])
        lo = [lo_lin[0], lo_lin[1], lo_lin[2], lnb["v_s"][0], lnb["v_w"][0], -np.inf]
        hi = [hi_lin[0], hi_lin[1], hi_lin[2], lnb["v_s"][1], lnb["v_w"][1], np.inf]

        def full(z: np.ndarray) -> np.ndarray:
            return z

    else:
        z0 = np.array([x[0], x[1], np.log(v_w), x[3]])
        lo = [lo_lin[0], lo_lin[1], lnb["v_w"][0], -np.inf]
        hi = [hi_lin[0], hi_lin[1], lnb["v_w"][1], np.inf]

        def full(z: np.ndarray) -> np.ndarray:
            return np.array([z[0], z[1], z[1], np.log(v_s), z[2], z[3]])

    z0 = np.clip(z0, np.array(lo) + 1e-12, np.array(hi) - 1e-12)

    def resid(z: np.ndarray) -> np.ndarray:
        p = full(z)
        return friction(v, p[0], p[1], p[2], np.exp(p[3]), np.exp(p[4])) + p[5] - F

    # scales: forces ~10 N (N/(m/s) for b_v), log-velocities ~1
    scale = [10.0, 10.0, 10.0, 1.0, 1.0, 10.0] if stribeck else [10.0, 10.0, 1.0, 10.0]
    sol = least_squares(resid, z0, bounds=(lo, hi), x_scale=scale, method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return full(sol.x), sol.fun, sol.jac


def identify(log: Log, params: Params, *, window: float = WINDOW) -> FrictionFit:
    """Identify the friction block and the pressure sensors' force bias from a bench log.

    Parameters
    ----------
    log : Log
        The bench log, F_ext = 0.
    params : Params
        M [kg], S [m^2], the end-stop contact [m]; the file's v_s [m/s] is kept when the Stribeck term is
        not significant.
    window : float
        Savitzky-Golay window [s].

    Returns
    -------
    FrictionFit
        The identified parameters and the fit's figures.

    Raises
    ------
    ValueError
        When the log is too short or its usable velocities miss a range (:data:`V_LOW`, :data:`V_HIGH`).
    """
    v_all, F_all, use = force_balance(log, params, window)
    v, F = v_all[use], F_all[use]
    _check_coverage(v)
    bounds = schema_bounds()
    p_red, r_red, J_red = _fit(v, F, False, bounds)
    p_full, r_full, J = _fit(v, F, True, bounds)
    tau = _correlation_time(r_full)
    s2 = float(r_full @ r_full) / (len(F) - 6)
    lr = float(r_red @ r_red - r_full @ r_full) / (s2 * tau)
    stribeck = lr > LR_STRIBECK
    if stribeck:
        p, r, cov = p_full, r_full, s2 * tau * np.linalg.pinv(J.T @ J)
        se_z = np.sqrt(np.diag(cov))
        se = [se_z[0], se_z[1], se_z[2], np.exp(p[3]) * se_z[3], np.exp(p[4]) * se_z[4], se_z[5]]
        keep_v_s = float(np.exp(p[3]))
    else:
        p, r = p_red, r_red
        cov = s2 * tau * np.linalg.pinv(J_red.T @ J_red)
        se_z = np.sqrt(np.diag(cov))
        se = [se_z[0], se_z[1], se_z[1], np.nan, np.exp(p[4]) * se_z[2], se_z[3]]
        keep_v_s = float(params.plant.v_s)
    values = {"b_v": float(p[0]), "F_c": float(p[1]), "F_s": float(p[2]), "v_s": keep_v_s,
              "v_w": float(np.exp(p[4]))}
    bias = float(p[5])
    return FrictionFit(values=values, stderr={n: float(s) for n, s in zip(FRICTION_NAMES, se[:5], strict=True)},
                       bias=bias, bias_stderr=float(se[5]), dp_offset=bias / params.plant.S, stribeck=stribeck,
                       lr=lr, rms=float(np.sqrt(np.mean(r**2))), max_abs=float(np.abs(r).max()),
                       n_used=int(use.sum()), n_total=len(log.t), window=window, v=v, F=F)

