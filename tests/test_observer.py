"""Super-twisting disturbance observer (design/observer.py), spec section 6 (eqs. (8)-(13), (15)) and section 9."""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest

from design import observer

TS = 1e-3  # spec section 7: 1 ms
K1, K2 = 700.0, 1000.0  # spec section 6: the paper's gains


# --- gain condition (13), reading k2 > rho, k1 > 1.4 sqrt(k2 + rho) -------------------------------------


def test_paper_gains_fail_for_rho_1100() -> None:
    # Spec section 9: |Lambda'| peaks near 1.1e3 > k2 = 1000, so k2 > rho fails.
    chk = observer.check_gains(K1, K2, 1100.0)
    assert not chk.k2_ok and not chk.ok
    assert chk.k1_ok  # 700 > 1.4 sqrt(2100) = 64.2
    np.testing.assert_allclose(chk.k1_required, 1.4 * math.sqrt(2100.0), rtol=1e-15)  # by hand
    assert "FAILS" in chk.message()


def test_paper_gains_hold_for_rho_900() -> None:
    chk = observer.check_gains(K1, K2, 900.0)
    assert chk.k2_ok and chk.k1_ok and chk.ok
    np.testing.assert_allclose(chk.k1_required, 1.4 * math.sqrt(1900.0), rtol=1e-15)  # by hand


def test_k1_condition_reading() -> None:
    # With the reading k1 > 1.4 sqrt(k2 + rho): k2 = 100, rho = 21 gives 1.4 * 11 = 15.4 (by hand).
    assert observer.check_gains(15.5, 100.0, 21.0).k1_ok
    assert not observer.check_gains(15.3, 100.0, 21.0).k1_ok
    # The other reading, 1.4 sqrt(k2) + rho = 35, would reject k1 = 20: this one accepts it.
    assert observer.check_gains(20.0, 100.0, 21.0).k1_ok
    # Strict inequalities.
    assert not observer.check_gains(100.0, 50.0, 50.0).k2_ok


@pytest.mark.parametrize("args", [(-1.0, 1.0, 1.0), (1.0, -1.0, 1.0), (1.0, 1.0, math.nan), (1.0, math.inf, 1.0)])
def test_check_gains_rejects_bad_numbers(args: tuple[float, float, float]) -> None:
    with pytest.raises(ValueError):
        observer.check_gains(*args)


@pytest.mark.parametrize("rho", [1.0, 900.0, 1100.0, 5e4])
@pytest.mark.parametrize("margin", [1.0, 1.5, 3.0])
def test_design_gains(rho: float, margin: float) -> None:
    k1, k2 = observer.design_gains(rho, margin)
    # Levant's rule (spec section 9): k1 = 1.5 sqrt(L), k2 = 1.1 L with L = margin * rho.
    np.testing.assert_allclose([k1, k2], [1.5 * math.sqrt(margin * rho), 1.1 * margin * rho], rtol=1e-15)
    assert k2 > rho
    assert observer.check_gains(k1, k2, rho).k2_ok


def test_design_gains_k1_condition_threshold() -> None:
    # k1^2 = 2.25 L > 1.96 (1.1 L + rho)  <=>  L > 1.96 / 0.094 rho = 20.85 rho (by hand).
    threshold = 1.96 / (2.25 - 1.96 * 1.1)
    for rho in (10.0, 1100.0):
        assert observer.check_gains(*observer.design_gains(rho, 1.01 * threshold), rho).ok
        assert not observer.check_gains(*observer.design_gains(rho, 0.99 * threshold), rho).k1_ok


def test_design_gains_docstring_claim() -> None:
    # design_gains docstring: k1 meets eq. (13) for L > 20.85 rho (2.25 L > 1.96 (1.1 L + rho), by hand).
    rho = 1100.0
    assert observer.check_gains(*observer.design_gains(rho, 20.9), rho).k1_ok
    assert not observer.check_gains(*observer.design_gains(rho, 20.8), rho).k1_ok


@pytest.mark.parametrize("rho,margin", [(0.0, 1.5), (-5.0, 1.5), (math.nan, 1.5), (100.0, 0.5), (100.0, math.inf)])
def test_design_gains_rejects(rho: float, margin: float) -> None:
    with pytest.raises(ValueError):
        observer.design_gains(rho, margin)


def test_enforce_gains_warns_or_raises() -> None:
    with pytest.warns(observer.GainConditionWarning, match="k2 > rho FAILS"):
        chk = observer.enforce_gains(K1, K2, 1100.0)
    assert not chk.ok
    with pytest.raises(ValueError, match="FAILS"):
        observer.enforce_gains(K1, K2, 1100.0, strict=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert observer.enforce_gains(K1, K2, 900.0).ok
        assert observer.enforce_gains(K1, K2, 900.0, strict=True).ok


# --- rho from a run ------------------------------------------------------------------------------------


@pytest.mark.parametrize("A,w", [(2.2e3, 0.5), (1.0, 3.0), (73.5, 20.0)])
def test_measure_rho_sine(A: float, w: float) -> None:
    t = np.arange(0.0, 2 * math.pi / w * 1.25, 1e-3)
    # max |d/dt A sin(w t)| = A w (closed form).
    np.testing.assert_allclose(observer.measure_rho(t, A * np.sin(w * t)), A * w, rtol=1e-3)


def test_measure_rho_spec_disturbance() -> None:
    # Spec section 9: F = 500 sin(0.5 t), Lambda = b_v F / M^2 - F'/M; |Lambda'| peaks near 1.1e3.
    M, b_v = 3.4, 50.0
    t = np.arange(0.0, 30.0, 1e-3)
    lam = b_v * 500 * np.sin(0.5 * t) / M**2 - 250 * np.cos(0.5 * t) / M
    rho = observer.measure_rho(t, lam)
    # Closed form: amplitude of Lambda' = 500 sqrt((0.5 b_v / M^2)^2 + (0.25 / M)^2) = 1081.9 m/s^4.
    np.testing.assert_allclose(rho, 500 * math.hypot(0.5 * b_v / M**2, 0.25 / M), rtol=1e-3)
    assert not observer.check_gains(K1, K2, rho).k2_ok


def test_measure_rho_rejects() -> None:
    with pytest.raises(ValueError):
        observer.measure_rho(np.arange(5.0), np.arange(4.0))
    with pytest.raises(ValueError):
        observer.measure_rho(np.arange(2.0), np.arange(2.0))


# --- one correction -------------------------------------------------------------------------------------


def correction_function(scheme: str, k1: float = K1, k2: float = K2, Ts: float = TS) -> ca.Function:
    s, sp, v1, ut = ca.SX.sym("s"), ca.SX.sym("sp"), ca.SX.sym("v1"), ca.SX.sym("ut")
    c = observer.correct(s, sp, v1, k1, k2, Ts, scheme)
    s_next, v1_next = observer.predict(c, ut, k2, Ts, scheme)
    return ca.Function("obs", [s, sp, v1, ut], [c.e, c.z, c.v1, c.s_hat, s_next, v1_next])


def test_implicit_correction_solves_its_equation() -> None:
    f = correction_function("implicit")
    thr = TS**2 * K2  # the set |w| <= Ts^2 k2 where e = 0
    rng = np.random.default_rng(4)
    w_in = rng.uniform(-thr, thr, 500)
    w_out = np.concatenate([rng.uniform(thr, 50.0, 500), -rng.uniform(thr, 50.0, 500),
                            thr * (1 + np.logspace(-9, 0, 20)), -thr * (1 + np.logspace(-9, 0, 20))])
    for w in np.concatenate([w_in, w_out, [0.0, thr, -thr]]):
        s_prior, v1 = float(rng.uniform(-5, 5)), float(rng.uniform(-100, 100))
        e, z, v1n, s_hat, _, _ = (float(a) for a in f(s_prior + w, s_prior, v1, 0.0))
        zeta = (v1n - v1) / (TS * K2)
        # Defining equation (observer.correct docstring, implicit Euler of eq. (11)):
        # e + Ts k1 |e|^(1/2) sign e + Ts^2 k2 zeta = w, zeta in Sign(e).
        lhs = e + TS * K1 * math.sqrt(abs(e)) * np.sign(e) + TS**2 * K2 * zeta
        np.testing.assert_allclose(lhs, w, rtol=1e-12, atol=1e-15 * max(1.0, abs(w)) + 1e-12 * abs(v1) * TS**2 * K2)
        if abs(w) <= thr:
            assert e == 0.0 and abs(zeta) <= 1.0 + 1e-12
        else:
            assert np.sign(e) == np.sign(w) and e != 0.0
            np.testing.assert_allclose(zeta, np.sign(e), rtol=1e-9)
        # z = k1 |e|^(1/2) sign e + v1 (eq. (11)) with the updated integrator; s_hat = s - e.
        np.testing.assert_allclose(z, K1 * math.sqrt(abs(e)) * np.sign(e) + v1n, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s_hat, s_prior + w - e, rtol=1e-13, atol=1e-13)


def test_predict_formulas() -> None:
    rng = np.random.default_rng(6)
    fi, fe = correction_function("implicit"), correction_function("explicit")
    for _ in range(50):
        s, sp, v1, ut = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-100, 100), rng.uniform(-50, 50)
        e, z, v1n, s_hat, s_next, v1_next = (float(a) for a in fe(s, sp, v1, ut))
        # Forward Euler of eqs. (9)-(11) at this sample: e = s - s_prior, z = k1 sqrt|e| sign e + v1,
        # s_prior+ = s_prior + Ts (u_tilde + z), v1+ = v1 + Ts k2 sign e.
        np.testing.assert_allclose(e, s - sp, rtol=1e-15)
        np.testing.assert_allclose(z, K1 * math.sqrt(abs(s - sp)) * np.sign(s - sp) + v1, rtol=1e-13)
        np.testing.assert_allclose(s_next, sp + TS * (ut + z), rtol=1e-13)
        np.testing.assert_allclose(v1_next, v1 + TS * K2 * np.sign(s - sp), rtol=1e-13)
        e, z, v1n, s_hat, s_next, v1_next = (float(a) for a in fi(s, sp, v1, ut))
        # Implicit: the prior uses the updated integrator, s_prior+ = s_hat + Ts (u_tilde + v1+).
        np.testing.assert_allclose(s_next, s_hat + TS * (ut + v1n), rtol=1e-13, atol=1e-15)
        assert v1_next == v1n
    with pytest.raises(ValueError, match="observer"):
        observer.correct(ca.SX(0), ca.SX(0), ca.SX(0), K1, K2, TS, "kalman")


# --- the error system with a constant disturbance --------------------------------------------------------


def simulate(scheme: str, k1: float, k2: float, lam: float, T: float = 3.0) -> np.ndarray:
    """Observer alone on s' = u_tilde + Lambda (u_tilde = 0), s sampled exactly every Ts; returns z_k."""
    f = correction_function(scheme, k1, k2)
    n = int(round(T / TS))
    s, s_prior, v1 = 0.0, 0.0, 0.0  # s_hat(0) = s(0), v1(0) = 0 (spec section 7)
    z = np.empty(n)
    for k in range(n):
        _, zk, _, _, s_prior, v1 = (float(a) for a in f(s, s_prior, v1, 0.0))
        z[k] = zk
        s += TS * lam  # exact: Lambda constant
    return z


@pytest.fixture(scope="module")
def runs() -> dict[str, np.ndarray]:
    lam = 300.0
    levant = observer.design_gains(1100.0)
    return {
        "implicit": simulate("implicit", K1, K2, lam),
        "implicit_levant": simulate("implicit", *levant, lam),
        "explicit": simulate("explicit", K1, K2, lam),
        "explicit_levant": simulate("explicit", *levant, lam),
    }


def test_implicit_converges_without_chattering(runs: dict[str, np.ndarray]) -> None:
    lam = 300.0
    tail = runs["implicit"][-500:]  # last 0.5 s
    # Implicit Euler reaches the exact equilibrium z = Lambda (spec section 6: z = G B Lambda once e = 0);
    # what remains is rounding: 1e-9 relative is many orders above it and far below any rattling.
    assert np.max(np.abs(tail - lam)) < 1e-9 * lam
    assert np.max(np.abs(runs["implicit_levant"][-500:] - lam)) < 1e-9 * lam
    assert np.ptp(tail) < 1e-9 * lam


def test_explicit_paper_gains_rattle(runs: dict[str, np.ndarray]) -> None:
    lam = 300.0
    tail = runs["explicit"][-500:]
    # Spec section 9: forward Euler with k1 = 700 at 1 ms chatters, the correction Ts k1 sqrt|e| overshooting
    # whenever |e| < (Ts k1)^2 ~ 0.5. Measured: z rattles by about +/-227 m/s^3 around Lambda.
    assert np.max(np.abs(tail - lam)) > 50.0
    assert np.ptp(tail) > 100.0
    # Qualitative difference with a wide margin: > 1e10 times the implicit scheme's residual error.
    assert np.max(np.abs(tail - lam)) > 1e10 * max(np.max(np.abs(runs["implicit"][-500:] - lam)), 1e-12)
    # Spec section 9: Levant-sized gains chatter far less with forward Euler (measured ~1.9 m/s^3, 100x smaller).
    lev = runs["explicit_levant"][-500:]
    assert np.max(np.abs(lev - lam)) < 10.0
    assert np.max(np.abs(tail - lam)) > 20 * np.max(np.abs(lev - lam))
