"""ISO 6358 bench valve and its 5th-order fit (design/valve.py, valve-model.md); writing it (harness/valve_fit.py)."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from design import params as params_mod
from design import valve
from design.params import Params
from harness import valve_fit

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


# --- independent reference: the ISO 6358 formulas of valve-model.md, written out by hand ---


def iso_q(p: Params, p_up: float, p_dn: float) -> float:
    """Signed flow per unit conductance, valve-model.md 'ISO 6358 orifices' (hand-written)."""
    v = p.valve
    sign = 1.0
    if p_dn > p_up:
        p_up, p_dn, sign = p_dn, p_up, -1.0
    x = p_dn / p_up
    g = 1.0 if x <= v.b else math.sqrt(1.0 - ((x - v.b) / (1.0 - v.b)) ** 2)
    return sign * v.rho0 * p_up * math.sqrt(v.T0 / p.plant.T) * g


def iso_chamber(p: Params, pc: float, w: float) -> float:
    """Chamber inflow q(p, w), valve-model.md (hand-written)."""
    v = p.valve
    q_in, q_out = iso_q(p, v.p_s, pc), iso_q(p, pc, v.p_a)
    opening = abs(w) / 10.0 * v.C_max * (q_in if w > 0 else -q_out)
    return v.C_leak * (q_in - q_out) + opening


def orifice_fn(p: Params) -> ca.Function:
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    return ca.Function("orifice", [a, b], [valve.orifice(p.valve, p.plant.T, a, b)])


# --- orifice --------------------------------------------------------------------------


def test_orifice_choked(p: Params) -> None:
    f = orifice_fn(p)
    # valve-model.md: choked for p_dn/p_up <= b, q = C rho0 p_up sqrt(T0/T).
    for p_up, p_dn in [(7e5, 1e5), (7e5, 2.1e5), (4e5, 1e5), (7e5, 0.0)]:
        expected = 1.185 * p_up * math.sqrt(293.15 / 293.0)
        np.testing.assert_allclose(float(f(p_up, p_dn)), expected, rtol=1e-14)
    # With the full-opening conductance: about 0.021 kg/s choked at 7 bar (valve-model.md table).
    np.testing.assert_allclose(2.5e-8 * float(f(7e5, 1e5)), 0.021, rtol=0.02)


@pytest.mark.parametrize("p_up,p_dn", [(7e5, 5e5), (7e5, 6.9e5), (3e5, 1e5), (5.3e5, 1.6e5), (2e5, 1.999e5)])
def test_orifice_subsonic(p_up: float, p_dn: float) -> None:
    p = params_mod.load()
    f = orifice_fn(p)
    x = p_dn / p_up
    assert x > 0.3
    # valve-model.md: g(x) = sqrt(1 - ((x - b)/(1 - b))^2) for b < x <= 1, hand-evaluated with b = 0.3.
    expected = 1.185 * p_up * math.sqrt(293.15 / 293.0) * math.sqrt(1.0 - ((x - 0.3) / 0.7) ** 2)
    np.testing.assert_allclose(float(f(p_up, p_dn)), expected, rtol=1e-13)


def test_orifice_reverse_and_zero(p: Params) -> None:
    f = orifice_fn(p)
    # valve-model.md: reverse the roles, and the sign, when p_dn > p_up.
    for a, b in [(5e5, 7e5), (1e5, 7e5), (1.5e5, 2e5)]:
        np.testing.assert_allclose(float(f(a, b)), -float(f(b, a)), rtol=1e-15)
        np.testing.assert_allclose(float(f(a, b)), iso_q(p, a, b), rtol=1e-13)
        assert float(f(a, b)) < 0
    # Equal pressures: no flow (g(1) = 0).
    assert float(f(4e5, 4e5)) == 0.0


def test_bench_flow_against_hand_formula(p: Params) -> None:
    rng = np.random.default_rng(1)
    pc = rng.uniform(0.5e5, 7.5e5, 300)
    w = rng.uniform(-10, 10, 300)
    got = valve.bench_flow_numeric(p, pc, w)
    want = np.array([iso_chamber(p, a, b) for a, b in zip(pc, w, strict=True)])
    # valve-model.md chamber-inflow formula, hand-written above.
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-20)
    # The spool saturates: |w| > 10 V gives the full-opening flow.
    np.testing.assert_allclose(valve.bench_flow_numeric(p, pc[:5], 25.0), valve.bench_flow_numeric(p, pc[:5], 10.0),
                               rtol=0, atol=0)


# --- consequences stated in valve-model.md ---------------------------------------------


def test_leak_equilibrium_near_5_3_bar(p: Params) -> None:
    # valve-model.md: phi(p) = 0 near 5.3 bar (leak in from p_s = leak out to p_a).
    p_hand = brentq(lambda x: iso_chamber(p, x, 0.0), 2e5, 6.9e5, xtol=1e-6)
    p_code = brentq(lambda x: float(valve.bench_flow_numeric(p, np.array([x]), 0.0)[0]), 2e5, 6.9e5, xtol=1e-6)
    np.testing.assert_allclose(p_hand, 5.3e5, atol=0.1e5)
    np.testing.assert_allclose(p_code, p_hand, rtol=1e-9)
    # The fitted polynomial has its root in the same place, within the fit's error (valve-model.md: the fit's mismatch).
    p_fit = brentq(lambda x: float(valve.polyval(p.fit.phi, np.array([x]))[0]), 2e5, 6.9e5, xtol=1e-6)
    np.testing.assert_allclose(p_fit, p_hand, atol=0.1e5)
    # Sign: phi > 0 at low pressure, < 0 at high pressure.
    ch = valve.characteristic(p, np.array([1.0e5, 3e5, 6.0e5, 7.0e5]))
    assert ch["phi"][0] > 0 and ch["phi"][1] > 0 and ch["phi"][2] < 0 and ch["phi"][3] < 0


def test_psi_vanishes_at_the_ports(p: Params) -> None:
    # valve-model.md: psi(p,+) -> 0 as p -> p_s and psi(p,-) -> 0 as p -> p_a.
    eps = np.array([1e3, 1e2, 1e1, 1.0, 0.0])
    pos = valve.characteristic(p, 7e5 - eps)["psi_pos"]
    neg = valve.characteristic(p, 1e5 + eps)["psi_neg"]
    for series in (pos, neg):
        assert np.all(np.diff(series) < 0)  # decreasing toward the port
        assert series[-1] == 0.0
        assert np.all(series[:-1] > 0)
    # Near the port, subsonic flow ~ sqrt(2 dp / (p (1-b)^2)) scaling: psi ~ C rho0 p_s sqrt(2 eps/p_s)/(1-b) / 10.
    c = 2.5e-8 * 1.185 * math.sqrt(293.15 / 293.0) / 10.0
    approx = c * 7e5 * np.sqrt(2 * eps[:-1] / 7e5 * (1 - 0.3)) / (1 - 0.3)
    np.testing.assert_allclose(pos[:-1], approx, rtol=2e-3)
    # Far from the ports, psi is the full choked flow / 10 V (valve-model.md: 0.021 kg/s choked at 7 bar).
    mid = valve.characteristic(p, np.array([2.0e5]))
    np.testing.assert_allclose(mid["psi_pos"], c * 7e5, rtol=1e-12)


# --- the fit ------------------------------------------------------------------------------


def test_fit_reproducible_and_stored(p: Params) -> None:
    a, b = valve.fit(p).fit, valve.fit(p).fit
    assert a == b  # bit-identical
    # The stored block is what the fit command writes, to the last digit: the exact solve does not depend on
    # the machine's LAPACK, so a fit on another machine leaves generated/ current.
    assert a == p.fit
    text = params_mod.DEFAULT_PATH.read_text()
    assert valve_fit.fit_block(a) in text


def test_fit_command_changes_nothing(tmp_path: Path) -> None:
    copy = tmp_path / "actuator.toml"
    copy.write_bytes(params_mod.DEFAULT_PATH.read_bytes())
    proc = subprocess.run([sys.executable, "-m", "harness.design_cli", "--params", str(copy), "fit", "--plot",
                           str(tmp_path / "fit.png")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert copy.read_bytes() == params_mod.DEFAULT_PATH.read_bytes(), "run `make fit`: the committed [fit] is stale"


def test_exact_least_squares_against_lapack(p: Params) -> None:
    # Independent: numpy's LAPACK least squares on the same data agrees to rounding of an ill-conditioned
    # Vandermonde system (cond about 1e7 in bar on [1, 7]).
    r = valve.fit(p)
    V = np.vander(r.p / valve.BAR, 6, increasing=True)
    for name in ("phi", "psi_pos", "psi_neg"):
        c_lapack, *_ = np.linalg.lstsq(V, r.truth[name], rcond=None)
        np.testing.assert_allclose(getattr(r.fit, name), c_lapack, rtol=1e-9, atol=0)


def test_fit_matches_independent_least_squares(p: Params) -> None:
    # Independent least squares with numpy.polynomial on the hand-written characteristic.
    pb = np.linspace(1.0, 7.0, 601)
    phi = np.array([iso_chamber(p, x * 1e5, 0.0) for x in pb])
    c = np.polynomial.polynomial.polyfit(pb, phi, 5)
    np.testing.assert_allclose(p.fit.phi, c, rtol=1e-6, atol=0)


def iso_psi(p: Params, name: str, pb: np.ndarray) -> np.ndarray:
    """psi(p, +) or psi(p, -) [kg/(s V)] at pb [bar], valve-model.md 'The controller's model' (hand-written).

    psi(p, +) = (q(p, 10) - q(p, 0)) / 10 and psi(p, -) = (q(p, 0) - q(p, -10)) / 10, with q the
    hand-written ISO 6358 chamber inflow :func:`iso_chamber` (not design.valve).
    """
    if name == "psi_pos":
        return np.array([(iso_chamber(p, x * 1e5, 10.0) - iso_chamber(p, x * 1e5, 0.0)) / 10.0 for x in pb])
    return np.array([(iso_chamber(p, x * 1e5, 0.0) - iso_chamber(p, x * 1e5, -10.0)) / 10.0 for x in pb])


@pytest.mark.parametrize("name", ["psi_pos", "psi_neg"])
def test_psi_fit_matches_independent_least_squares(p: Params, name: str) -> None:
    # valve-model.md: psi(p, +-) fitted by least squares as a degree-5 polynomial in p [bar] over [1, 7] bar.
    # Independent fit: numpy.polynomial.polyfit on the hand-written ISO 6358 characteristic (iso_psi above),
    # 601 evenly spaced pressures over [1, 7] bar.
    pb = np.linspace(1.0, 7.0, 601)
    truth = iso_psi(p, name, pb)
    c = np.polynomial.polynomial.polyfit(pb, truth, 5)
    stored = np.asarray(getattr(p.fit, name))  # design/actuator.toml [fit]
    assert stored.shape == (6,)
    # The same least-squares problem solved by another route: coefficients agree to conditioning (rtol 1e-6,
    # as for phi above); a stale or mis-ordered stored fit differs by O(1).
    np.testing.assert_allclose(stored, c, rtol=1e-6, atol=0, err_msg=name)
    # ... and so do the polynomials, to 1e-9 of the characteristic's scale over [1, 7] bar.
    scale = float(np.max(np.abs(truth)))
    np.testing.assert_allclose(np.polynomial.polynomial.polyval(pb, stored), np.polynomial.polynomial.polyval(pb, c),
                               rtol=0, atol=1e-9 * scale, err_msg=name)
    # The fit is close to the characteristic it came from: valve-model.md, up to about 12 % of its scale.
    assert float(np.max(np.abs(np.polynomial.polynomial.polyval(pb, stored) - truth))) < 0.15 * scale, name


def test_psi_fits_positive_on_whole_pressure_range(p: Params) -> None:
    # valve-model.md: a fitted psi must stay positive where the controller is used, the chamber pressure
    # range [1, 7] bar (model-and-control.md section 2, operating domain). Phi > 0 (section 3) rests on it.
    pb = np.linspace(1.0, 7.0, 6001)
    for name in ("psi_pos", "psi_neg"):
        values = np.polynomial.polynomial.polyval(pb, np.asarray(getattr(p.fit, name)))
        assert np.all(values > 0), (name, float(pb[int(np.argmin(values))]), float(np.min(values)))
    # The stored positivity interval claims the same (design/actuator.toml fit.psi_positive_bar).
    lo, hi = p.fit.psi_positive_bar
    assert lo <= 1.0 and hi >= 7.0


def _recompute_residual(coeffs: tuple[float, ...], truth: np.ndarray, pb: np.ndarray) -> dict[str, float]:
    res = np.polynomial.polynomial.polyval(pb, np.asarray(coeffs)) - truth
    rms = math.sqrt(float(np.mean(res**2)))
    # Definition written in actuator.toml: rel = abs / scale of the characteristic.
    return {"max_abs": float(np.max(np.abs(res))), "rms_abs": rms,
            "max_rel": float(np.max(np.abs(res)) / np.max(np.abs(truth))),
            "rms_rel": rms / math.sqrt(float(np.mean(truth**2)))}


def test_stored_residuals_match_recomputation(p: Params) -> None:
    pb = np.linspace(1.0, 7.0, 601)
    truth = {
        "phi": np.array([iso_chamber(p, x * 1e5, 0.0) for x in pb]),
        "psi_pos": np.array([(iso_chamber(p, x * 1e5, 10.0) - iso_chamber(p, x * 1e5, 0.0)) / 10 for x in pb]),
        "psi_neg": np.array([(iso_chamber(p, x * 1e5, 0.0) - iso_chamber(p, x * 1e5, -10.0)) / 10 for x in pb]),
    }
    for name, q in truth.items():
        want = _recompute_residual(getattr(p.fit, name), q, pb)
        r = getattr(p.fit, f"residual_{name}")
        got = {k: getattr(r, k) for k in want}
        for k in want:
            # Independent recomputation (numpy polyval on the hand-written ISO characteristic, 601 points).
            np.testing.assert_allclose(got[k], want[k], rtol=1e-6, err_msg=f"{name}.{k}")


def test_fit_error_about_12_percent(p: Params) -> None:
    # valve-model.md: an unconstrained least-squares fit misses by up to about 12 % near the ends of the range.
    worst = max(p.fit.residual_phi.max_rel, p.fit.residual_psi_pos.max_rel, p.fit.residual_psi_neg.max_rel)
    assert 0.05 < worst < 0.2
    # ... and the biggest miss is near the ends of the range (valve-model.md: sqrt at p -> p_s).
    pb = np.linspace(1.0, 7.0, 601)
    q = np.array([(iso_chamber(p, x * 1e5, 10.0) - iso_chamber(p, x * 1e5, 0.0)) / 10 for x in pb])
    res = np.abs(np.polynomial.polynomial.polyval(pb, np.asarray(p.fit.psi_pos)) - q)
    assert pb[int(np.argmax(res))] > 6.5


def test_psi_fits_positive_on_stated_interval(p: Params) -> None:
    lo, hi = p.fit.psi_positive_bar
    pb = np.linspace(lo, hi, 6001)
    for name in ("psi_pos", "psi_neg"):
        # valve-model.md: a fitted psi must stay positive where the controller is used.
        assert np.all(np.polynomial.polynomial.polyval(pb, np.asarray(getattr(p.fit, name))) > 0), name


def test_polyval_numeric_and_symbolic() -> None:
    coeffs = (1.0, -2.0, 0.5, 3.0)
    pa = np.array([1e5, 2.5e5, 7e5])
    # Ascending coefficients, argument in bar: numpy.polynomial reference.
    np.testing.assert_allclose(valve.polyval(coeffs, pa), np.polynomial.polynomial.polyval(pa / 1e5, coeffs),
                               rtol=1e-14)
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [valve.polyval(coeffs, x)])
    np.testing.assert_allclose(float(f(3.3e5)), np.polynomial.polynomial.polyval(3.3, coeffs), rtol=1e-14)


# --- writing the fit ------------------------------------------------------------------------


def test_write_fit_keeps_text_outside_markers(tmp_path: Path, p: Params) -> None:
    path = tmp_path / "actuator.toml"
    shutil.copy(params_mod.DEFAULT_PATH, path)
    before = path.read_text()
    # The new interval must still contain the domain [1, 7] bar (params.load checks it).
    new_fit = replace(p.fit, phi=tuple(2.0 * c for c in p.fit.phi), psi_positive_bar=(0.5, 7.5))
    valve_fit.write_fit(path, new_fit)
    after = path.read_text()
    head, tail = before.split(valve_fit.FIT_BEGIN)[0], before.split(valve_fit.FIT_END)[1]
    assert after.startswith(head) and after.endswith(tail)
    assert after != before
    assert after.count(valve_fit.FIT_BEGIN) == 1 and after.count(valve_fit.FIT_END) == 1
    loaded = params_mod.load(path)
    assert loaded.fit == new_fit  # repr round-trips floats exactly
    assert loaded.plant == p.plant and loaded.controller == p.controller
    assert not path.with_suffix(".toml.tmp").exists()
    # Writing the original fit back restores the file byte for byte.
    valve_fit.write_fit(path, p.fit)
    assert path.read_text() == before


def test_write_fit_without_markers(tmp_path: Path, p: Params) -> None:
    path = tmp_path / "plain.toml"
    text = params_mod.DEFAULT_PATH.read_text()
    path.write_text(text.replace(valve_fit.FIT_BEGIN, "# something else"))
    with pytest.raises(ValueError, match="BEGIN FIT"):
        valve_fit.write_fit(path, p.fit)
    assert path.read_text() == text.replace(valve_fit.FIT_BEGIN, "# something else")


def test_fit_block_is_valid_toml(p: Params) -> None:
    data = tomllib.loads(valve_fit.fit_block(p.fit))
    np.testing.assert_allclose(data["fit"]["psi_pos"], p.fit.psi_pos, rtol=0, atol=0)
