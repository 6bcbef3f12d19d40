"""Seal friction and the supply pressure in the symbolic model (design/plant.py, design/derived.py), their
run-time tunables (design/tunable.py, harness/symbolic.py) and the certificate over a supply range.

Independent references: the friction map written out in numpy below (Olsson et al. 1998, static map with
a smooth sign), its derivative by central differences, the ISO 6358 orifice law's homogeneity (the
bench valve itself, design.valve.bench_flow_numeric, at two supplies), and the closed form of Phi of
eq. (3) (tests/closed_forms.py) with the supply port scaled as the model scales it.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from design import certificate, control_law, derived, tunable, valve
from design import params as params_mod
from design.params import Params
from design.plant import FRICTION_NAMES, friction_force, supply_flows
from harness.symbolic import SymbolicController
from tests.closed_forms import fit_poly

FRICTION = {"b_v": 50.0, "F_c": 50.0, "F_s": 70.0, "v_s": 0.01, "v_w": 2e-3}
FD_STEP = 1e-7  # m/s: central difference of the friction map (truncation ~ h^2 F''' << rounding below)


@pytest.fixture(scope="module")
def p() -> Params:
    return params_mod.load()


def _friction_numpy(v: np.ndarray, b_v: float, F_c: float, F_s: float, v_s: float, v_w: float) -> np.ndarray:
    return b_v * v + (F_c + (F_s - F_c) * np.exp(np.log(1.0) - np.log1p((v / v_s) ** 2))) * np.tanh(
        np.arcsinh(v / v_w))


def test_friction_map_closed_form() -> None:
    # tanh(asinh(x)) = x / sqrt(1 + x^2) and 1 / (1 + x^2) = exp(-log1p(x^2)): the same map by other functions.
    v = np.linspace(-0.5, 0.5, 2001)
    got = np.array([friction_force(float(x), **FRICTION) for x in v])
    np.testing.assert_allclose(got, _friction_numpy(v, **FRICTION), rtol=5e-13, atol=1e-12)  # a few ulps per function
    # Odd in v, 0 at rest, the breakaway slope b_v + F_s / v_w at v = 0, and F_c + b_v v far from rest.
    neg = np.array([friction_force(-float(x), **FRICTION) for x in v])
    np.testing.assert_array_equal(neg, -got)
    assert friction_force(0.0, **FRICTION) == 0.0
    slope = (friction_force(FD_STEP, **FRICTION) - friction_force(-FD_STEP, **FRICTION)) / (2 * FD_STEP)
    np.testing.assert_allclose(slope, 50.0 + 70.0 / 2e-3, rtol=1e-6)
    far = friction_force(0.5, **FRICTION)
    np.testing.assert_allclose(far, 50.0 * 0.5 + 50.0 + 20.0 / (1 + 50.0**2), rtol=2e-5)  # v / sqrt(v^2 + w^2) -> 1


def test_friction_enters_psi_through_the_lie_engine(p: Params) -> None:
    # Acceleration decomposition: Psi_a carries -(dF_f/dv) a / M in place of -b_v a / M (the derivative of the
    # force balance along f), with dF_f/dv by central differences of the map (independent of CasADi's AD).
    q = replace(p, plant=replace(p.plant, **FRICTION))
    with_f = derived.actuator_terms(q, "acceleration")
    without = derived.actuator_terms(replace(p, plant=replace(p.plant, F_c=0.0, F_s=0.0)), "acceleration")
    rng = np.random.default_rng(19)
    n = 400
    X = np.vstack([rng.uniform(1e5, 7e5, n), rng.uniform(1e5, 7e5, n), rng.uniform(-0.3, 0.3, n),
                   rng.uniform(-0.07, 0.07, n)])
    a = rng.uniform(-20.0, 20.0, n)
    d = np.asarray(with_f.Psi.map(n)(X, a)).ravel() - np.asarray(without.Psi.map(n)(X, a)).ravel()
    fr = dict(FRICTION, b_v=0.0)  # the viscous part is in both
    slope = np.array([(friction_force(v + FD_STEP, **fr) - friction_force(v - FD_STEP, **fr)) / (2 * FD_STEP)
                      for v in X[2]])
    np.testing.assert_allclose(d, -slope * a / p.plant.M, rtol=1e-5, atol=1e-6 * np.max(np.abs(slope * a)))
    # Phi is the same function with and without friction (g has no velocity row).
    for su in (1.0, -1.0):
        np.testing.assert_array_equal(np.asarray(with_f.Phi.map(n)(X, su)), np.asarray(without.Phi.map(n)(X, su)))


def test_friction_and_supply_are_run_time_tunables(p: Params) -> None:
    names = [t.name for t in tunable.table(p, "proposed")]
    assert names[-len(FRICTION_NAMES) - 3:] == [*FRICTION_NAMES, "p_N_offset", "p_P_offset", "p_s"]
    # A controller retuned at run time equals one built from a file with those values, bit for bit.
    q = replace(p, plant=replace(p.plant, **FRICTION), controller=replace(p.controller, p_P_offset=5e3))
    retuned = SymbolicController("proposed", params=p, tunables={**FRICTION, "p_P_offset": 5e3})
    built = SymbolicController("proposed", params=q)
    meas, ref = np.array([3e5, 4e5, np.nan, 0.01, np.nan]), np.array([0.0, 0.02, 0.0, 0.0])
    assert retuned.init(2.0, meas, ref) == built.init(2.0, meas, ref)
    for k in range(50):
        m = meas + np.array([1e3 * k, -2e3 * k, 0.0, 1e-4 * k, 0.0])
        (u1, d1), (u2, d2) = retuned.step(m, ref), built.step(m, ref)
        assert u1 == u2 and np.array_equal(d1, d2)
        assert np.array_equal(retuned.x, built.x)
    with pytest.raises(ValueError, match=r"tunables\['F_c'\] = -1.0 N: allowed range is \[0, 10000\]"):
        SymbolicController("proposed", params=p, tunables={"F_c": -1.0})
    with pytest.raises(ValueError, match="not a scalar run-time parameter"):
        SymbolicController("proposed", params=p, tunables={"K_fb": 1.0})


def test_supply_scaling_is_the_orifice_law(p: Params) -> None:
    # ISO 6358 flow is homogeneous of degree 1 in the two pressures: psi(p, +; p_s) = lam psi(p / lam, +; p_s0),
    # lam = p_s / p_s0 (the bench valve at two supplies; no fit involved).
    lam = 6e5 / p.valve.p_s
    q6 = replace(p, valve=replace(p.valve, p_s=6e5))
    pp = np.linspace(1.0e5, 5.99e5, 200)
    iso6 = valve.characteristic(q6, pp)["psi_pos"]
    iso7 = valve.characteristic(p, pp / lam)["psi_pos"]
    np.testing.assert_allclose(iso6, lam * iso7, rtol=1e-12, atol=1e-18)
    # The model applies the same law to the fit; at p_s0 it is the fit, bit for bit.
    x = ca.SX.sym("p")
    ps = ca.SX.sym("p_s")
    f = ca.Function("f", [x, ps], list(supply_flows(p, x, ps)))
    phi7, psi7 = (np.asarray(v).ravel() for v in f.map(pp.size)(pp, p.valve.p_s))
    np.testing.assert_array_equal(psi7, fit_poly(p.fit.psi_pos, pp))
    np.testing.assert_array_equal(phi7, fit_poly(p.fit.phi, pp))
    _, psi6 = (np.asarray(v).ravel() for v in f.map(pp.size)(pp, 6e5))
    np.testing.assert_allclose(psi6, lam * fit_poly(p.fit.psi_pos, pp / lam), rtol=1e-12)
    # ... so its error at 6 bar is the fit's error at 7 bar, scaled (valve-model.md: up to 12.7 % of scale).
    scale = np.max(np.abs(valve.characteristic(p, pp)["psi_pos"]))
    assert np.max(np.abs(psi6 - iso6)) <= 0.13 * lam * scale


def test_certificate_covers_a_supply_range(p: Params) -> None:
    q = replace(p, valve=replace(p.valve, p_s_min=5e5))
    c = certificate.certify(q)
    assert c.passed and c.supply is not None and c.supply.proved
    assert c.supply.p_s_range == (5e5, 7e5)
    assert "for every supply p_s in [5, 7] bar" in certificate.format_certificate(c).splitlines()[-1]
    # The claim on the real set, sampled: Phi (eq. (3) closed form, supply port scaled as the model scales it)
    # at 2e5 points with p_s in [5, 7] bar and both chambers in [p_min, p_s] is >= the proof's lower bound.
    rng = np.random.default_rng(5)
    n = 200_000
    ps = rng.uniform(5e5, 7e5, n)
    lam = ps / p.valve.p_s
    pN, pP, y = rng.uniform(1e5, ps), rng.uniform(1e5, ps), rng.uniform(-0.072, 0.072, n)
    pl = p.plant
    V_P, V_N = pl.V0 + pl.S * y, pl.V0 - pl.S * y
    k = pl.S * pl.k * pl.r * pl.T / pl.M
    for su in (1, -1):
        sup, exh = (pP, pN) if su > 0 else (pN, pP)
        V_sup, V_exh = (V_P, V_N) if su > 0 else (V_N, V_P)
        phi = k * (lam * fit_poly(p.fit.psi_pos, sup / lam) / V_sup + fit_poly(p.fit.psi_neg, exh) / V_exh)
        assert float(np.min(phi)) >= c.supply.min_lower >= p.certificate.phi_min
    ctrl = control_law.build(q)
    assert [t.name for t in ctrl.tunables][-1] == "p_s" and ctrl.tunables[-1].lo == 5e5


def test_supply_range_is_checked_by_the_loader(p: Params) -> None:
    doc = {"valve": {"p_s_min": 0.5e5}}
    data = params_mod.tomllib.loads(params_mod.DEFAULT_PATH.read_text())
    data["valve"].update(doc["valve"])
    with pytest.raises(ValueError, match=r"valve.p_s_min = 50000.0 Pa: allowed range is .* = \(100000, 700000\]"):
        params_mod.from_dict(data)
    data["valve"]["p_s_min"] = 5e5
    data["certificate"]["model_band"] = "certified"
    with pytest.raises(ValueError, match="a supply range needs"):
        params_mod.from_dict(data)
