"""The paper's experiments (section IV): runs, figures and the metrics table.

``python -m harness.experiments --out report [--controller symbolic|c] [--duration 20]``
writes figures like the paper's Figs. 3 and 4 (tracking for several t_F,
control inputs, chamber pressures) and ``metrics.md`` / ``metrics.csv``.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from design import params as params_mod
from design.cli import Parser
from design.params import Params
from harness.simulate import (
    CONSTANT,
    PAPER_FORCE,
    SINE,
    ControllerLike,
    Force,
    Reference,
    Run,
    SymbolicController,
    metrics,
    simulate,
)

T_FS = (1.0, 2.0, 3.0)
REFERENCES = {"sine": SINE, "constant": CONSTANT}


@dataclass(frozen=True)
class Case:
    controller: str  # "proposed" or "ism"
    reference: str  # "sine" or "constant"
    t_F: float
    force: Force = PAPER_FORCE
    valve: str = "poly"

    @property
    def label(self) -> str:
        return f"{self.controller}/{self.reference}/tF={self.t_F:g}s/{self.valve}/F={self.force.amp:g}N"


def make_controller(params: Params, kind: str, backend: str) -> ControllerLike:
    """The symbolic CasADi controller, or the compiled C one (harness.sil)."""
    if backend == "symbolic":
        return SymbolicController(params, kind)
    if backend == "c":
        from harness.sil import CController  # type: ignore[attr-defined]

        return CController(kind, params=params)  # type: ignore[no-any-return]
    raise ValueError(f"controller backend = {backend!r}: allowed values are ['symbolic', 'c']")


def run_case(params: Params, case: Case, duration: float, backend: str = "symbolic", progress: bool = False) -> Run:
    ref: Reference = REFERENCES[case.reference]
    return simulate(params, make_controller(params, case.controller, backend), t_F=case.t_F, duration=duration,
                    reference=ref, force=case.force, valve=case.valve, label=case.label, progress=progress)


def _plots(runs: dict[Case, Run], out: Path, backend: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for refname in REFERENCES:
        fig, axes = plt.subplots(4, 2, figsize=(14, 12), sharex=True)
        for j, ctrl in enumerate(("proposed", "ism")):
            title = "proposed (super-twisting observer)" if ctrl == "proposed" else "reference [18] (integral SMC)"
            for tf in T_FS:
                r = next((r for c, r in runs.items() if c.controller == ctrl and c.reference == refname
                          and c.t_F == tf), None)
                if r is None:
                    continue
                axes[0, j].plot(r.t, r.x[:, 3] * 1e3, label=f"y, t_F = {tf:g} s")
                axes[1, j].plot(r.t, (r.x[:, 3] - r.ref[:, 0]) * 1e3, label=f"t_F = {tf:g} s")
                axes[2, j].plot(r.t, r.u, lw=0.6, label=f"t_F = {tf:g} s")
                if tf == 2.0:
                    axes[3, j].plot(r.t, r.x[:, 1] / 1e5, label="p_P")
                    axes[3, j].plot(r.t, r.x[:, 0] / 1e5, label="p_N")
            if r is not None:
                axes[0, j].plot(r.t, r.ref[:, 0] * 1e3, "k--", lw=1, label="y_ref")
            axes[0, j].set_title(title)
            axes[0, j].set_ylabel("position [mm]")
            axes[1, j].set_ylabel("sigma = y - y_ref [mm]")
            axes[1, j].set_ylim(-5, 5)
            axes[2, j].set_ylabel("u [V]")
            axes[3, j].set_ylabel("pressure [bar] (t_F = 2 s)")
            axes[3, j].set_xlabel("t [s]")
            for ax in axes[:, j]:
                ax.grid(True)
                ax.legend(fontsize=7, loc="upper right")
        fig.suptitle(f"{refname} reference, F_ext = 500 sin(0.5 t) N, {backend} controller, matched plant")
        fig.tight_layout()
        path = out / f"fig_{refname}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


COLUMNS = ("controller", "reference", "t_F_s", "sigma_tF_mm", "xs_tF_norm", "max_sigma_after_tF_mm",
           "max_sigma_after_tF+0.1_mm", "rms_sigma_after_tF_mm", "total_variation_u_V", "energy_u2_V2s",
           "time_saturated_s")


def table_rows(params: Params, runs: dict[Case, Run]) -> list[dict[str, str]]:
    rows = []
    for case, r in runs.items():
        m = metrics(r, params.controller.Ts)
        rows.append({
            "controller": case.controller, "reference": case.reference, "t_F_s": f"{case.t_F:g}",
            "sigma_tF_mm": f"{m['sigma_tF'] * 1e3:.4f}", "xs_tF_norm": f"{m['xs_tF_norm']:.4g}",
            "max_sigma_after_tF_mm": f"{m['max_sigma_after_tF'] * 1e3:.4f}",
            "max_sigma_after_tF+0.1_mm": f"{m['max_sigma_after_tF_0.1'] * 1e3:.4f}",
            "rms_sigma_after_tF_mm": f"{m['rms_sigma_after_tF'] * 1e3:.4f}",
            "total_variation_u_V": f"{m['total_variation_u']:.4g}", "energy_u2_V2s": f"{m['energy_u2']:.4g}",
            "time_saturated_s": f"{m['time_saturated']:.3f}",
        })
    return rows


def write_tables(rows: list[dict[str, str]], out: Path, note: str) -> None:
    with (out / "metrics.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    lines = [f"# Paper experiments: metrics\n\n{note}\n", "| " + " | ".join(COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r[c] for c in COLUMNS) + " |" for r in rows]
    (out / "metrics.md").write_text("\n".join(lines) + "\n")


GAIN_VARIANTS = (
    ("paper gains k1 = 700, k2 = 1000; explicit Euler; u_d = -z", 700.0, 1000.0, "explicit", 0.0),
    ("paper gains; implicit observer; u_d = -z", 700.0, 1000.0, "implicit", 0.0),
    ("paper gains; implicit; z extrapolated one sample", 700.0, 1000.0, "implicit", 1.0),
    ("k2 = 1500 > rho; implicit; u_d = -z", 700.0, 1500.0, "implicit", 0.0),
)


def gain_study(params: Params, out: Path, duration: float) -> str:
    """What the paper's gains as read do (spec section 9), next to this project's choices."""
    from dataclasses import replace

    lines = ["# Observer gains and discretisation (sine reference, t_F = 2 s, F_ext = 500 sin(0.5 t) N)\n",
             f"{duration:g} s runs, matched plant, ideal sensors.\n",
             "| variant | max abs(sigma) after t_F + 0.1 s [mm] | total variation of u [V] | sat. time [s] |",
             "|---|---|---|---|"]
    variants = [*GAIN_VARIANTS, ("this project: " + f"k1 = {params.controller.k1:g}, k2 = {params.controller.k2:g}, "
                                 f"{params.controller.observer}, z extrapolation {params.controller.z_extrapolation:g}",
                                 params.controller.k1, params.controller.k2, params.controller.observer,
                                 params.controller.z_extrapolation)]
    for name, k1, k2, scheme, ze in variants:
        q = replace(params, controller=replace(params.controller, k1=k1, k2=k2, observer=scheme, z_extrapolation=ze))
        print(f"gain study: {name}", flush=True)
        try:
            r = simulate(q, SymbolicController(q, "proposed"), t_F=2.0, duration=duration, reference=SINE,
                         force=PAPER_FORCE, label=name)
            m = metrics(r, q.controller.Ts)
            lines.append(f"| {name} | {m['max_sigma_after_tF_0.1'] * 1e3:.3f} | {m['total_variation_u']:.4g} | "
                         f"{m['time_saturated']:.3f} |")
        except RuntimeError as exc:  # a run that leaves the physical domain is a result, not a crash
            lines.append(f"| {name} | failed: {exc} | | |")
    text = "\n".join(lines) + "\n"
    (out / "gains.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.experiments", description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("report"), help="output folder")
    ap.add_argument("--controller", choices=("symbolic", "c"), default="symbolic", help="controller implementation")
    ap.add_argument("--duration", type=float, default=20.0, help="length of each run [s]")
    ap.add_argument("--params", type=Path, default=params_mod.DEFAULT_PATH)
    args = ap.parse_args(argv)
    if not args.duration > 0:
        ap.error(f"--duration {args.duration}: must be > 0 s")
    try:
        p = params_mod.load(args.params)
    except ValueError as exc:
        sys.stderr.write(f"python -m harness.experiments: error: {exc}\n")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    cases = [Case(c, r, tf) for c in ("proposed", "ism") for r in REFERENCES for tf in T_FS]
    runs: dict[Case, Run] = {}
    report: Callable[[str], None] = lambda s: print(s, flush=True)  # noqa: E731
    for i, case in enumerate(cases, 1):
        report(f"[{i}/{len(cases)}] {case.label} ({args.controller})")
        runs[case] = run_case(p, case, args.duration, args.controller, progress=sys.stderr.isatty())
    note = (f"Controller implementation: **{args.controller}**. Matched plant (polynomial valve), ideal sensors, "
            f"F_ext = 500 sin(0.5 t) N, {args.duration:g} s runs, Ts = {p.controller.Ts * 1e3:g} ms; "
            f"k1 = {p.controller.k1:g}, k2 = {p.controller.k2:g}, observer {p.controller.observer}, "
            f"z extrapolation {p.controller.z_extrapolation:g}, K_ism = {p.controller.K_ism:g}.")
    rows = table_rows(p, runs)
    write_tables(rows, args.out, note)
    for path in _plots(runs, args.out, args.controller):
        report(f"wrote {path}")
    report(f"wrote {args.out / 'metrics.md'} and {args.out / 'metrics.csv'}")
    print((args.out / "metrics.md").read_text())
    if args.controller == "symbolic":
        print(gain_study(p, args.out, min(args.duration, 10.0)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
