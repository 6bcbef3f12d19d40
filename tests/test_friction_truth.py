"""Seal-friction truth plants: the fast simulator's static and LuGre friction against CVODES, and the LuGre
truth's closed forms (steady sliding on the static map, presliding below F_c, the bristle bound).

The controller's model keeps its own friction ([plant], none by default): these are truths it does not
know, as the campaign draws them.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from design import tunable
from design.params import load
from design.plant import lugre_friction, lugre_truth_rhs
from harness import fastsim as fs
from harness import simulate as sim
from harness.fastsim import accuracy
from tests.test_fastsim import POSITION_BOUND  # the fast simulator's accuracy tolerance, not loosened here

COULOMB_20 = {"F_c": 20.0, "F_s": 20.0}  # N: Coulomb only
STRIBECK_50_70 = {"F_c": 50.0, "F_s": 70.0}  # N: Coulomb 50 N with a 70 N breakaway peak ([plant] v_s, v_w)
# The campaign's steepest corner: 130 N over v_w = 1 mm/s, v_s = 2 mm/s (friction slope 1.5e5 N/(m/s)).
STEEPEST = {"F_c": 80.0, "F_s": 130.0, "v_s": 2e-3, "v_w": 1e-3}
LUGRE = sim.LuGre(sigma0=1e5, sigma1=300.0)


@pytest.fixture(scope="module")
def params():
    return load()


@pytest.mark.parametrize(("valve", "refname", "spread"), [
    ("poly", "sine", COULOMB_20),
    ("poly", "sine", STRIBECK_50_70),
    ("poly", "constant", STRIBECK_50_70),
    ("iso", "sine", STEEPEST),
])
def test_fast_simulator_with_friction_matches_reference(params, valve: str, refname: str, spread: dict) -> None:
    """The paper experiment (4 s, ideal sensors) on a friction truth: the fast simulator's sub-steps follow
    the friction slope and it agrees with CVODES within the tolerance of tests/test_fastsim.py, with its
    margin. Measured: 5.4e-10 m (Coulomb 20 N), 5.6e-9 m (sine) and 2.0e-8 m (constant) on 50/70 N, 2.8e-9 m
    on the steepest corner."""
    ref = sim.SINE if refname == "sine" else sim.CONSTANT
    run, fast = accuracy.reference_pair(params, "proposed", valve, ref, accuracy.DURATION, spread=spread)
    m = fast.metrics()
    assert m["sim_failure"] == 0.0, fs.describe_sim_fail(m["sim_fail_bits"])
    dy = np.max(np.abs(fast.y - run.x[:, 3]))
    assert dy < POSITION_BOUND / accuracy.MARGIN, f"{valve}/{refname}/{spread}: max |y_fast - y_ref| = {dy:.3g} m"
    np.testing.assert_allclose(fast.r("v"), run.x[:, 2], rtol=0, atol=1e-5)  # m/s: also through the sticking


@pytest.mark.parametrize(("valve", "refname", "spread", "lugre"), [
    ("poly", "sine", STRIBECK_50_70, sim.LuGre(1e5, 300.0)),
    ("iso", "constant", {"F_c": 30.0, "F_s": 40.0}, sim.LuGre(3e5, 1000.0)),
])
def test_fast_simulator_with_lugre_matches_reference(params, valve: str, refname: str, spread: dict,
                                                     lugre: sim.LuGre) -> None:
    """The LuGre truth in both simulators (sigma0, sigma1 as runtime inputs of the fast one): position and
    bristle deflection agree within the fast simulator's tolerance. Measured: 7.1e-9 m and 2.7e-9 m (sine),
    3.1e-8 m and 1.2e-8 m (constant). (At sigma0 = 1e6 N/m with a steep Stribeck drop the closed loop is
    so sensitive that CVODES itself moves by 1.8e-4 m between RTOL 1e-10 and 1e-12; no reference there.)"""
    ref = sim.SINE if refname == "sine" else sim.CONSTANT
    run, fast = accuracy.reference_pair(params, "proposed", valve, ref, accuracy.DURATION, spread=spread,
                                        friction=lugre)
    m = fast.metrics()
    assert m["sim_failure"] == 0.0, fs.describe_sim_fail(m["sim_fail_bits"])
    dy = np.max(np.abs(fast.y - run.x[:, 3]))
    dz = np.max(np.abs(fast.r(fs.Z_NAME) - run.z))
    assert dy < POSITION_BOUND / accuracy.MARGIN, f"{valve}/{refname}/{lugre}: max |dy| = {dy:.3g} m"
    assert dz < POSITION_BOUND / accuracy.MARGIN, f"{valve}/{refname}/{lugre}: max |dz| = {dz:.3g} m"
    assert np.max(np.abs(run.z)) > 0.5 * spread["F_c"] / lugre.sigma0  # the bristles did work


def test_lugre_inputs_are_checked(params) -> None:
    with pytest.raises(ValueError, match="LuGre"):
        fs.default_inputs(params, p0=5e5, sigma0=1e5, sigma1=300.0)  # [plant] F_c = 0: g(v) would vanish
    p = fs.default_inputs(params, p0=5e5, sigma0=1e5, sigma1=300.0, **STRIBECK_50_70)
    assert p[fs.PARAM_NAMES.index("sigma0")] == 1e5


def test_friction_moves_the_closed_loop(params) -> None:
    """The friction spread reaches the truth: 50/70 N changes the trajectory of the frictionless run."""
    cfg = fs.Config(n_samples=2000, decimation=10)
    fsim = fs.FastSim.load(params, cfg)
    r0, r1 = fsim.run(fs.default_inputs(params)), fsim.run(fs.default_inputs(params, **STRIBECK_50_70))
    assert np.max(np.abs(r0.y - r1.y)) > 1e-5


# --- LuGre: closed forms ------------------------------------------------------------------------------

def _g(v: float, F_c: float, F_s: float, v_s: float) -> float:
    """g(v) of Canudas de Wit et al. (1995), written here independently of design.plant."""
    return F_c + (F_s - F_c) * np.exp(-(v / v_s) ** 2)


@pytest.mark.parametrize("v", [-0.1, -0.02, -0.004, 0.003, 0.01, 0.05, 0.3])
def test_lugre_steady_sliding_is_the_static_map(v: float) -> None:
    """At constant v the bristles settle to z = g(v) sign(v) / sigma0, and the force to g(v) sign(v) + b_v v."""
    b_v, F_c, F_s, v_s, s0, s1 = 50.0, 50.0, 70.0, 0.01, 1e5, 300.0
    z = ca.SX.sym("z")
    F, dz = lugre_friction(ca.SX(v), z, b_v, F_c, F_s, v_s, s0, s1)
    g = _g(v, F_c, F_s, v_s)
    rate = s0 * abs(v) / g  # 1/s: z relaxes exponentially at this rate when v is constant
    integ = ca.integrator("z", "cvodes", {"x": z, "ode": dz}, 0.0, 40.0 / rate, {"reltol": 1e-12, "abstol": 1e-16})
    z_end = float(integ(x0=0.0)["xf"])
    assert z_end == pytest.approx(np.sign(v) * g / s0, rel=1e-9)
    F_end = float(ca.Function("F", [z], [F])(z_end))
    assert F_end == pytest.approx(np.sign(v) * g + b_v * v, rel=1e-8)


def test_lugre_presliding_below_coulomb(params) -> None:
    """A constant force F < F_c on the resting carriage (bristles at rest, no pneumatics) deflects it
    by about F / sigma0 and it sticks there. With the motion monotone (overdamped: sigma1 above the
    critical 2 sqrt(sigma0 M)) dz/dy = 1 - sigma0 z / g and g in [F_c, F_s], so the final displacement
    lies between -(G / sigma0) ln(1 - F / G) for G = F_s and for G = F_c (closed form)."""
    M, b_v, F_c, F_s, v_s, s0 = params.plant.M, 50.0, 50.0, 70.0, 0.01, 1e5
    s1 = 1.5 * 2.0 * np.sqrt(s0 * M)
    Fa = 20.0  # N
    x = ca.SX.sym("x", 3)  # v, y, z
    F, dz = lugre_friction(x[0], x[2], b_v, F_c, F_s, v_s, s0, s1)
    ode = ca.vertcat((Fa - F) / M, x[0], dz)
    t = np.linspace(0.0, 0.5, 5001)
    integ = ca.integrator("m", "cvodes", {"x": x, "ode": ode}, 0.0, t[1:], {"reltol": 1e-11, "abstol": 1e-15})
    sol = np.asarray(integ(x0=[0.0, 0.0, 0.0])["xf"])
    v, y = sol[0], sol[1]
    assert v.min() >= -1e-12  # the closed form's premise: the motion is monotone
    assert abs(v[-1]) < 1e-9  # stuck: no sliding under a force below F_c

    def y_final(G: float) -> float:
        return -(G / s0) * np.log(1.0 - Fa / G)

    assert y_final(F_s) * (1 - 1e-6) <= y[-1] <= y_final(F_c) * (1 + 1e-6)
    assert y[-1] == pytest.approx(Fa / s0, rel=0.3)  # ~ F / sigma0 = 0.2 mm
    assert y.max() <= y_final(F_c) * (1 + 1e-6)  # bounded: it creeps no further


def test_lugre_rhs_is_truth_rhs_plus_the_bristle_force(params) -> None:
    """lugre_truth_rhs keeps the pneumatics, valve and stops of truth_rhs; only dv/dt changes, by
    -(sigma0 z + sigma1 dz/dt) / M minus the static map's Coulomb and Stribeck part."""
    from design.plant import truth_rhs

    x5 = ca.SX.sym("x", 5)
    spread = {"M": 3.0, **STRIBECK_50_70}
    f5 = ca.Function("f5", [x5], [lugre_truth_rhs(params, x5, 2.0, 100.0, "iso", spread, sigma0=1e5, sigma1=300.0)])
    f4 = ca.Function("f4", [x5], [truth_rhs(params, x5[0:4], 2.0, 100.0, "iso", {**spread, "F_c": 0.0, "F_s": 0.0})])
    pt = [3.5e5, 4.5e5, 0.02, 0.01, 3e-4]
    a5, a4 = np.asarray(f5(pt)).ravel(), np.asarray(f4(pt)).ravel()
    np.testing.assert_array_equal(a5[[0, 1, 3]], a4[[0, 1, 3]])
    v, z = pt[2], pt[4]
    dz = v - 1e5 * abs(v) * z / _g(v, 50.0, 70.0, params.plant.v_s)
    assert a5[4] == pytest.approx(dz, rel=1e-12)
    assert a5[2] == pytest.approx(a4[2] - (1e5 * z + 300.0 * dz) / 3.0, rel=1e-12)
    with pytest.raises(ValueError, match="F_c"):
        lugre_truth_rhs(params, x5, 0.0, 0.0, "poly", {"F_c": 0.0, "F_s": 10.0}, sigma0=1e5, sigma1=300.0)
    with pytest.raises(ValueError, match="sigma0"):
        sim.LuGre(sigma0=0.0)


def test_lugre_closed_loop_records_the_bristles(params) -> None:
    """harness.simulate with a LuGre truth: Run.x keeps the 4 physical states, Run.z the bristle
    deflection, which stays within F_s / sigma0 (Canudas de Wit et al. 1995, property 1: |z(0)| <= F_s /
    sigma0 implies it for all t)."""
    spread = dict(STRIBECK_50_70)
    run = sim.simulate(params, sim.SymbolicController("proposed", params=params), t_F=2.0, duration=2.5,
                       sensors=sim.Sensors.bench(params, seed=1), spread=spread, friction=LUGRE)
    assert run.x.shape == (2500, 4) and run.z is not None and run.z.shape == (2500,)
    assert run.z[0] == 0.0
    assert np.max(np.abs(run.z)) <= spread["F_s"] / LUGRE.sigma0 * (1 + 1e-9)
    assert np.max(np.abs(run.z)) > 0.5 * spread["F_c"] / LUGRE.sigma0  # it does slide (z near g / sigma0)
    static = sim.simulate(params, sim.SymbolicController("proposed", params=params), t_F=2.0, duration=0.1)
    assert static.z is None


@pytest.mark.parametrize(("valve", "truth", "retune"), [
    ("poly", STRIBECK_50_70, {"F_c": 50.0, "F_s": 70.0}),
    ("iso", {"p_s": 6e5}, {"p_s": 6e5}),
])
def test_retuned_controller_in_the_fast_simulator_matches_reference(params, valve: str, truth: dict,
                                                                    retune: dict) -> None:
    """The controller's friction and supply are run-time inputs of the fast simulator (its ``par``): retuned,
    it runs the arithmetic of ``SymbolicController(tunables=...)`` under CVODES within the tolerance of
    tests/test_fastsim.py (ideal sensors, 4 s). Measured: 3.7e-7 m (50/70 N), 4.2e-10 m (6 bar). Both
    retuned together on the ISO valve at 6 bar differ by 1.06e-6 m, for every sub-step count: the retuned
    loop sticks and slips, and there the two integrators' own errors grow apart (see the package docstring)."""
    run, fast = accuracy.reference_pair(params, "proposed", valve, sim.SINE, accuracy.DURATION, spread=truth,
                                        tunables=retune)
    assert fast.metrics()["sim_failure"] == 0.0
    dy = np.max(np.abs(fast.y - run.x[:, 3]))
    assert dy < POSITION_BOUND / accuracy.MARGIN, f"retuned: max |y_fast - y_ref| = {dy:.3g} m"


def test_retune_is_the_parameter_file_with_those_values(params) -> None:
    """A retuned ``par`` equals ``design.tunable.vector`` of a parameter file holding those values (an
    independent path: the file's dataclasses), and the run is bit for bit the same; knowing a 50/70 N
    truth's friction cuts the error by more than 10 x (both measured here)."""
    truth = {**STRIBECK_50_70, "p_s": 6e5}
    cfg = fast_config(params)
    fast = fs.FastSim.load(params, cfg)
    par = fast.retuned(params, truth)
    other = dataclasses.replace(params, plant=dataclasses.replace(params.plant, F_c=50.0, F_s=70.0),
                                valve=dataclasses.replace(params.valve, p_s=6e5))
    np.testing.assert_array_equal(par, tunable.vector(other, "proposed"))
    p = fs.default_inputs(params, p0=sim.leak_equilibrium(params, "iso", truth), **truth)
    aware, again, unaware = fast.run(p, None, par), fast.run(p, None, tunable.vector(other, "proposed")), fast.run(p)
    np.testing.assert_array_equal(aware.rec, again.rec)
    e_aware, e_unaware = (r.metrics()["max_sigma_after_tF_0.1"] for r in (aware, unaware))
    assert e_aware < e_unaware / 10.0, f"aware {e_aware:.3g} m, unaware {e_unaware:.3g} m"
    with pytest.raises(ValueError, match=r"tunables\['p_s'\] = 400000.0 Pa: allowed range is \[500000"):
        fast.retuned(params, {"p_s": 4e5})


def fast_config(params) -> fs.Config:
    n = int(round(accuracy.DURATION / params.controller.Ts))
    return fs.Config(kind="proposed", valve="iso", sensors="ideal", n_samples=n, decimation=10)
