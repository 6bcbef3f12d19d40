"""The tune's design grid, its evaluation cases, rho, and the nominal loop's checks (pure, no simulation).

Grid (:func:`grid`): w in :data:`W_GRID` (Q = diag(w^6, w^4, w^2), R = 1: the poles of Q = I times w),
the ESO's q_w in :data:`QW_GRID`, and the super-twisting pairs of :func:`gain_pairs`. Cases
(:data:`CASES`): what every candidate is run on, see the package docstring.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from design import nominal, observer, plan
from design.params import Params

W_GRID = (5.0, 7.0, 8.0, 10.0, 12.0, 14.0)  # 1/s-scale of the nominal poles
QW_GRID = (1.0e3, 1.0e4, 1.0e5)  # (m/s^5)^2/Hz, ESO noise model
L_GRID = (3.0, 10.0, 30.0)  # m/s^3, Levant differentiator (side by side)
FIXED_PAIRS = ((150.0, 500.0), (200.0, 1000.0), (300.0, 1500.0), (700.0, 1500.0))  # (k1, k2)
LEVANT_MARGIN = 25.0  # observer.design_gains margin: its k1 meets eq. (13) only for margin > 20.85
RHO_MARGIN = 1.1  # rho = RHO_MARGIN * max|F_ext''| / M
T_F_NOMINAL = 2.0  # s, t_F of the sine cases and of the predefined-time check
DURATION = 6.0  # s per run (every case)
QUICK_TAIL = 0.3  # s after t_F per run with --quick
ROBUST_SPREAD = (("T", 303.0), ("psi_scale", 1.05))  # truth valve flow gain g = T/293 x psi_scale = 1.086
X0S = {"sine": (0.0, -0.04, 0.0), "constant": (-0.04, 0.0, 0.0)}  # paper's x_s(0) [m, m/s, m/s^2]
FLT_MIN = float(np.finfo(np.float32).tiny)  # smallest normal single-precision number
TF_SCAN = 0.05  # s, step of the scan for the largest t_F whose delta(0) is a normal float


@dataclass(frozen=True)
class Candidate:
    """One design.

    Attributes
    ----------
    kind
        Estimator: ``"eso"`` (the grid) or ``"levant"`` (side by side).
    w
        Nominal pole scale [1/s]: Q = diag(w^6, w^4, w^2).
    q_w
        ESO noise-model intensity [(m/s^5)^2/Hz].
    k1, k2
        Super-twisting gains.
    rho
        Design bound on abs(Lambda') [m/s^4].
    L
        Levant differentiator bound [m/s^3] (``kind = "levant"`` only).
    """

    kind: str
    w: float
    q_w: float
    k1: float
    k2: float
    rho: float
    L: float = 10.0

    @property
    def Q_diag(self) -> tuple[float, float, float]:
        """(w^6, w^4, w^2)."""
        return (self.w**6, self.w**4, self.w**2)

    @property
    def label(self) -> str:
        """Short name, e.g. ``w=7 q_w=1e5 k1=200 k2=1000``."""
        est = f"q_w={sci(self.q_w)}" if self.kind == "eso" else f"Levant L={self.L:g}"
        return f"w={self.w:g} {est} k1={self.k1:g} k2={self.k2:g}"


@dataclass(frozen=True)
class Case:
    """One closed-loop scenario every candidate runs (F_ext = 500 sin(0.5 t) N in all of them).

    Attributes
    ----------
    name
        Column name in the report.
    reference
        ``"sine"`` (harness.simulate.SINE) or ``"constant"`` (CONSTANT, 40 mm).
    t_F
        Predefined time [s].
    valve
        Truth valve: ``"poly"`` (matched) or ``"iso"`` (ISO 6358).
    mass_factor
        Truth moving mass / nominal (the controller keeps the nominal).
    spread
        Further truth-plant changes, ``simulate(spread=...)`` as (name, value) pairs.
    noise_scale
        Bench sensor noise times this.
    delay
        Measurement delay [samples].
    """

    name: str
    reference: str
    t_F: float
    valve: str
    mass_factor: float = 1.0
    spread: tuple[tuple[str, float], ...] = ()
    noise_scale: float = 1.0
    delay: int = 0

    def spread_dict(self, params: Params) -> dict[str, float] | None:
        """The ``spread`` argument of ``harness.simulate.simulate`` (None for the nominal truth)."""
        d = dict(self.spread)
        if self.mass_factor != 1.0:
            d["M"] = self.mass_factor * params.plant.M
        return d or None

    @property
    def nominal_sensors(self) -> bool:
        """Bench sensors at noise scale 1 without delay (the cases of the noise-level study)."""
        return self.noise_scale == 1.0 and self.delay == 0

    def describe(self) -> str:
        """One line for the report's case table."""
        truth = {"poly": "matched valve", "iso": "ISO 6358 valve"}[self.valve]
        if self.mass_factor != 1.0:
            truth += f", M x {self.mass_factor:g}"
        truth += "".join(f", {k} = {v:g}" for k, v in self.spread)
        sens = f"bench x {self.noise_scale:g}" + (f", delay {self.delay}" if self.delay else "")
        return f"| {self.name} | {self.reference} | {self.t_F:g} | {truth} | {sens} |"


CASES = (
    Case("sine", "sine", T_F_NOMINAL, "poly"),
    Case("sine ISO", "sine", T_F_NOMINAL, "iso"),
    Case("sine M+20%", "sine", T_F_NOMINAL, "poly", mass_factor=1.2),
    Case("start-up", "constant", 1.0, "poly"),
    Case("robust tF=1", "constant", 1.0, "iso", spread=ROBUST_SPREAD, noise_scale=2.0, delay=1),
    Case("robust tF=3", "constant", 3.0, "iso", spread=ROBUST_SPREAD, noise_scale=2.0, delay=1),
)
BOUND_CASE = "robust tF=1"  # run first on the whole grid: its error is a lower bound of the worst


def design_rho(params: Params, margin: float = RHO_MARGIN) -> tuple[float, float]:
    """The design bound rho of the paper's force.

    Parameters
    ----------
    params
        The parameter set (its plant mass).
    margin
        rho = margin x max abs(F_ext'')/M, rounded up to 3 digits.

    Returns
    -------
    tuple of float
        (max abs(F_ext'')/M, rho) [m/s^4].
    """
    from harness.simulate import PAPER_FORCE

    period = 2 * math.pi / PAPER_FORCE.omega
    t = np.linspace(0.0, 2 * period, 200001)
    raw = observer.measure_rho(t, -PAPER_FORCE.rate(t) / params.plant.M)  # max |Lambda'|, Lambda = -F'/M
    return raw, round_up(margin * raw, 3)


def round_up(x: float, digits: int) -> float:
    """``x`` rounded up to ``digits`` significant digits."""
    q = 10.0 ** (math.floor(math.log10(abs(x))) - digits + 1)
    return float(round(math.ceil(x / q - 1e-9) * q, 12))


def gain_pairs(rho: float, current: tuple[float, float] | None = None) -> list[tuple[float, float]]:
    """The (k1, k2) pairs of the grid, each meeting eq. (13) for ``rho``.

    Parameters
    ----------
    rho
        Design bound [m/s^4].
    current
        The parameter file's pair, added when it meets eq. (13).

    Returns
    -------
    list of tuple
        Levant's rule (k1 rounded up to 0.1, k2 to 1), :data:`FIXED_PAIRS` and ``current``, sorted.
    """
    k1, k2 = observer.design_gains(rho, LEVANT_MARGIN)
    levant = (math.ceil(k1 * 10.0) / 10.0, float(round(k2)))
    extra = {current} if current is not None and observer.check_gains(*current, rho).ok else set()
    pairs = sorted({levant, *FIXED_PAIRS, *extra})
    for a, b in pairs:
        chk = observer.check_gains(a, b, rho)
        if not chk.ok:
            raise ValueError(f"grid pair: {chk.message()}")
    return pairs


def grid(rho: float, quick: bool = False, current: tuple[float, float] | None = None) -> list[Candidate]:
    """The ESO candidates.

    Parameters
    ----------
    rho
        Design bound [m/s^4].
    quick
        Three candidates (one of which leaves the stroke on the robustness case), for the test.
    current
        The parameter file's (k1, k2), added to the pairs.

    Returns
    -------
    list of Candidate
    """
    if quick:
        return [Candidate("eso", 7.0, 1.0e5, 200.0, 1000.0, rho), Candidate("eso", 10.0, 1.0e5, 150.0, 500.0, rho),
                Candidate("eso", 10.0, 1.0e4, 200.0, 1000.0, rho)]
    pairs = gain_pairs(rho, current)
    return [Candidate("eso", w, q, k1, k2, rho) for w in W_GRID for q in QW_GRID for k1, k2 in pairs]


def levant_grid(chosen: Candidate, quick: bool = False) -> list[Candidate]:
    """Levant's differentiator at the chosen w and gains, L in :data:`L_GRID` (10 only with ``quick``)."""
    return [replace(chosen, kind="levant", L=L) for L in ((10.0,) if quick else L_GRID)]


def case_duration(case: Case, duration: float | None, quick: bool) -> float:
    """Run length of ``case`` [s]: ``duration`` if given, else :data:`DURATION` (t_F + QUICK_TAIL if quick)."""
    if duration is not None:
        return duration
    return case.t_F + QUICK_TAIL if quick else DURATION


@dataclass(frozen=True)
class PlanCheck:
    """delta(0) of one of the paper's initial conditions, and x_s at sample N of the sampled loop."""

    name: str
    x0: tuple[float, float, float]
    delta0: np.ndarray
    xs_tF: np.ndarray


def plan_checks(Q_diag: Sequence[float], Ts: float, t_F: float = T_F_NOMINAL) -> list[PlanCheck]:
    """The predefined-time check of Q: delta(0) for :data:`X0S` and x_s(t_F) of the ZOH loop it drives.

    Parameters
    ----------
    Q_diag
        Diagonal of the nominal weight.
    Ts
        Sample period [s].
    t_F
        Predefined time [s].

    Returns
    -------
    list of PlanCheck
        One per initial condition; the predefined time holds when x_s(t_F) is 0 to rounding.
    """
    c = nominal.chain(3, np.diag(Q_diag))
    Acl, G, _ = plan.sampled_loop(c, Ts)
    E = nominal.delta_transition(c, Ts)  # delta_{k+1} = E delta_k, as the embedded step
    N = int(plan.horizon_samples(t_F, Ts))
    out = []
    for name, x0 in X0S.items():
        d0 = plan.delta0_sampled(c, t_F, np.array(x0), Ts)
        x, d = np.array(x0, dtype=float), d0.copy()
        for _ in range(N):
            x, d = Acl @ x + G @ d, E @ d
        out.append(PlanCheck(name, x0, d0, x))
    return out


@lru_cache(maxsize=64)
def float_tf_limit(w: float, Ts: float, t_F_hi: float = 10.0) -> float:
    """The largest t_F for which delta(0) of Q = diag(w^6, w^4, w^2) stays a normal float.

    Parameters
    ----------
    w
        Nominal pole scale [1/s].
    Ts
        Sample period [s].
    t_F_hi
        End of the scan [s] (step :data:`TF_SCAN`).

    Returns
    -------
    float
        The largest t_F of the scan below which every component of delta(0), for both of the paper's
        x_s(0), is >= FLT_MIN [s]; ``t_F_hi`` if it never fails.
    """
    c = nominal.chain(3, np.diag((w**6, w**4, w**2)))
    x0s = np.array(list(X0S.values())).T
    last = 0.0
    for t in np.arange(TF_SCAN, t_F_hi + 1e-9, TF_SCAN):
        if np.min(np.abs(plan.plan_gain(c, float(t), Ts) @ x0s)) < FLT_MIN:
            return last
        last = float(round(t, 6))
    return last


def poles_nominal(w: float) -> np.ndarray:
    """Closed-loop poles of the nominal loop of Q = diag(w^6, w^4, w^2) [1/s]."""
    c = nominal.chain(3, np.diag((w**6, w**4, w**2)))
    return np.linalg.eigvals(c.Ac)


def fmt_poles(p: np.ndarray) -> str:
    """Poles as '-a, -b±cj' (3 significant digits), conjugate pairs once, ordered by magnitude."""
    p = np.asarray(p, dtype=complex)
    parts = []
    for z in sorted(p, key=lambda z: (abs(z), -z.imag)):
        if z.imag < -1e-9 * max(1.0, abs(z)):
            continue
        if abs(z.imag) <= 1e-9 * max(1.0, abs(z)):
            parts.append(f"{z.real:.3g}")
        else:
            parts.append(f"{z.real:.3g}±{z.imag:.3g}j")
    return ", ".join(parts)


def sci(x: float) -> str:
    """1e4-style short form of a power-of-ten-ish number."""
    s = f"{x:.2g}"
    if "e" not in s:
        return f"{x:g}"
    m, e = s.split("e")
    return f"{m}e{int(e)}"
