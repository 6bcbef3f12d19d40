"""Shared by the test modules: the import path, and helpers two or more modules need.

- the import path: the repository root is importable (``import design``) without installing it;
- certificate (tests/test_interval.py, test_enclosure.py, test_certificate.py): random expressions
  and boxes, and the ``phi_fns`` fixture (it uses the requesting module's ``p``);
- Lie derivatives (tests/test_lie_derivative.py, test_exact_zero.py, test_normal_form.py): :func:`evaluate`;
- control law (tests/test_control_law.py, test_control_law_eso.py): one step and its state and
  diagnostics by field name (design/signals.py).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
import pytest

from design import signals

if TYPE_CHECKING:
    from design.control_law import Controller
    from design.params import Params

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

pytest_plugins = ["tests.require_tools"]  # REQUIRE_TOOLS=1: a missing tool fails, naming it


# --- certificate: random expressions and boxes, Phi ---------------------------------------------


@pytest.fixture(scope="module")
def phi_fns(p: Params) -> dict[int, ca.Function]:
    """Phi for sign u = +1 and -1 as SX Functions of x = [p_N, p_P, v, y], built as certify() builds them."""
    from design import derived  # here, not at the top: a broken design module fails its tests only

    terms = derived.actuator_terms(p)
    m, nf = terms.model, terms.nf
    return {s: ca.Function("Phi_s", [m.x], [ca.simplify(ca.substitute(nf.Phi, m.su, ca.SX(s)))]) for s in (1, -1)}


def random_expression(rng: np.random.Generator, xs: list[ca.SX], depth: int) -> ca.SX:
    """A random polynomial/rational expression tree over xs with + - * / sq neg and constants."""
    if depth == 0 or rng.random() < 0.15:
        if rng.random() < 0.3:
            return ca.SX(float(rng.uniform(-3, 3)))
        return xs[int(rng.integers(len(xs)))]
    op = rng.choice(["add", "sub", "mul", "div", "sq", "neg", "twice"])
    a = random_expression(rng, xs, depth - 1)
    if op == "sq":
        return a * a if rng.random() < 0.5 else a**2
    if op == "neg":
        return -a
    if op == "twice":
        return a + a
    b = random_expression(rng, xs, depth - 1)
    if op == "add":
        return a + b
    if op == "sub":
        return a - b
    if op == "mul":
        return a * b
    # Rational: keep most denominators away from 0 so most bounds are finite.
    return a / (1.5 + b * b) if rng.random() < 0.7 else a / b


def random_boxes(rng: np.random.Generator, n_dim: int, n_box: int) -> tuple[np.ndarray, np.ndarray]:
    c = rng.uniform(-3, 3, (n_dim, n_box))
    w = rng.uniform(0, 2, (n_dim, n_box)) * (rng.random((n_dim, n_box)) > 0.1)  # some zero-width sides
    return c - w / 2, c + w / 2


def sample_in(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """n points per box, including the corners lo and hi: shape (dim, boxes, n)."""
    t = rng.random((*lo.shape, n))
    t[..., 0], t[..., 1] = 0.0, 1.0
    return lo[..., None] + t * (hi - lo)[..., None]


def uses_op(e: ca.SX, x: ca.SX, op: int) -> bool:
    f = ca.Function("u", [x], [e])
    return any(f.instruction_id(k) == op for k in range(f.n_instructions()))


def check_enclosure(f: ca.Function, lo: np.ndarray, hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray,
                    rng: np.random.Generator) -> int:
    pts = sample_in(rng, lo, hi, 40)
    dim, nb, ns = pts.shape
    vals = np.asarray(f.map(nb * ns)(pts.reshape(dim, -1))).reshape(nb, ns)
    finite = np.isfinite(vals)
    # The defining property of an interval enclosure: every point value lies in [lo, hi].
    inside = (vals >= b_lo[:, None]) & (vals <= b_hi[:, None])
    assert np.all(inside | ~finite), f"{f}: {np.sum(~inside & finite)} sample values outside the enclosure"
    return int(np.sum(finite))


# --- Lie derivatives ------------------------------------------------------------------------


def evaluate(x: ca.SX, e: ca.SX, points: np.ndarray, w: ca.SX | None = None, W: np.ndarray | None = None
             ) -> np.ndarray:
    """Evaluate e(x[, w]) at the columns of points (and of W)."""
    if w is None:
        return np.asarray(ca.Function("f", [x], [e]).map(points.shape[1])(points)).ravel()
    return np.asarray(ca.Function("f", [x, w], [e]).map(points.shape[1])(points, W)).ravel()


# --- control law: the step, its state and diagnostics by field name -----------------------------


DIAG = {name: i for i, name in enumerate(signals.DIAG_NAMES)}
IDX = {name: i for i, name in enumerate(signals.STATE_NAMES)}
DELTA = slice(IDX["delta_1"], IDX["delta_3"] + 1)
MEAS = np.array([2.0e5, 6.0e5, 0.1, 0.01, 0.5])  # p_N, p_P, v, y, a: asymmetric pressures, Phi(+) != Phi(-)
REF = np.array([0.005, 0.05, 0.2, 0.3])          # y_ref and its first three derivatives


def make_state(**values: float) -> np.ndarray:
    """A controller state vector built by field name; unnamed fields are 0."""
    unknown = set(values) - set(signals.STATE_NAMES)
    assert not unknown, unknown
    return np.array([float(values.get(name, 0.0)) for name in signals.STATE_NAMES])


def step(c: Controller, state: np.ndarray, meas: np.ndarray = MEAS, ref: np.ndarray = REF
         ) -> tuple[float, np.ndarray, np.ndarray]:
    u, nxt, diag = c.step(state, meas, ref)
    return float(u), np.asarray(nxt).ravel(), np.asarray(diag).ravel()


def status_of(d: np.ndarray) -> int:
    return int(d[DIAG["status"]])
