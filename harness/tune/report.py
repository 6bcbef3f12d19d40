"""The tune's report: ``docs/tune.md`` (:func:`markdown`) and the console summary (:func:`report_text`)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np

from design import estimator as est_mod

from . import choice as ch
from .evaluate import SEED, RunResult, Summary
from .grid import BOUND_CASE, RHO_MARGIN, T_F_NOMINAL, fmt_poles, plan_checks, poles_nominal, sci
from .run import WORKERS, Result
from .toml_edit import format_value

FIGURE = "figures/tune_tradeoff.png"


def um(x: float) -> str:
    """An error [m] in um with 2 decimals, 'left stroke' for inf, '-' for nan."""
    return "left stroke" if x == math.inf else ("-" if not math.isfinite(x) else f"{x * 1e6:.2f}")


def cell(runs: list[RunResult]) -> str:
    """'error / TV' of the worst of some runs of one case ('-' if none)."""
    if not runs:
        return "-"
    left = [r for r in runs if r.left_stroke]
    if left:
        return f"left stroke ({min(r.t_end for r in left):.2f} s)"
    if any(r.failure for r in runs):
        return "failed"
    err, tv, sat = max(r.error for r in runs), max(r.tv for r in runs), max(r.t_sat for r in runs)
    return f"{err * 1e6:.2f} / {tv:.0f}" + (f" sat {sat * 1e3:.0f} ms" if sat > 0 else "")


def eso_poles(res: Result, q_w: float) -> str:
    """The ESO's poles for q_w [1/s]."""
    return fmt_poles(est_mod.eso_poles(replace(res.est_base, q_w=q_w), res.Ts))


def worst_case(s: Summary, res: Result, seeds: tuple[int, ...]) -> str:
    """Name of the case that sets the worst error of s."""
    errs = {c.name: s.case_error(c.name, seeds) for c in res.cases}
    errs = {k: v for k, v in errs.items() if not math.isnan(v)}
    return max(errs, key=lambda k: errs[k]) if errs else "-"


def seed_spread(res: Result, i: int) -> float:
    """max - min over the seeds of candidate i's worst error [m]."""
    e = [res.eso[i].error((sd,)) for sd in res.seeds]
    return max(e) - min(e) if all(math.isfinite(x) for x in e) else math.nan


def status(s: Summary, res: Result) -> str:
    """Admissibility column of the candidate table (screening seed)."""
    if s.pruned:
        return "pruned: " + s.pruned
    if s.score(res.cases, (SEED,)).admissible:
        return "yes"
    why = [f"{w} on {c}" for c, w in s.failed()] + (["eq. (13)"] if not s.gains_ok else [])
    why += ["float"] if not s.float_ok else []
    return "no (" + ", ".join(why) + ")"


def mark(res: Result, i: int) -> str:
    """' **chosen**', ' alternative', ' (current file)' marks of row i."""
    m = " **chosen**" if i == res.choice.index else (" alternative" if i == res.alternative else "")
    return m + (" (current file)" if i == res.current else "")


def notes(res: Result) -> list[str]:
    """What the reader of the choice should know: the float criterion, grid edges, the deciding case."""
    c, out = res.chosen.candidate, []
    if res.unconstrained is not None and res.unconstrained.index != res.choice.index:
        u = res.eso[res.unconstrained.index]
        out.append(f"without the float criterion the rule would choose {u.candidate.label} (worst error "
                   f"{um(u.error(res.seeds))} um, worst TV {u.tv(res.seeds):.1f} V), but delta(0) of w = "
                   f"{u.candidate.w:g} leaves the normal floats beyond t_F = {res.tf_limit(u.candidate.w):g} s "
                   f"< t_F_max = {res.t_F_max:g} s")
    ws = sorted({s.candidate.w for s in res.eso})
    ws_ok = [w for w in ws if res.tf_limit(w) >= res.t_F_max]
    if ws_ok and c.w == max(ws_ok) and c.w < max(ws):
        out.append(f"w = {c.w:g} is the largest w of the grid the float criterion admits (t_F limit "
                   f"{res.tf_limit(c.w):g} s >= t_F_max = {res.t_F_max:g} s)")
    elif c.w in (min(ws), max(ws)) and len(ws) > 1:
        out.append(f"w = {c.w:g} is on the edge of the grid {ws}: the optimum may lie beyond it")
    for name, vals, f in (("q_w", sorted({s.candidate.q_w for s in res.eso}), sci),
                          ("k2", sorted({s.candidate.k2 for s in res.eso}), "{:g}".format)):
        v = getattr(c, name)
        if v in (min(vals), max(vals)) and len(vals) > 1:
            out.append(f"{name} = {f(v)} is on the edge of the grid [{', '.join(f(x) for x in vals)}]: the "
                       "optimum may lie beyond it")
    full = [s for s in res.eso if s.complete(res.cases, (SEED,))]
    by = Counter(worst_case(s, res, (SEED,)) for s in full)
    out.append(f"the case that sets the worst error, over the {len(full)} fully evaluated candidates (seed {SEED}): "
               + ", ".join(f"{k} {n}x" for k, n in by.most_common()) + f"; for the choice: "
               f"{worst_case(res.chosen, res, res.seeds)}")
    if res.current is not None and res.current != res.choice.index:
        cur, chs = res.eso[res.current], res.chosen
        d = cur.error(res.seeds) - chs.error(res.seeds)
        spread = max(seed_spread(res, res.current), seed_spread(res, res.choice.index))
        out.append(f"the file's design ({cur.candidate.label}) has worst error {um(cur.error(res.seeds))} um "
                   f"({'admissible' if res.final_score(res.current).admissible else 'not admissible'}): "
                   f"{um(d)} um more than the choice, {'within' if abs(d) <= spread else 'beyond'} the "
                   f"seed-to-seed spread of the two ({um(spread)} um)")
    return out


def _poles_tables(res: Result) -> list[str]:
    lines = ["## Nominal loop per w", "",
             "| w | Q_diag | poles [1/s] | delta(0), sine x_s(0), t_F = 2 s "
             "| largest t_F with delta(0) a normal float |",
             "|---|---|---|---|---|"]
    for w in sorted({s.candidate.w for s in res.eso}):
        q = (w**6, w**4, w**2)
        d0 = plan_checks(q, res.Ts)[0].delta0
        lim = res.tf_limit(w)
        lines.append(f"| {w:g} | {format_value(list(q))} | {fmt_poles(poles_nominal(w))} | "
                     f"[{', '.join(f'{v:.3g}' for v in d0)}] | {lim:g} s"
                     f"{'' if lim >= res.t_F_max else ' (< t_F_max)'} |")
    lines += ["", "| q_w [(m/s^5)^2/Hz] | ESO poles [1/s] |", "|---|---|"]
    lines += [f"| {sci(q)} | {eso_poles(res, q)} |" for q in sorted({s.candidate.q_w for s in res.eso})]
    return lines


def markdown(res: Result) -> str:
    """The report ``tune.md``."""
    chs, c, names = res.chosen, res.chosen.candidate, [k.name for k in res.cases]
    n_pruned = sum(1 for s in res.eso if s.pruned)
    st = res.stage_times
    seeds = ", ".join(map(str, res.seeds))
    lines = [
        "# Tuning: nominal weight, super-twisting gains, ESO noise model (`make tune`)", "",
        f"Generated by `python -m harness.tune` from `{res.params_path.name}` in {res.runtime:.0f} s ({WORKERS} worker "
        f"processes; grid stage A {st.get('A', 0):.0f} s, B {st.get('B', 0):.0f} s, finalists {st.get('C', 0):.0f} s, "
        f"side studies {st.get('side', 0):.0f} s). {len(res.eso)} ESO candidates, each run on every case below "
        "(closed loop in `harness.simulate`: CVODES truth plant, symbolic CasADi step; F_ext = 500 sin(0.5 t) N; "
        "bench sensors `Sensors.bench`: y quantised to 1 um with 0.5 um noise, pressures with 500 Pa noise, "
        "times the noise scale; one seed for every candidate, so they differ by design and not by draw).", "",
        "| case | reference | t_F [s] | truth plant | sensors |", "|---|---|---|---|---|",
        *[k.describe() for k in res.cases], "",
        f"Runs of {', '.join(sorted({f'{d:g} s' for d in res.durations.values()}))}. Error = max abs(sigma) after "
        "t_F + 0.1 s [um]; TV = total variation of u [V]; cells are `error / TV`; \"sat\" = saturated (the recovery "
        "law takes over); a run whose abs(y) exceeds y_max = 72 mm is stopped (\"left stroke\", at the time given). "
        "The robustness cases are a valve flow gain g = T/293 x psi_scale = 1.086 (the campaign's failures had "
        "g >= 1.05, mostly with one sample of delay: a growing 2-3 Hz oscillation, then the end stops).", "",
        "## Choice rule", "",
        "Admissible: on every case, every run inside the stroke and never saturated; gains meeting eq. (13); delta(0) "
        f"of the paper's two initial conditions a normal float for every t_F up to t_F_max = {res.t_F_max:g} s "
        "(single-precision build; delta(0) ~ e^(-w t_F)). Among the admissible candidates, with e* the best "
        f"worst-case error over all cases: TV_ref = the smallest worst-case TV among those within {ch.ERR_FACTOR:g} "
        f"e*, budget = {ch.TV_FACTOR:g} TV_ref; the choice is the smallest worst-case error within the budget.", "",
        f"Stages: (A) `{BOUND_CASE}` on the whole grid, seed {SEED}; its error is a lower bound of a candidate's "
        "worst error. (B) the other cases, candidates in the order of that bound, skipping (\"pruned\") those already "
        "out of the race: inadmissible, or with a bound above 1.5 x the worst error of a fully evaluated admissible "
        f"candidate (then it is above 1.5 e*: never chosen, never TV_ref, never a finalist) - {n_pruned} pruned. "
        f"(C) the candidates within 1.5 e* of the screening (with and without the float criterion) and the file's "
        f"design are re-run with seeds {seeds}; the rule is applied to them with the worst case over cases and seeds.",
        "", f"Here: screening e* = {um(res.screen.best_error)} um -> {len(res.finalists)} finalists; final e* = "
        f"{um(res.choice.best_error)} um, TV_ref = {res.choice.tv_reference:.1f} V, budget = "
        f"{res.choice.tv_budget:.1f} V.", "", *[f"- Note: {n}." for n in notes(res)], "",
        "## Chosen design", "",
        f"- **w = {c.w:g}**: Q_diag = {format_value(list(c.Q_diag))}, nominal poles "
        f"{fmt_poles(poles_nominal(c.w))} 1/s",
        f"- **q_w = {format_value(c.q_w)}** (m/s^5)^2/Hz: ESO poles {eso_poles(res, c.q_w)} 1/s",
        f"- **k1 = {c.k1:g}, k2 = {c.k2:g}**, **rho = {res.rho:g}** m/s^4 (= {RHO_MARGIN:g} x max abs(F_ext'')/M = "
        f"{RHO_MARGIN:g} x {res.rho_raw:.4g}, rounded up)",
        f"- eq. (13): {res.gains.message()}",
        f"- worst error {um(chs.error(res.seeds))} um, worst TV(u) {chs.tv(res.seeds):.1f} V (cases x seeds {seeds})",
        "", f"Predefined time, sampled nominal loop (ZOH, Ts = 1 ms) of the chosen Q at t_F = {T_F_NOMINAL:g} s:", "",
        "| x_s(0) | delta(0) [m, m/s, m/s^2] | abs(x_s(t_F)) |", "|---|---|---|",
        *[f"| {pc.name} {list(pc.x0)} | [{', '.join(f'{v:.6g}' for v in pc.delta0)}] | "
          f"{np.linalg.norm(pc.xs_tF):.1e} |" for pc in res.checks],
        "", "Lines `--write` puts into the parameter file:", "", "```toml",
        *[f"[{s}] {k} = {format_value(v)}" for (s, k), v in res.values.items()], "```", "",
        f"## Finalists (worst over seeds {seeds})", "",
        "| # | design | " + " | ".join(names) + " | worst error per seed [um] | worst error [um] | worst TV [V] "
        "| admissible |", "|---|---|" + "---|" * (len(names) + 4)]
    for i in sorted(res.finalists, key=lambda i: (res.eso[i].error(res.seeds), i)):
        f = res.eso[i]
        adm = res.final_score(i).admissible
        why = "yes" if adm else ("no (float)" if res.final_score(i, False).admissible else "no")
        lines.append(f"| {i}{mark(res, i)} | {f.candidate.label} | "
                     + " | ".join(cell(f.case_runs(n, res.seeds)) for n in names)
                     + f" | {' / '.join(um(f.error((sd,))) for sd in res.seeds)} | {um(f.error(res.seeds))} | "
                     f"{f.tv(res.seeds):.1f} | {why} |")
    lines += ["", "![trade-off](" + FIGURE + ")", "", *_poles_tables(res), "",
              f"## Candidates (ESO), screening seed {SEED}", "",
              "| # | w | q_w | k1 | k2 | " + " | ".join(names) + " | worst error [um] | worst TV [V] | admissible |",
              "|" + "---|" * (len(names) + 8)]
    for i, s in enumerate(res.eso):
        k = s.candidate
        full = s.complete(res.cases, (SEED,))
        lines.append(f"| {i}{mark(res, i)} | {k.w:g} | {sci(k.q_w)} | {k.k1:g} | {k.k2:g} | "
                     + " | ".join(cell(s.case_runs(n, (SEED,))) for n in names)
                     + f" | {um(s.error((SEED,))) if full or s.failed() else '>= ' + um(s.lower_bound)} | "
                     f"{s.tv((SEED,)):.1f} | {status(s, res)} |")
    lines += ["", f"## Levant differentiator at the chosen w = {c.w:g}, k1 = {c.k1:g}, k2 = {c.k2:g} (side by side, "
              f"seed {SEED})", "", "| L [m/s^3] | " + " | ".join(names) + " | worst error [um] |",
              "|---|" + "---|" * (len(names) + 1)]
    lines += [f"| {s.candidate.L:g} | " + " | ".join(cell(s.case_runs(n)) for n in names) + f" | {um(s.error())} |"
              for s in res.levant]
    nom = [k.name for k in res.cases if k.nominal_sensors]
    lines += ["", "## Noise level", "", f"Worst error over the cases with nominal sensors ({', '.join(nom)}) [um] at "
              f"bench noise scale s (position and pressure noise times s), seed {SEED}:", "",
              "| design | " + " | ".join(f"s = {x:g}" for x in res.scales) + " |", "|---|" + "---|" * len(res.scales)]
    for i in res.noise:
        lines.append(f"| {res.eso[i].candidate.label}{mark(res, i)} | "
                     + " | ".join(um(noise_error(res, i, x)) for x in res.scales) + " |")
    lines += ["", "## Limits of this evaluation", "",
              "- The robustness cases are one point of the campaign's spread (valve gain +8.6 %, noise x 2, one sample "
              "of delay, nominal M, b_v, V0, S, no pressure offset), not the campaign: `python -m harness.campaign` "
              "with the written file is the check of a choice.",
              "- The error windows (t_F + 0.1 s to the run's end) cover part of the force's 12.6 s period: longer "
              "runs meet larger peaks (`--duration`), so the errors rank designs rather than bound them.",
              "- One worst case over all cases: when one case sets it for nearly every candidate (see the notes), the "
              "rule ranks by that case, and the others only decide admissibility.", ""]
    return "\n".join(lines)


def noise_error(res: Result, i: int, scale: float) -> float:
    """Worst error of candidate i over the nominal-sensor cases at a noise scale [m]."""
    runs = list(res.noise[i][scale].values())
    return max(r.worst for r in runs) if runs else math.nan


def report_text(res: Result) -> str:
    """The console summary."""
    c, alt = res.chosen.candidate, res.eso[res.alternative]
    cur = res.eso[res.current] if res.current is not None else None
    lines = [
        f"rho = {RHO_MARGIN:g} x max|F_ext''|/M = {RHO_MARGIN:g} x {res.rho_raw:.4g} -> {res.rho:g} m/s^4",
        f"screening (seed {SEED}): e* = {um(res.screen.best_error)} um, {sum(1 for s in res.eso if s.pruned)} of "
        f"{len(res.eso)} pruned -> {len(res.finalists)} finalist(s) re-run with seeds {res.seeds}",
        f"choice rule on the finalists: e* = {um(res.choice.best_error)} um, TV_ref = {res.choice.tv_reference:.2f} V, "
        f"budget {ch.TV_FACTOR:g} x TV_ref = {res.choice.tv_budget:.2f} V",
        f"chosen: {c.label}: worst error {um(res.chosen.error(res.seeds))} um, worst TV(u) "
        f"{res.chosen.tv(res.seeds):.2f} V",
        f"  nominal poles {fmt_poles(poles_nominal(c.w))} 1/s; ESO poles {eso_poles(res, c.q_w)} 1/s",
        f"alternative: {alt.candidate.label}: worst error {um(alt.error(res.seeds))} um, worst TV(u) "
        f"{alt.tv(res.seeds):.2f} V",
        *([f"current file: {cur.candidate.label}: worst error {um(cur.error(res.seeds))} um, worst TV(u) "
           f"{cur.tv(res.seeds):.2f} V"] if cur is not None else []),
        f"eq. (13): {res.gains.message()}", *[f"note: {n}" for n in notes(res)]]
    for pc in res.checks:
        lines.append(f"delta(0) for x_s(0) = {list(pc.x0)} ({pc.name}), t_F = {T_F_NOMINAL:g} s, sampled: "
                     f"[{', '.join(f'{v:.6g}' for v in pc.delta0)}]; |x_s(t_F)| = {np.linalg.norm(pc.xs_tF):.1e}")
    lines.append("Levant side by side: " + "; ".join(f"L={s.candidate.L:g}: {um(s.error())}" for s in res.levant))
    return "\n".join(lines)
