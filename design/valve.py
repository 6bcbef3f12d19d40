"""Servodistributor flow: the ISO 6358 bench valve and its polynomial fit.

The bench valve is the simulated truth. The controller's model is the
5th-order polynomial fit of its static characteristic (valve-model.md):

.. math::

    q(p, w) = \\varphi(p) + \\psi(p, \\operatorname{sign} w)\\, w

with :math:`\\psi(p,+) = (q(p, 10) - q(p, 0))/10` and
:math:`\\psi(p,-) = (q(p, 0) - q(p, -10))/10`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from design.params import Fit, Params, Residual, Valve

BAR = 1e5  # Pa per bar: the polynomials take the pressure in bar
FIT_ORDER = 5
FIT_POINTS = 601
FIT_BEGIN = "# --- BEGIN FIT"
FIT_END = "# --- END FIT ---"


def orifice(valve: Valve, T: float, p_from: ca.SX, p_to: ca.SX) -> ca.SX:
    """Signed ISO 6358 mass flow per unit conductance from ``p_from`` to ``p_to``.

    Returns kg/(s m^3/(s Pa)) = kg/m^3 * Pa: multiply by a conductance to get kg/s.
    The roles of upstream and downstream swap, and the sign flips, for reverse flow.
    """
    hi = ca.fmax(p_from, p_to)
    lo = ca.fmin(p_from, p_to)
    x = lo / ca.fmax(hi, 1.0)  # hi >= 1 Pa avoids 0/0 at vacuum
    sub = ca.sqrt(ca.fmax(0.0, 1.0 - ((x - valve.b) / (1.0 - valve.b)) ** 2))
    g = ca.if_else(x <= valve.b, 1.0, sub)
    return ca.sign(p_from - p_to) * valve.rho0 * np.sqrt(valve.T0 / T) * hi * g


def bench_flow(valve: Valve, T: float, u_max: float, p: ca.SX, w: ca.SX) -> ca.SX:
    """Chamber inflow [kg/s] of the bench valve at pressure ``p`` [Pa], voltage ``w`` [V]."""
    w = ca.fmin(ca.fmax(w, -u_max), u_max)  # the spool saturates mechanically
    q_in = orifice(valve, T, valve.p_s, p)
    q_out = orifice(valve, T, p, valve.p_a)
    opening = ca.fabs(w) / u_max * valve.C_max
    return valve.C_leak * (q_in - q_out) + opening * ca.if_else(w > 0, q_in, -q_out)


@lru_cache(maxsize=8)
def _bench_function(valve: Valve, T: float, u_max: float) -> ca.Function:
    p, w = ca.SX.sym("p"), ca.SX.sym("w")
    return ca.Function("bench_flow", [p, w], [bench_flow(valve, T, u_max, p, w)])


def bench_flow_numeric(params: Params, p: np.ndarray, w: np.ndarray | float) -> np.ndarray:
    """Vectorised :func:`bench_flow` for numbers: p [Pa], w [V] -> q [kg/s]."""
    p = np.atleast_1d(np.asarray(p, dtype=float))
    w = np.broadcast_to(np.asarray(w, dtype=float), p.shape)
    f = _bench_function(params.valve, params.plant.T, params.domain.u_max)
    out = f.map(p.size)(p.reshape(1, -1), w.reshape(1, -1))
    return np.asarray(out).ravel()


def characteristic(params: Params, p: np.ndarray) -> dict[str, np.ndarray]:
    """phi [kg/s], psi_pos and psi_neg [kg/(s V)] of the bench valve at p [Pa]."""
    um = params.domain.u_max
    q0 = bench_flow_numeric(params, p, 0.0)
    qp = bench_flow_numeric(params, p, um)
    qn = bench_flow_numeric(params, p, -um)
    return {"phi": q0, "psi_pos": (qp - q0) / um, "psi_neg": (q0 - qn) / um}


def polyval(coeffs: tuple[float, ...] | np.ndarray, p_pa: ca.SX | np.ndarray) -> ca.SX | np.ndarray:
    """Evaluate an ascending polynomial in bar at ``p_pa`` [Pa] (Horner form)."""
    x = p_pa / BAR
    acc = coeffs[-1]
    for c in coeffs[-2::-1]:
        acc = acc * x + c
    return acc


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit`: the polynomials and the data they came from."""

    fit: Fit
    p: np.ndarray
    truth: dict[str, np.ndarray]


def _residual(res: np.ndarray, truth: np.ndarray) -> Residual:
    # Relative figures are normalised by the characteristic's own scale:
    # phi and psi(+) cross zero, so a pointwise ratio is meaningless there.
    rms = float(np.sqrt(np.mean(res**2)))
    return Residual(
        max_abs=float(np.max(np.abs(res))),
        rms_abs=rms,
        max_rel=float(np.max(np.abs(res)) / np.max(np.abs(truth))),
        rms_rel=rms / float(np.sqrt(np.mean(truth**2))),
    )


def _positive_interval(c_pos: np.ndarray, c_neg: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """Largest interval around the range's middle where both psi fits are > 0 [bar]."""
    cuts = [lo, hi]
    for c in (c_pos, c_neg):
        for root in np.roots(c[::-1]):
            if abs(root.imag) < 1e-12 and lo < root.real < hi:
                cuts.append(float(root.real))
    cuts = sorted(set(cuts))
    best = (lo, lo)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        mid = np.array([0.5 * (a + b)]) * BAR
        if polyval(c_pos, mid)[0] > 0 and polyval(c_neg, mid)[0] > 0 and b - a > best[1] - best[0]:
            best = (a, b)
    return best


def fit(params: Params) -> FitResult:
    """Least-squares fit of phi, psi(+), psi(-) as degree-5 polynomials in p [bar].

    The fit is over ``[domain.p_min, domain.p_max]`` at ``FIT_POINTS`` evenly
    spaced pressures; deterministic, so the coefficients are reproducible.
    """
    d = params.domain
    p = np.linspace(d.p_min, d.p_max, FIT_POINTS)
    truth = characteristic(params, p)
    V = np.vander(p / BAR, FIT_ORDER + 1, increasing=True)
    coeffs: dict[str, np.ndarray] = {}
    residuals: dict[str, Residual] = {}
    for name, q in truth.items():
        c, *_ = np.linalg.lstsq(V, q, rcond=None)
        coeffs[name] = c
        residuals[name] = _residual(V @ c - q, q)
    interval = _positive_interval(coeffs["psi_pos"], coeffs["psi_neg"], d.p_min / BAR, d.p_max / BAR)
    result = Fit(
        phi=tuple(float(x) for x in coeffs["phi"]),
        psi_pos=tuple(float(x) for x in coeffs["psi_pos"]),
        psi_neg=tuple(float(x) for x in coeffs["psi_neg"]),
        residual_phi=residuals["phi"],
        residual_psi_pos=residuals["psi_pos"],
        residual_psi_neg=residuals["psi_neg"],
        psi_positive_bar=interval,
    )
    return FitResult(fit=result, p=p, truth=truth)


def _toml_list(values: tuple[float, ...]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def fit_block(f: Fit) -> str:
    """The TOML text of the [fit] table, with its FIT markers."""
    lines = [
        f"{FIT_BEGIN} (generated by `python -m design fit`; do not edit by hand) ---",
        "[fit]                   # ascending coefficients, argument p in bar",
        f"phi = {_toml_list(f.phi)}          # kg/s",
        f"psi_pos = {_toml_list(f.psi_pos)}  # kg/(s V), u > 0 (supply port)",
        f"psi_neg = {_toml_list(f.psi_neg)}  # kg/(s V), u < 0 (exhaust port)",
        f"psi_positive_bar = {_toml_list(f.psi_positive_bar)}  # bar: both psi fits > 0 here",
    ]
    for name in ("phi", "psi_pos", "psi_neg"):
        r: Residual = getattr(f, f"residual_{name}")
        lines.append(f"[fit.residual_{name}]  # max/rms abs in the fit's unit; rel = abs / scale of the characteristic")
        lines += [f"max_abs = {r.max_abs!r}", f"rms_abs = {r.rms_abs!r}",
                  f"max_rel = {r.max_rel!r}", f"rms_rel = {r.rms_rel!r}"]
    lines.append(FIT_END)
    return "\n".join(lines)


def write_fit(path: Path, f: Fit) -> None:
    """Replace the FIT block of the parameter file, atomically, keeping the rest."""
    text = path.read_text()
    pattern = re.compile(re.escape(FIT_BEGIN) + r".*?" + re.escape(FIT_END), re.S)
    if not pattern.search(text):
        raise ValueError(f"parameter file {str(path)!r}: no '{FIT_BEGIN} ... {FIT_END}' block to write the fit into")
    new = pattern.sub(lambda _: fit_block(f), text)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)


def plot_fit(result: FitResult, path: Path) -> None:
    """Characteristic against fit, with residuals, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pb = result.p / BAR
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    labels = {"phi": ("phi(p)", "kg/s"), "psi_pos": ("psi(p, +)", "kg/(s V)"), "psi_neg": ("psi(p, -)", "kg/(s V)")}
    for j, (name, (title, unit)) in enumerate(labels.items()):
        q = result.truth[name]
        qf = np.asarray(polyval(getattr(result.fit, name), result.p))
        axes[0, j].plot(pb, q, "k-", label="ISO 6358 bench valve")
        axes[0, j].plot(pb, qf, "r--", label="5th-order fit")
        axes[0, j].set_title(f"{title} [{unit}]")
        axes[0, j].grid(True)
        axes[1, j].plot(pb, qf - q, "b-")
        axes[1, j].set_ylabel(f"fit - valve [{unit}]")
        axes[1, j].set_xlabel("chamber pressure p [bar]")
        axes[1, j].grid(True)
    axes[0, 0].legend()
    fig.suptitle("Servodistributor flow characteristic and its polynomial fit")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
