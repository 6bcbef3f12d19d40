"""The tune's search space, its candidates as parameter sets, and the nominal loop's checks (no simulation).

A candidate is ``x = log10 [w, k1, k2, q_w]``: the nominal pole scale w [1/s] (Q = diag(w^6, w^4, w^2),
R = 1: the poles of Q = I times w), the super-twisting gains k1 [(m/s^3)/(m/s^2)^(1/2)] and k2 [m/s^4],
and the ESO's noise-model intensity q_w [(m/s^5)^2/Hz]. Log scales because each spans decades. rho stays
the parameter file's (a design bound from the force, :func:`design_rho`), and eq. (13) for it is a
constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from design import nominal, observer, plan
from design.params import Params

NAMES = ("w", "k1", "k2", "q_w")
UNITS = {"w": "1/s", "k1": "(m/s^3)/(m/s^2)^(1/2)", "k2": "m/s^4", "q_w": "(m/s^5)^2/Hz"}
# The space [lo, hi] per coordinate: w from a loop slower than the paper's force (0.5 rad/s x 8) to one
# whose fastest pole is near the 1 kHz sampling's Nyquist / 10; gains and q_w over the decades where
# the suite's errors change (the file's design inside each).
BOUNDS = {"w": (4.0, 40.0), "k1": (30.0, 3.0e4), "k2": (100.0, 1.0e5), "q_w": (1.0e3, 1.0e14)}
ON_BOUND = 0.01  # a coordinate within 1 % of its log-range from a bound is "on the bound"
RHO_MARGIN = 1.1  # rho = RHO_MARGIN * max|F_ext''| / M
X0S = {"sine": (0.0, -0.04, 0.0), "constant": (-0.04, 0.0, 0.0)}  # paper's x_s(0) [m, m/s, m/s^2]
FLT_MIN = float(np.finfo(np.float32).tiny)  # smallest normal single-precision number
TF_SCAN = 0.05  # s, step of the scan for the largest t_F whose delta(0) is a normal float
DIGITS = 3  # significant digits of the values written into the parameter file


@dataclass(frozen=True)
class Candidate:
    """One design: w [1/s], k1, k2, q_w (units in :data:`UNITS`)."""

    w: float
    k1: float
    k2: float
    q_w: float

    @classmethod
    def from_x(cls, x: np.ndarray) -> Candidate:
        """The candidate at ``x = log10 [w, k1, k2, q_w]``."""
        return cls(*(float(10.0 ** v) for v in np.asarray(x, dtype=float)))

    @classmethod
    def of(cls, params: Params) -> Candidate:
        """The parameter file's design (w from Q_diag[2] = w^2)."""
        cp = params.controller
        return cls(math.sqrt(cp.Q_diag[2]), cp.k1, cp.k2, params.estimator.q_w)

    @property
    def x(self) -> np.ndarray:
        return np.log10([self.w, self.k1, self.k2, self.q_w])

    @property
    def Q_diag(self) -> tuple[float, float, float]:
        return (self.w**6, self.w**4, self.w**2)

    def rounded(self) -> Candidate:
        """The values as written into the parameter file (:data:`DIGITS` significant digits)."""
        return Candidate(*(float(f"{v:.{DIGITS - 1}e}") for v in (self.w, self.k1, self.k2, self.q_w)))

    def params(self, params: Params) -> Params:
        """``params`` with this design (Q_diag, k1, k2 in [controller], q_w in [estimator])."""
        cp = replace(params.controller, Q_diag=self.Q_diag, k1=self.k1, k2=self.k2)
        return replace(params, controller=cp, estimator=replace(params.estimator, q_w=self.q_w))

    def on_bound(self) -> list[str]:
        """The coordinates within :data:`ON_BOUND` of their log-range from a bound."""
        out = []
        for n, v in zip(NAMES, self.x, strict=True):
            lo, hi = (math.log10(b) for b in BOUNDS[n])
            if min(v - lo, hi - v) <= ON_BOUND * (hi - lo):
                out.append(n)
        return out

    def label(self) -> str:
        return f"w = {self.w:.4g} 1/s, k1 = {self.k1:.4g}, k2 = {self.k2:.4g}, q_w = {self.q_w:.3g}"


def bounds() -> list[tuple[float, float]]:
    """The log10 bounds of :data:`NAMES`, the optimiser's box."""
    return [(math.log10(BOUNDS[n][0]), math.log10(BOUNDS[n][1])) for n in NAMES]


def gain_margin(c: Candidate, rho: float) -> float:
    """How far eq. (13) holds, read as ``observer.check_gains`` reads it (k2 > rho, k1 > 1.4 sqrt(k2 + rho)):
    min(k2 / rho, k1 / (1.4 sqrt(k2 + rho))) - 1, > 0 when it holds; graded, so the optimiser sees how far."""
    return min(c.k2 / rho, c.k1 / (1.4 * math.sqrt(c.k2 + rho))) - 1.0


def design_rho(params: Params, margin: float = RHO_MARGIN) -> tuple[float, float]:
    """The design bound rho of the paper's force: (max abs(F_ext'')/M, rho = margin x it rounded up) [m/s^4]."""
    from harness.simulate import PAPER_FORCE

    period = 2 * math.pi / PAPER_FORCE.omega
    t = np.linspace(0.0, 2 * period, 200001)
    raw = observer.measure_rho(t, -PAPER_FORCE.rate(t) / params.plant.M)  # max |Lambda'|, Lambda = -F'/M
    q = 10.0 ** (math.floor(math.log10(abs(margin * raw))) - 2)
    return raw, float(round(math.ceil(margin * raw / q - 1e-9) * q, 12))


@lru_cache(maxsize=64)
def float_tf_limit(w: float, Ts: float, t_F_hi: float = 10.0) -> float:
    """The largest t_F [s] (scan step :data:`TF_SCAN`) below which every component of delta(0) of
    Q = diag(w^6, w^4, w^2), for both of the paper's x_s(0), is a normal float (>= FLT_MIN)."""
    c = nominal.chain(3, np.diag((w**6, w**4, w**2)))
    x0s = np.array(list(X0S.values())).T
    last = 0.0
    for t in np.arange(TF_SCAN, t_F_hi + 1e-9, TF_SCAN):
        if np.min(np.abs(plan.plan_gain(c, float(t), Ts) @ x0s)) < FLT_MIN:
            return last
        last = float(round(t, 6))
    return last
