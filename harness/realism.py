"""The realism suite: named scenarios of a real cylinder, run on the fast compiled closed loop.

``python -m harness.realism [--out DIR]`` runs every :data:`SUITE` scenario for the proposed controller and
the reference [18] and writes ``realism.md`` (each scenario's max abs(sigma) after t_F + 0.1 s for both);
``harness.tune`` optimises the design over the same suite.

Every scenario: bench sensors (``harness.simulate.Sensors.bench``: 1 um position steps and noise, pressure
noise; no velocity or acceleration sensor), F_ext = 500 sin(0.5 t) N, :data:`DURATION` s, the paper's
sine (0.04 sin t m) or constant (0.04 m) reference. A scenario states its truth plant (the spread of
``design.plant.truth_rhs``: friction, supply, valve gain, temperature, mass; a LuGre truth by its sigma0,
sigma1), its sensors (noise scale, pressure offset, delay) and what commissioning gives the controller
(``design.tunable`` values: the identified friction, the supply as set, the offsets as calibrated). A
scenario's ``bound`` is the accuracy a real bench asks of it; ``harness.tune`` scores a design by its
worst ratio to the bounds.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from design.params import Params
from harness import fastsim as fs
from harness.campaign.draws import ID_ERROR  # the identification error a commissioned controller carries

DURATION = 8.0  # s per run: t_F <= 3 s, and at least 5 s of tracking after it (several velocity reversals)
DELAY_MAX = 1  # samples: the longest delay of a scenario (one library per valve serves them all)
KINDS = ("proposed", "ism")
VALVES = ("poly", "iso")
# Friction of a real cylinder's seals (a few % of S p_s = 3.2 kN): Coulomb 50 N with a Stribeck peak of 70 N.
SEALS = {"F_c": 50.0, "F_s": 70.0, "v_s": 0.01, "v_w": 2e-3}


@dataclass(frozen=True)
class Scenario:
    """One named situation of a real bench (SI units).

    Attributes
    ----------
    name : str
        Short name (the report's row).
    doc : str
        What it represents.
    bound : float
        The accuracy asked of it: max abs(sigma) after t_F + 0.1 s [m].
    reference : str
        ``"sine"`` (0.04 sin t m) or ``"constant"`` (0.04 m).
    t_F : float
        Predefined convergence time [s].
    valve : str
        Truth valve, ``"poly"`` (the model's fit) or ``"iso"`` (ISO 6358).
    truth : dict of str to float
        Truth-plant spread (``harness.fastsim.SPREAD_NAMES``), the rest Table I.
    noise_scale : float
        Factor on the bench sensors' noise.
    p_offset : float
        Pressure calibration offset [Pa]: p_N reads -p_offset, p_P +p_offset.
    delay : int
        Measurement delay [samples].
    controller : dict of str to float
        The controller's run-time parameters as commissioning sets them (``design.tunable`` names).
    """

    name: str
    doc: str
    bound: float
    reference: str = "sine"
    t_F: float = 2.0
    valve: str = "poly"
    truth: dict[str, float] = field(default_factory=dict)
    noise_scale: float = 1.0
    p_offset: float = 0.0
    delay: int = 0
    controller: dict[str, float] = field(default_factory=dict)


def _identified(friction: dict[str, float], error: float) -> dict[str, float]:
    """The friction block identification gives: each parameter off by ``error`` (relative), F_s >= F_c kept."""
    out = {n: v * (1.0 + error) for n, v in friction.items()}
    out["F_s"] = max(out["F_s"], out["F_c"])
    return out


SUITE: tuple[Scenario, ...] = (
    Scenario("matched, sine", "the model's valve and Table I (the paper's experiment)", 10e-6),
    Scenario("matched, constant, t_F 1", "start-up: a 40 mm step reached in 1 s", 10e-6, "constant", 1.0),
    Scenario("ISO valve, sine", "a truth valve other than the fit (ISO 6358)", 20e-6, valve="iso"),
    Scenario("seals known, sine, t_F 1", "Coulomb 50 N, Stribeck 70 N, identified within +5 %", 100e-6,
             t_F=1.0, truth=SEALS, controller=_identified(SEALS, ID_ERROR)),
    Scenario("seals known, constant", "the same seals holding a position (stick at rest)", 100e-6, "constant",
             truth=SEALS, controller=_identified(SEALS, -ID_ERROR)),
    Scenario("seals LuGre, sine", "dynamic friction (LuGre, sigma0 1e5 N/m) with the same steady map", 300e-6,
             truth={**SEALS, "sigma0": 1e5, "sigma1": 2.0 * 0.5 * math.sqrt(1e5 * 2.72)},
             controller=_identified(SEALS, ID_ERROR)),
    Scenario("seals 80 N, ISO, constant, t_F 3", "the campaign's highest Coulomb level, ISO valve", 200e-6,
             "constant", 3.0, "iso", truth={"F_c": 80.0, "F_s": 80.0, "v_s": 0.01, "v_w": 3e-3},
             controller=_identified({"F_c": 80.0, "F_s": 80.0, "v_s": 0.01, "v_w": 3e-3}, ID_ERROR)),
    Scenario("supply 5 bar, ISO", "a shop's low supply, set in the controller", 20e-6, valve="iso",
             truth={"p_s": 5e5}, controller={"p_s": 5e5}),
    Scenario("valve gain +8.6 %, constant, t_F 1", "T = 303 K and psi x 1.05: the truth valve passes more", 20e-6,
             "constant", 1.0, "iso", truth={"T": 303.0, "psi_scale": 1.05}),
    Scenario("mass +30 %, sine", "a heavier load than Table I's", 20e-6, truth={"M": 1.3 * 2.72}),
    Scenario("offsets 0.1 bar, calibrated", "pressure sensors off by -+0.1 bar, identified offsets", 20e-6,
             p_offset=1e4, controller={"p_N_offset": -1e4, "p_P_offset": 1e4}),
    Scenario("noise x2, delay 1, constant, t_F 1", "twice the sensor noise and one sample of delay", 100e-6,
             "constant", 1.0, "iso", noise_scale=2.0, delay=1),
)


def scenario_named(name: str) -> Scenario:
    """The :data:`SUITE` scenario called ``name`` (ValueError naming the allowed ones otherwise)."""
    for s in SUITE:
        if s.name == name:
            return s
    raise ValueError(f"scenario = {name!r}: allowed are {[s.name for s in SUITE]}")


def config(params: Params, kind: str, valve: str, duration: float = DURATION) -> fs.Config:
    """The fast simulator's configuration of the suite for one controller and truth valve."""
    n = int(round(duration / params.controller.Ts))
    n -= n % 10
    return fs.Config(kind=kind, valve=valve, sensors="bench", max_delay=DELAY_MAX, n_samples=n, decimation=10)


def inputs(params: Params, s: Scenario, n_samples: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The fast simulator's runtime inputs (``PARAM_NAMES`` vector, noise array) for scenario ``s``."""
    from harness.simulate import leak_equilibrium

    ref = {"sine": {"ref_amp": 0.04, "ref_offset": 0.0}, "constant": {"ref_amp": 0.0, "ref_offset": 0.04}}
    sp = params.sensors
    static = {k: v for k, v in s.truth.items() if k not in fs.LUGRE_SPREAD_NAMES}
    p = fs.default_inputs(params, t_F=s.t_F, y_quant=sp.y_quant, p_offset=s.p_offset, delay=s.delay,
                          p0=leak_equilibrium(params, s.valve, static), **ref[s.reference], **s.truth)
    return p, fs.harness_noise(n_samples, seed, s.noise_scale * sp.y_noise, s.noise_scale * sp.p_noise)


@dataclass(frozen=True)
class Figure:
    """One scenario's result: max abs(sigma) after t_F + 0.1 s [m] (inf when the run failed), TV(u) [V],
    time saturated [s], and the failure (``''`` when none: beyond the stroke, a simulator failure)."""

    error: float
    tv: float
    saturated: float
    failure: str


def figure(m: dict[str, float], y_max: float) -> Figure:
    """A :class:`Figure` from ``FastRun.metrics()``: a run beyond the stroke or a failed simulation scores inf."""
    if m["sim_failure"] > 0:
        return Figure(math.inf, math.nan, math.nan, f"simulator: {fs.describe_sim_fail(m['sim_fail_bits'])}")
    if not m["y_absmax"] <= y_max:
        return Figure(math.inf, m["total_variation_u"], m["time_saturated"], "beyond the stroke")
    e = m["max_sigma_after_tF_0.1"]
    return Figure(e if math.isfinite(e) else math.inf, m["total_variation_u"], m["time_saturated"], "")


class Suite:
    """The suite's compiled loops for one controller kind (one library per truth valve), run with any ``par``.

    Construct in each process that runs it (the libraries are loaded there); ``params`` is the parameter file
    the libraries are built for (the structure; the values a run uses are its ``par``).
    """

    def __init__(self, params: Params, kind: str, libraries: dict[str, str | Path],
                 scenarios: tuple[Scenario, ...] = SUITE) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind = {kind!r}: allowed are {list(KINDS)}")
        self.params, self.kind, self.scenarios = params, kind, scenarios
        self.libraries = {v: str(p) for v, p in libraries.items()}
        self.sims = {v: fs.FastSim.from_path(p) for v, p in self.libraries.items()}
        self._inputs = [inputs(params, s, self.sims[s.valve].config.n_samples) for s in scenarios]

    @classmethod
    def load(cls, params: Params, kind: str = "proposed", scenarios: tuple[Scenario, ...] = SUITE,
             duration: float = DURATION) -> Suite:
        """Compile (or reuse from the cache) the libraries of ``scenarios`` and load them."""
        libs = {v: fs.compile_library(params, config(params, kind, v, duration))
                for v in sorted({s.valve for s in scenarios})}
        return cls(params, kind, libs, scenarios)

    def run(self, par: np.ndarray | None = None) -> list[Figure]:
        """Every scenario with the controller's ``par`` (None: the parameter file's), each retuned as
        commissioning sets it on top of ``par``."""
        from design import tunable

        entries, orders = tunable.table(self.params, self.kind), tunable.orders(self.params, self.kind)
        out = []
        for s, (p, noise) in zip(self.scenarios, self._inputs, strict=True):
            sim = self.sims[s.valve]
            base = sim.par if par is None else par
            run_par = tunable.replaced(entries, base, s.controller, orders) if s.controller else base
            out.append(figure(sim.run(p, noise, run_par).metrics(), self.params.domain.y_max))
        return out


def markdown(params: Params, figures: dict[str, list[Figure]], wall: float) -> str:
    """The report: each scenario's bound and figure for both controllers."""
    lines = ["# Realism suite", "",
             f"Fast compiled closed loop (`harness.fastsim`), bench sensors, F_ext = 500 sin(0.5 t) N, {DURATION:g} s "
             "per run; max abs(sigma) after t_F + 0.1 s [um] (TV(u) [V] in brackets). Each scenario's controller "
             "is retuned as commissioning sets it (identified friction, supply, calibrated offsets); the "
             "reference [18] gets the same values. Generated by `python -m harness.realism`.", "",
             "| scenario | what it represents | bound [um] | proposed | [18] |", "|---|---|---|---|---|"]
    for i, s in enumerate(SUITE):
        cells = []
        for k in KINDS:
            f = figures[k][i]
            ok = "PASS" if f.error <= s.bound else "FAIL"
            cells.append(f"{f.failure} ({ok})" if f.failure else f"{f.error * 1e6:.1f} ({f.tv:.0f} V) {ok}")
        lines.append(f"| {s.name} | {s.doc} | {s.bound * 1e6:g} | {cells[0]} | {cells[1]} |")
    n_pass = sum(f.error <= s.bound for f, s in zip(figures["proposed"], SUITE, strict=True))
    lines += ["", f"Proposed controller: {n_pass} / {len(SUITE)} scenarios within their bound. "
              f"Wall time {wall:.1f} s.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m harness.realism [--params FILE] [--out DIR]``: run the suite for both controllers."""
    from codegen.cli import Parser, output_dir
    from codegen.publish import inputs_digest, report_dir, write_stamped
    from design import params as params_mod

    ap: argparse.ArgumentParser = Parser(prog="python -m harness.realism",
                                         description="The realism suite on the fast simulator, both controllers.")
    ap.add_argument("--params", type=Path, default=params_mod.DEFAULT_PATH, help="parameter file (TOML)")
    ap.add_argument("--out", type=output_dir, default=report_dir("realism"), help="directory for realism.md")
    args = ap.parse_args(argv)
    try:
        params = params_mod.load(args.params)
    except ValueError as exc:
        sys.stderr.write(f"python -m harness.realism: error: {exc}\n")
        return 2
    t0 = time.perf_counter()
    figures = {}
    for k in KINDS:
        print(f"{k}: compiling and running {len(SUITE)} scenarios", flush=True)
        figures[k] = Suite.load(params, k).run()
    text = markdown(params, figures, time.perf_counter() - t0)
    args.out.mkdir(parents=True, exist_ok=True)
    write_stamped(args.out / "realism.md", text, inputs_digest(args.params))
    print(text)
    print(f"wrote {args.out / 'realism.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
