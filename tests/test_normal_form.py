"""The normal form (design/normal_form.py, through design/lie.py): Phi, Psi, Lambda, and signals that
replace the model of a derivative, on textbook systems with known answers.

References: Isidori, *Nonlinear Control Systems*, 3rd ed., sections 4.1-4.2 (relative degree,
normal form); Khalil, *Nonlinear Systems*, 3rd ed., section 13.2.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from design import lie
from tests.conftest import evaluate

RNG = np.random.default_rng(20261212)


# --- (2) mass-spring-damper: m q'' = -k q - c q' + u ----------------------------------------------

MASS, STIFF, DAMP = 3.0, 40.0, 1.5


def mechanical() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    x = ca.SX.sym("x", 2)  # [q, q']
    q, dq = x[0], x[1]
    f = ca.vertcat(dq, (-STIFF * q - DAMP * dq) / MASS)
    g = ca.vertcat(0, 1.0 / MASS)
    return x, f, g, q


def test_mechanical_normal_form() -> None:
    x, f, g, h = mechanical()
    nf = lie.normal_form(f, g, h, x)
    # Closed form: q'' = (-k q - c q')/m + u/m: r = 2, Phi = 1/m, Psi = (-k q - c q')/m.
    assert nf.r == 2
    assert lie.is_identically_zero(nf.lglf[0])
    pts = RNG.uniform(-2, 2, (2, 300))
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1.0 / MASS, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), (-STIFF * pts[0] - DAMP * pts[1]) / MASS, rtol=1e-13,
                               atol=1e-14)
    np.testing.assert_allclose(evaluate(x, nf.lf[1], pts), pts[1], rtol=1e-15)


def test_mechanical_force_disturbance() -> None:
    x, f, g, h = mechanical()
    d = ca.vertcat(0, 1.0 / MASS)  # external force w acts like u
    nf = lie.normal_form(f, g, h, x, d=d)
    assert nf.r == 2 and nf.w.numel() == 2
    W = RNG.uniform(-10, 10, (2, 200))
    pts = RNG.uniform(-2, 2, (2, 200))
    # Closed form: Lambda = w / m (matched disturbance).
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), W[0] / MASS, rtol=1e-15)
    # Psi and Phi unchanged by the disturbance.
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), (-STIFF * pts[0] - DAMP * pts[1]) / MASS, rtol=1e-13,
                               atol=1e-14)


def test_mechanical_state_dependent_unmatched_disturbance() -> None:
    x, f, g, h = mechanical()
    c0 = 0.3
    d = ca.vertcat(c0, x[0])  # w enters q' directly (c0 w) and q'' through q w
    nf = lie.normal_form(f, g, h, x, d=d)
    W = RNG.uniform(-10, 10, (2, 200))
    pts = RNG.uniform(-2, 2, (2, 200))
    # By hand: y' = q' + c0 w, y'' = f2 + g2 u + q w + c0 w', so Lambda = q w + c0 w'.
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), pts[0] * W[0] + c0 * W[1], rtol=1e-13, atol=1e-14)
    # Lambda vanishes exactly when w = 0.
    assert np.all(evaluate(x, nf.Lambda, pts, nf.w, np.zeros((2, 200))) == 0.0)


def test_disturbance_changes_relative_degree_raises() -> None:
    # x1' = x2 + w x3, x2' = x3, x3' = u, y = x1: r = 3 generically, but once w acts, u appears in y''.
    x = ca.SX.sym("x", 3)
    f = ca.vertcat(x[1], x[2], 0)
    g = ca.vertcat(0, 0, 1)
    assert lie.relative_degree(f, g, x[0], x) == 3
    with pytest.raises(ValueError, match="relative degree differs"):
        lie.normal_form(f, g, x[0], x, d=ca.vertcat(x[2], 0, 0))


def test_relative_degree_one_with_disturbance() -> None:
    # x' = -2 x + 3 u + x w, y = x: r = 1, Phi = 3, Psi = -2 x, Lambda = x w (by hand).
    x = ca.SX.sym("x", 1)
    nf = lie.normal_form(-2 * x, ca.SX(3.0), x[0], x, d=x)
    assert nf.r == 1 and nf.w.numel() == 1
    pts = RNG.uniform(-2, 2, (1, 50))
    W = RNG.uniform(-5, 5, (1, 50))
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 3.0, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), -2 * pts[0], rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), pts[0] * W[0], rtol=1e-15)


# --- normal_form_with_signals: an available signal replaces the model of a derivative -------------
#
# Mass-spring-damper driven by a force actuator with lag (relative degree 3), x = [q, q', F_a]:
#     m q'' = -k q - c q' + F_a + w,   tau F_a' = u - F_a,   y = q.
# By hand: y'' = (-k q - c q' + F_a + w)/m, and differentiating once more,
#     y''' = (-k q' - c q'' + F_a')/m + w'/m.
# Model of q'' (normal_form): q'' = (-k q - c q' + F_a + w)/m, so
#     Phi = 1/(m tau),  Psi = (-k q' - c (-k q - c q' + F_a)/m - F_a/tau)/m,  Lambda = -c w/m^2 + w'/m.
# Acceleration signal s for q'' (available = {1: s}); s contains w, so
#     Phi = 1/(m tau),  Psi_s = (-k q' - c s - F_a/tau)/m,  Lambda_s = w'/m.
# Dyadic constants keep every float operation exact, so identities can go through the exact zero_test.

LM, LK, LC, LTAU = 2.0, 40.0, 1.5, 0.25


def lagged() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    x = ca.SX.sym("x", 3)  # [q, q', F_a]
    q, dq, Fa = x[0], x[1], x[2]
    f = ca.vertcat(dq, (-LK * q - LC * dq + Fa) / LM, -Fa / LTAU)
    g = ca.vertcat(0, 0, 1.0 / LTAU)
    d = ca.vertcat(0, 1.0 / LM, 0)
    return x, f, g, q, d


def test_signals_textbook_model_case() -> None:
    x, f, g, h, d = lagged()
    nf = lie.normal_form(f, g, h, x, d=d)
    assert nf.r == 3 and nf.signals.numel() == 0 and nf.available == ()
    pts = RNG.uniform(-2, 2, (3, 300))
    W = RNG.uniform(-10, 10, (3, 300))
    q, dq, Fa = pts
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1 / (LM * LTAU), rtol=1e-15)
    want = (-LK * dq - LC * (-LK * q - LC * dq + Fa) / LM - Fa / LTAU) / LM  # by hand, above
    np.testing.assert_allclose(evaluate(x, nf.Psi, pts), want, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), -LC * W[0] / LM**2 + W[1] / LM, rtol=1e-14,
                               atol=1e-14)


def test_signals_textbook_acceleration() -> None:
    x, f, g, h, d = lagged()
    s = ca.SX.sym("s")
    nf = lie.normal_form_with_signals(f, g, h, x, d=d, available={1: s})
    assert nf.r == 3 and nf.available == (1,) and nf.signals.numel() == 1 and nf.signals[0].name() == "s"
    pts = RNG.uniform(-2, 2, (3, 300))
    S = RNG.uniform(-50, 50, (1, 300))
    W = RNG.uniform(-10, 10, (3, 300))
    q, dq, Fa = pts
    xs = ca.vertcat(x, s)
    # Hand-derived answer above: Psi_s = (-k q' - c s - F_a/tau)/m, Lambda_s = w'/m, Phi = 1/(m tau).
    np.testing.assert_allclose(evaluate(xs, nf.Psi, np.vstack([pts, S])), (-LK * dq - LC * S[0] - Fa / LTAU) / LM,
                               rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), W[1] / LM, rtol=1e-15)
    np.testing.assert_allclose(evaluate(x, nf.Phi, pts), 1 / (LM * LTAU), rtol=1e-15)
    assert not ca.depends_on(nf.Psi, ca.vertcat(x[0], nf.w))  # no q (it came only through q''), no w
    assert not ca.depends_on(nf.Lambda, ca.vertcat(x, s, nf.w[0]))
    # Same y''' as the model decomposition once s is the true q'' (exact zero test: dyadic constants).
    model = lie.normal_form(f, g, h, x, d=d)
    s_true = f[1] + d[1] * nf.w[0]
    diff = (ca.substitute(nf.Psi, s, s_true) + nf.Lambda
            - ca.substitute(model.Psi + model.Lambda, model.w, nf.w))
    res = lie.zero_test(diff, ca.vertcat(x, nf.w))
    assert res.zero and res.p_false_zero < 1e-60


def test_signals_two_signals_and_unused_signal() -> None:
    x, f, g, h, d = lagged()
    sq, s, sy = ca.SX.sym("sq"), ca.SX.sym("s"), ca.SX.sym("sy")
    # Signals for q' and q'': by hand Psi = (-k sq - c s - F_a/tau)/m; ordered by state index.
    nf = lie.normal_form_with_signals(f, g, h, x, d=d, available={1: s, 0: sq})
    assert nf.available == (0, 1) and [nf.signals[j].name() for j in range(2)] == ["sq", "s"]
    pts = RNG.uniform(-2, 2, (5, 200))
    want = (-LK * pts[3] - LC * pts[4] - pts[2] / LTAU) / LM
    np.testing.assert_allclose(evaluate(ca.vertcat(x, sq, s), nf.Psi, pts), want, rtol=1e-13, atol=1e-12)
    # Without a disturbance direction Lambda is 0, as in normal_form.
    nf0 = lie.normal_form_with_signals(f, g, h, x, available={1: sy})
    assert float(ca.evalf(nf0.Lambda)) == 0.0 and ca.depends_on(nf0.Psi, sy)


def test_signals_state_dependent_disturbance_stays_in_lambda() -> None:
    # F_a' = (u - F_a)/tau + F_a w as well: w also drives F_a, which has no signal, so that part stays.
    x, f, g, h, _ = lagged()
    d = ca.vertcat(0, 1.0 / LM, x[2])
    s = ca.SX.sym("s")
    model = lie.normal_form(f, g, h, x, d=d)
    nf = lie.normal_form_with_signals(f, g, h, x, d=d, available={1: s})
    pts = RNG.uniform(-2, 2, (3, 200))
    W = RNG.uniform(-10, 10, (3, 200))
    # By hand: model Lambda = -c w/m^2 + w'/m + F_a w/m; with s for q'': Lambda_s = w'/m + F_a w/m.
    np.testing.assert_allclose(evaluate(x, model.Lambda, pts, model.w, W),
                               -LC * W[0] / LM**2 + W[1] / LM + pts[2] * W[0] / LM, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(evaluate(x, nf.Lambda, pts, nf.w, W), W[1] / LM + pts[2] * W[0] / LM, rtol=1e-13,
                               atol=1e-13)


def test_signals_empty_is_normal_form() -> None:
    x, f, g, h, d = lagged()
    for avail in (None, {}):
        a, b = lie.normal_form_with_signals(f, g, h, x, d=d, available=avail), lie.normal_form(f, g, h, x, d=d)
        assert a.r == b.r and a.available == () and a.signals.numel() == 0
        for name in ("Phi", "Psi", "Lambda"):
            assert str(getattr(a, name)) == str(getattr(b, name))


def test_signals_reject_signal_containing_u() -> None:
    # Lagged system: g_2 = 1/tau != 0, so a signal for F_a' would contain u and hide the input.
    x, f, g, h, d = lagged()
    with pytest.raises(ValueError, match=r"available\[2\]: g\[2\] is not identically zero"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={2: ca.SX.sym("sF")})
    # Force-driven mass-spring-damper (r = 2): the acceleration contains u (g_1 = 1/m).
    xm, fm, gm, hm = mechanical()
    with pytest.raises(ValueError, match="would contain u"):
        lie.normal_form_with_signals(fm, gm, hm, xm, available={1: ca.SX.sym("acc")})
    # ... also when g_i is zero only up to a sign symbol it does not vanish for: g = su (not zero).
    su = ca.SX.sym("su")
    with pytest.raises(ValueError, match="would contain u"):
        lie.normal_form_with_signals(fm, ca.vertcat(0, su), hm, xm, available={1: ca.SX.sym("acc")})


def test_signals_reject_bad_arguments() -> None:
    x, f, g, h, d = lagged()
    s = ca.SX.sym("s")
    with pytest.raises(ValueError, match=r"available\[3\]: not a state index; allowed are the integers 0..2"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={3: s})
    with pytest.raises(ValueError, match="not a state index"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={"v": s})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="one scalar symbol"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={1: 2 * s})
    with pytest.raises(ValueError, match="one scalar symbol"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={1: ca.SX.sym("s2", 2)})
    with pytest.raises(ValueError, match="state or disturbance symbol"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={1: x[0]})
    with pytest.raises(ValueError, match=r"already used for available\[0\]"):
        lie.normal_form_with_signals(f, g, h, x, d=d, available={0: s, 1: s})
