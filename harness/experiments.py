"""The paper's experiments (section IV): runs, figures, the metrics table and the bench-sensor targets.

``python -m harness.experiments --out report [--sensors bench|ideal] [--controller symbolic|c]
[--duration 20] [--profile NAME] [--acceptance]``
writes figures like the paper's Figs. 3 and 4 (tracking for several t_F, control inputs,
chamber pressures; both controllers on the same sensors) and ``metrics.md`` / ``metrics.csv``.
``--acceptance`` instead runs the bench-sensor acceptance targets (bench sensors, ideal sensors, F_ext = 0,
[18] on the same sensors, the ISO valve, one sample of delay, the estimators side by side) and
writes ``acceptance.md``. Runs are spread over two processes.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from codegen.cli import Parser, existing_file, int_at_least, output_dir, positive_float
from codegen.publish import inputs_digest, report_dir, stamp, write_stamped
from design import params as params_mod
from design.params import Params
from harness.simulate import (
    CONSTANT,
    NO_FORCE,
    PAPER_FORCE,
    SINE,
    ControllerLike,
    Force,
    Reference,
    Run,
    Sensors,
    SymbolicController,
    metrics,
    simulate,
)

T_FS = (1.0, 2.0, 3.0)
REFERENCES = {"sine": SINE, "constant": CONSTANT}


@dataclass(frozen=True)
class Case:
    """One closed-loop run of the experiments: controller, reference, t_F, plant and sensors."""

    controller: str  # "proposed" or "ism"
    reference: str  # "sine" or "constant"
    t_F: float
    force: Force = PAPER_FORCE
    valve: str = "poly"
    sensors: str = "bench"  # "ideal" or "bench" (harness.simulate.Sensors)
    delay: int = 0  # samples of measurement delay (bench sensors)
    estimator: str = ""  # "" = the parameter file's, else "eso" / "levant" / "measured"
    seed: int = 1

    @property
    def label(self) -> str:
        est = f"/{self.estimator}" if self.estimator else ""
        return (f"{self.controller}/{self.reference}/tF={self.t_F:g}s/{self.valve}/F={self.force.amp:g}N/"
                f"{self.sensors}{est}" + (f"/delay={self.delay}" if self.delay else ""))

    def params(self, params: Params) -> Params:
        """The parameters of this case: the file's, with the estimator overridden if asked."""
        if not self.estimator:
            return params
        return replace(params, estimator=replace(params.estimator, kind=self.estimator))

    def sensor_model(self, params: Params) -> Sensors:
        if self.sensors == "ideal":
            return Sensors(delay=self.delay)
        return Sensors.bench(params, seed=self.seed, delay=self.delay)


def make_controller(params: Params, kind: str, backend: str) -> ControllerLike:
    """The symbolic CasADi controller, or the compiled C one (harness.sil)."""
    if backend == "symbolic":
        return SymbolicController(kind, params=params)
    if backend == "c":
        from harness.sil import CController  # type: ignore[attr-defined]

        return CController(kind, params=params)  # type: ignore[no-any-return]
    raise ValueError(f"controller backend = {backend!r}: allowed values are ['symbolic', 'c']")


def run_case(params: Params, case: Case, duration: float, backend: str = "symbolic", progress: bool = False) -> Run:
    ref: Reference = REFERENCES[case.reference]
    q = case.params(params)
    return simulate(q, make_controller(q, case.controller, backend), t_F=case.t_F, duration=duration,
                    reference=ref, force=case.force, valve=case.valve, sensors=case.sensor_model(q),
                    label=case.label, progress=progress)


def _run_job(job: tuple[Params, Case, float, str]) -> tuple[Case, Run]:
    params, case, duration, backend = job
    return case, run_case(params, case, duration, backend)


def run_cases(params: Params, cases: list[Case], duration: float, backend: str = "symbolic",
              workers: int = 2) -> dict[Case, Run]:
    """Run every case, ``workers`` at a time, printing progress as each one finishes."""
    runs: dict[Case, Run] = {}
    jobs = [(params, c, duration, backend) for c in cases]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, (case, run) in enumerate(pool.map(_run_job, jobs), 1):
            print(f"[{i}/{len(cases)}] {case.label}", flush=True)
            runs[case] = run
    return {c: runs[c] for c in cases}


def _plots(runs: dict[Case, Run], out: Path, backend: str, sensors: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for refname in REFERENCES:
        fig, axes = plt.subplots(5, 2, figsize=(14, 14), sharex=True)
        for j, ctrl in enumerate(("proposed", "ism")):
            title = "proposed (super-twisting observer)" if ctrl == "proposed" else "reference [18] (integral SMC)"
            for tf in T_FS:
                r = next((r for c, r in runs.items() if c.controller == ctrl and c.reference == refname
                          and c.t_F == tf), None)
                if r is None:
                    continue
                axes[0, j].plot(r.t, r.x[:, 3] * 1e3, label=f"y, t_F = {tf:g} s")
                sigma = r.x[:, 3] - r.ref[:, 0]
                axes[1, j].plot(r.t, sigma * 1e3, label=f"t_F = {tf:g} s")
                # The converged error is microns against a millimetre transient: its own panel, from t_F on.
                axes[2, j].plot(r.t, np.where(r.t >= tf, sigma * 1e6, np.nan), lw=0.8, label=f"t_F = {tf:g} s")
                axes[3, j].plot(r.t, r.u, lw=0.6, label=f"t_F = {tf:g} s")
                if tf == 2.0:
                    axes[4, j].plot(r.t, r.x[:, 1] / 1e5, label="p_P")
                    axes[4, j].plot(r.t, r.x[:, 0] / 1e5, label="p_N")
            if r is not None:
                axes[0, j].plot(r.t, r.ref[:, 0] * 1e3, "k--", lw=1, label="y_ref")
            axes[0, j].set_title(title)
            axes[0, j].set_ylabel("position [mm]")
            axes[1, j].set_ylabel("sigma = y - y_ref [mm]")
            axes[1, j].set_ylim(-5, 5)
            axes[2, j].set_ylabel("sigma from t_F on [um]")
            axes[3, j].set_ylabel("u [V]")
            axes[4, j].set_ylabel("pressure [bar] (t_F = 2 s)")
            axes[4, j].set_xlabel("t [s]")
            for ax in axes[:, j]:
                ax.grid(True)
                ax.legend(fontsize=7, loc="upper right")
        fig.suptitle(f"{refname} reference, F_ext = 500 sin(0.5 t) N, {backend} controller, matched plant, "
                     f"{sensors} sensors")
        fig.tight_layout()
        path = out / f"fig_{refname}_{sensors}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


COLUMNS = ("controller", "sensors", "reference", "t_F_s", "sigma_tF_mm", "xs_tF_norm", "max_sigma_after_tF_mm",
           "max_sigma_after_tF+0.1_mm", "rms_sigma_after_tF_mm", "total_variation_u_V", "energy_u2_V2s",
           "time_saturated_s")


def table_rows(params: Params, runs: dict[Case, Run]) -> list[dict[str, str]]:
    rows = []
    for case, r in runs.items():
        m = metrics(r, params.controller.Ts)
        rows.append({
            "controller": case.controller, "sensors": case.sensors, "reference": case.reference,
            "t_F_s": f"{case.t_F:g}",
            "sigma_tF_mm": f"{m['sigma_tF'] * 1e3:.4f}", "xs_tF_norm": f"{m['xs_tF_norm']:.4g}",
            "max_sigma_after_tF_mm": f"{m['max_sigma_after_tF'] * 1e3:.4f}",
            "max_sigma_after_tF+0.1_mm": f"{m['max_sigma_after_tF_0.1'] * 1e3:.4f}",
            "rms_sigma_after_tF_mm": f"{m['rms_sigma_after_tF'] * 1e3:.4f}",
            "total_variation_u_V": f"{m['total_variation_u']:.4g}", "energy_u2_V2s": f"{m['energy_u2']:.4g}",
            "time_saturated_s": f"{m['time_saturated']:.3f}",
        })
    return rows


def write_tables(rows: list[dict[str, str]], out: Path, note: str, sensors: str,
                 figures: tuple[Path, ...] = (), digest: str | None = None) -> Path:
    """Write metrics_<sensors>.csv and .md (each stamped with ``digest``, default codegen.publish.inputs_digest()),
    the .md embedding ``figures``; return the .md path."""
    with (out / f"metrics_{sensors}.csv").open("w", newline="") as fh:
        fh.write(stamp("", "csv", digest))
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    lines = [f"# Paper experiments: metrics\n\n{note}\n", "| " + " | ".join(COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r[c] for c in COLUMNS) + " |" for r in rows]
    for fig in figures:
        rel = fig.relative_to(out).as_posix() if fig.is_relative_to(out) else fig.as_posix()
        lines += ["", f"![{fig.stem}]({rel})"]
    md = out / f"metrics_{sensors}.md"
    write_stamped(md, "\n".join(lines) + "\n", digest)
    return md


GAIN_VARIANTS = (
    ("paper gains k1 = 700, k2 = 1000; explicit Euler; u_d = -z", 700.0, 1000.0, "explicit", 0.0),
    ("paper gains; implicit observer; u_d = -z", 700.0, 1000.0, "implicit", 0.0),
    ("paper gains; implicit; z extrapolated one sample", 700.0, 1000.0, "implicit", 1.0),
    ("k2 = 1500 > rho; implicit; u_d = -z", 700.0, 1500.0, "implicit", 0.0),
    ("k2 = 1500 > rho; implicit; z extrapolated (accelerometer profile)", 700.0, 1500.0, "implicit", 1.0),
)


def gain_study(paper: Params, tuned: Params, out: Path, duration: float, digest: str | None = None) -> str:
    """What the paper's gains as read do (spec section 9), next to this project's designs.

    The variants run the paper's profile (Q = I, Psi of eq. (3), v and a measured); the
    last row is the tuned bench design (parameter file default) on the same ideal sensors.
    """
    lines = ["# Observer gains and discretisation (sine reference, t_F = 2 s, F_ext = 500 sin(0.5 t) N)\n",
             f"{duration:g} s runs, matched plant, ideal sensors. Rows 1-5: the paper's profile "
             "(`--profile paper`: Q = I, Psi of eq. (3), v and a measured) with the gains and discretisation named; "
             "last row: the tuned default (ESO on y and the pressures, Psi with the estimated acceleration).\n",
             "| variant | max abs(sigma) after t_F + 0.1 s [mm] | total variation of u [V] | sat. time [s] |",
             "|---|---|---|---|"]
    cp = tuned.controller
    variants: list[tuple[str, Params]] = [
        (name, replace(paper, controller=replace(paper.controller, k1=k1, k2=k2, observer=scheme, z_extrapolation=ze)))
        for name, k1, k2, scheme, ze in GAIN_VARIANTS]
    variants.append((f"tuned default: w = {cp.Q_diag[2] ** 0.5:g}, k1 = {cp.k1:g}, k2 = {cp.k2:g}, "
                     f"{tuned.estimator.kind}, {cp.decomposition} decomposition", tuned))
    for name, q in variants:
        print(f"gain study: {name}", flush=True)
        try:
            r = simulate(q, SymbolicController("proposed", params=q), t_F=2.0, duration=duration, reference=SINE,
                         force=PAPER_FORCE, label=name)
            m = metrics(r, q.controller.Ts)
            lines.append(f"| {name} | {m['max_sigma_after_tF_0.1'] * 1e3:.4g} | {m['total_variation_u']:.4g} | "
                         f"{m['time_saturated']:.3f} |")
        except RuntimeError as exc:  # a run that leaves the physical domain is a result, not a crash
            lines.append(f"| {name} | failed: {exc} | | |")
    text = "\n".join(lines) + "\n"
    write_stamped(out / "gains.md", text, digest)
    return text


def paper_cases(sensors: str) -> list[Case]:
    """Both controllers, both references, t_F = 1, 2, 3 s, F_ext = 500 sin(0.5 t), matched plant."""
    return [Case(c, r, tf, sensors=sensors) for c in ("proposed", "ism") for r in REFERENCES for tf in T_FS]


@dataclass(frozen=True)
class Target:
    """One acceptance target: what is measured over which cases, and the bound."""

    name: str
    cases: tuple[Case, ...]
    metric: str  # key of harness.simulate.metrics
    bound: float  # the measured worst case must be <= bound (SI units)
    unit_scale: float = 1e3  # shown in mm


def targets() -> list[Target]:
    """The bench-sensor acceptance targets as runs."""
    props = [Case("proposed", r, tf) for r in REFERENCES for tf in T_FS]
    return [
        Target("bench sensors, matched plant: max abs(sigma) after t_F + 0.1 s", tuple(props),
               "max_sigma_after_tF_0.1", 0.1e-3),
        Target("ideal sensors, matched plant: max abs(sigma) after t_F + 0.1 s",
               tuple(replace(c, sensors="ideal") for c in props), "max_sigma_after_tF_0.1", 10e-6),
        Target("ideal sensors, F_ext = 0: abs(sigma(t_F))",
               tuple(replace(c, sensors="ideal", force=NO_FORCE) for c in props), "sigma_tF", 10e-6),
        Target("[18] on the bench sensors: max abs(sigma) after t_F + 0.1 s",
               tuple(replace(c, controller="ism") for c in props), "max_sigma_after_tF_0.1", 1e-3),
        Target("ISO 6358 valve (mismatched plant), bench sensors", tuple(replace(c, valve="iso") for c in props),
               "max_sigma_after_tF_0.1", 0.5e-3),
        Target("one sample of measurement delay, bench sensors", tuple(replace(c, delay=1) for c in props),
               "max_sigma_after_tF_0.1", 1e-3),
    ]


def estimator_cases() -> list[Case]:
    """The estimators side by side: proposed law, sine, t_F = 2 s, bench sensors (measured: ideal)."""
    return [Case("proposed", "sine", 2.0, estimator="eso"), Case("proposed", "sine", 2.0, estimator="levant"),
            Case("proposed", "sine", 2.0, sensors="ideal", estimator="measured")]


def acceptance(params: Params, out: Path, duration: float, backend: str = "symbolic", workers: int = 2,
               digest: str | None = None) -> str:
    """Run the acceptance targets and the estimator comparison; write ``acceptance.md`` (stamped with ``digest``)."""
    tg = targets()
    cases = list(dict.fromkeys([c for t in tg for c in t.cases] + estimator_cases()))
    runs = run_cases(params, cases, duration, backend, workers)
    Ts = params.controller.Ts
    m = {c: metrics(r, Ts) for c, r in runs.items()}
    stroke = params.domain.y_max
    lines = ["# Bench-sensor targets\n",
             f"{backend} controller, {duration:g} s runs, F_ext = 500 sin(0.5 t) N unless stated, sine and constant "
             f"references, t_F = 1, 2, 3 s (6 runs per row). Bench sensors: y quantised to "
             f"{params.sensors.y_quant * 1e6:g} um with {params.sensors.y_noise * 1e6:g} um rms noise, pressures with "
             f"{params.sensors.p_noise:g} Pa rms noise; no velocity or acceleration sensor. Estimator "
             f"`{params.estimator.kind}`, decomposition `{params.controller.decomposition}`.\n",
             "| target | worst case | bound | holds |", "|---|---|---|---|"]
    ok_all = True
    for t in tg:
        worst = max(m[c][t.metric] for c in t.cases)
        in_stroke = all(np.abs(runs[c].x[:, 3]).max() < stroke for c in t.cases)
        ok = bool(worst <= t.bound and in_stroke)
        ok_all &= ok
        lines.append(f"| {t.name} | {worst * t.unit_scale:.4g} mm{'' if in_stroke else ' (left the stroke)'} | "
                     f"{t.bound * t.unit_scale:g} mm | {'yes' if ok else '**no**'} |")
    props = targets()[0].cases
    ratios = [m[c]["total_variation_u"] / m[replace(c, controller="ism")]["total_variation_u"] for c in props]
    better = all(m[c]["max_sigma_after_tF_0.1"] < m[replace(c, controller="ism")]["max_sigma_after_tF_0.1"]
                 for c in props)
    ok = max(ratios) <= 0.1 and better
    ok_all &= ok
    lines.append(f"| TV(u) proposed / [18], same bench sensors (max over the 6 runs); proposed more accurate in "
                 f"every run: {'yes' if better else 'no'} | {max(ratios):.3g} | 0.1 | {'yes' if ok else '**no**'} |")
    lines += ["", "## The estimators side by side (proposed law, sine, t_F = 2 s)\n",
              "| estimator | sensors | max abs(sigma) after t_F + 0.1 s [mm] | abs(sigma(t_F)) [mm] | TV(u) [V] |",
              "|---|---|---|---|---|"]
    for c in estimator_cases():
        mc = m[c]
        lines.append(f"| {c.estimator} | {c.sensors} | {mc['max_sigma_after_tF_0.1'] * 1e3:.4g} | "
                     f"{mc['sigma_tF'] * 1e3:.4g} | {mc['total_variation_u']:.4g} |")
    lines += ["", "## Every run\n", "| run | max abs(sigma) after t_F + 0.1 s [mm] | abs(sigma(t_F)) [mm] | "
              "TV(u) [V] | saturated [s] |", "|---|---|---|---|---|"]
    for c in cases:
        mc = m[c]
        lines.append(f"| {c.label} | {mc['max_sigma_after_tF_0.1'] * 1e3:.4g} | {mc['sigma_tF'] * 1e3:.4g} | "
                     f"{mc['total_variation_u']:.4g} | {mc['time_saturated']:.3f} |")
    lines.append(f"\nAll targets hold: **{'yes' if ok_all else 'no'}**.")
    text = "\n".join(lines) + "\n"
    write_stamped(out / "acceptance.md", text, digest)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.experiments", description=__doc__)
    ap.add_argument("--out", type=output_dir, default=report_dir("experiments"),
                    help="output folder (default report/experiments; `make publish`: docs)")
    ap.add_argument("--controller", choices=("symbolic", "c"), default="symbolic", help="controller implementation")
    ap.add_argument("--sensors", choices=("bench", "ideal"), default="bench", help="what the controller reads")
    ap.add_argument("--duration", type=positive_float("s"), default=20.0, help="length of each run [s]")
    ap.add_argument("--params", type=existing_file, default=params_mod.DEFAULT_PATH)
    ap.add_argument("--profile", default=None, help="parameter profile, e.g. paper (see [profile.*] in the file)")
    ap.add_argument("--acceptance", action="store_true", help="run the acceptance targets instead of the figures")
    ap.add_argument("--workers", type=int_at_least(1), default=2, help="processes running cases")
    args = ap.parse_args(argv)
    try:
        p = params_mod.load(args.params, profile=args.profile)
        if args.sensors == "bench" and p.estimator.kind == "measured":
            raise ValueError(f"--sensors bench: estimator.kind = 'measured' (profile {args.profile!r}) needs a "
                             "velocity and an acceleration sensor; use --sensors ideal")
    except ValueError as exc:
        sys.stderr.write(f"python -m harness.experiments: error: {exc}\n")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    digest = inputs_digest(args.params)
    report: Callable[[str], None] = lambda s: print(s, flush=True)  # noqa: E731
    if args.acceptance:
        print(acceptance(p, args.out, args.duration, args.controller, args.workers, digest))
        return 0
    runs = run_cases(p, paper_cases(args.sensors), args.duration, args.controller, args.workers)
    note = (f"Controller implementation: **{args.controller}**, {args.sensors} sensors. Matched plant (polynomial "
            f"valve), F_ext = 500 sin(0.5 t) N, {args.duration:g} s runs, Ts = {p.controller.Ts * 1e3:g} ms; "
            f"estimator {p.estimator.kind}, decomposition {p.controller.decomposition}, Q = diag{p.controller.Q_diag}, "
            f"k1 = {p.controller.k1:g}, k2 = {p.controller.k2:g}, observer {p.controller.observer}, "
            f"z extrapolation {p.controller.z_extrapolation:g}, K_ism = {p.controller.K_ism:g}.")
    rows = table_rows(p, runs)
    figs = args.out / "figures" if (args.out / "figures").is_dir() else args.out
    written = _plots(runs, figs, args.controller, args.sensors)
    for path in written:
        report(f"wrote {path}")
    md = write_tables(rows, args.out, note, args.sensors, tuple(written), digest)
    report(f"wrote {md} and {md.with_suffix('.csv')}")
    print(md.read_text())
    if args.controller == "symbolic" and args.sensors == "ideal" and args.profile is None:
        paper = params_mod.load(args.params, profile="paper")
        print(gain_study(paper, p, args.out, min(args.duration, 10.0), digest))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
