"""docs/pil_report.md and the summary ``make pil`` prints: each function reads the campaign, a
:class:`~harness.pil.campaign.Results`, and returns lines (Markdown but for :func:`summary_lines`)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from codegen import build, target
from codegen.pil.common import CLOCK_HZ, HOST_CC, MACHINE, OFF_NOMINAL, PRECISIONS, QEMU, STATUS_NAMES, status_names
from codegen.pil.images import _controller_flags
from codegen.pil.qemu import qemu_command
from design import control_law
from harness.pil.campaign import Results
from harness.pil.counts import Counts
from harness.pil.experiment import Trajectory


def _us(insns: float) -> str:
    return f"{insns / CLOCK_HZ * 1e6:.1f} us"


def _bit_census(traj: Trajectory) -> str:
    """``FALLBACK 200 samples (first 2500), ...`` for the off-nominal bits a trajectory contains."""
    parts = []
    for bit in (control_law.STATUS_FALLBACK, control_law.STATUS_RECOVERY, control_law.STATUS_REPLAN,
                control_law.STATUS_SATURATED, control_law.STATUS_CONTACT):
        idx = np.nonzero(traj.status & bit)[0]
        if idx.size:
            parts.append(f"{STATUS_NAMES[bit]} {idx.size} from sample {idx[0]}")
    return ", ".join(parts) or "none off-nominal"


def _init_lines(res: Results) -> list[str]:
    dbl = [c for c in res.counts if " double " in c.label]
    if not dbl:
        return []
    c = dbl[0]
    ratio = c.init_insns / float(np.median(c.normal()))
    return [f"Init runs once: its count is one call (+/- {c.per_tick:g} instructions). In double it costs "
            f"{ratio:.1f} steps, {_us(c.init_insns)} at one instruction per cycle ({c.init_insns / CLOCK_HZ * 1e5:.0f} "
            "% of the 1 ms period, before any wait state): call `pt3sm_init` before the sampling interrupt is "
            "enabled, not inside it."]


def _by_precision(res: Results) -> Iterator[tuple[str, list[Counts], np.ndarray, np.integer, int]]:
    """Per precision that has counts: (precision, its counts, their normal-path counts, the worst count, its status)."""
    for prec in PRECISIONS:
        cs = [c for c in res.counts if f" {prec} " in c.label]
        if not cs:
            continue
        allx, alls = np.concatenate([c.insns for c in cs]), np.concatenate([c.status for c in cs])
        k = int(np.argmax(allx))
        yield prec, cs, np.concatenate([c.normal() for c in cs]), allx[k], int(alls[k])


def count_rows(res: Results) -> list[str]:
    """Markdown rows of the instruction counts, normal and worst path per precision, and time estimates [us]."""
    rows = ["| build | normal path: median / max [insns] | worst path [insns] (status) | init [insns] "
            "| ESTIMATE at 168 MHz, CPI 1: normal median / worst |",
            "|---|---:|---:|---:|---:|"]
    for prec, cs, normal, worst, status in _by_precision(res):
        med = float(np.median(normal))
        rows.append(f"| pt3sm {prec} | {med:.0f} / {normal.max()} | {worst} ({status_names(status)}) | "
                    f"{cs[0].init_insns} | {_us(med)} / {_us(worst)} ({worst / CLOCK_HZ * 1e3 * 100:.1f} % "
                    f"of 1 ms) |")
    return rows


def path_rows(res: Results) -> list[str]:
    """Markdown rows of the instruction counts by path (status class) on each trajectory [instructions]."""
    rows = ["| build | path | samples | min | median | max |", "|---|---|---:|---:|---:|---:|"]
    classes = (("normal (no fallback/recovery/saturation bits)", lambda s: (s & OFF_NOMINAL) == 0),
               ("FALLBACK", lambda s: (s & control_law.STATUS_FALLBACK) != 0),
               ("RECOVERY", lambda s: (s & control_law.STATUS_RECOVERY) != 0),
               ("REPLAN", lambda s: (s & control_law.STATUS_REPLAN) != 0))
    for c in res.counts:
        for name, sel in classes:
            m = sel(c.status)
            if m.any():
                v = c.insns[m]
                rows.append(f"| {c.label} | {name} | {int(m.sum())} | {v.min()} | {np.median(v):.0f} | {v.max()} |")
    return rows


def summary_lines(res: Results) -> list[str]:
    """The figures as plain lines (what ``make pil`` prints)."""
    lines = ["Lockstep (target vs x86-64 host build, same input table):"]
    lines += [f"  {d.line()}" for d in res.lockstep]
    lines += [f"  {s}" for s in res.host_vs_sil]
    lines.append("Instructions per step on the target (QEMU -icount shift=0, SysTick; instructions, not cycles):")
    for c in res.counts:
        n = c.normal()
        k = int(np.argmax(c.insns))
        lines.append(f"  {c.label}: normal median {np.median(n):.0f} (max {n.max() if n.size else 'n/a'}), worst "
                     f"{c.insns[k]} at sample {k} ({status_names(int(c.status[k]))}); init {c.init_insns}; "
                     f"{c.per_tick:g} insns/tick, +/-{c.resolution:g}")
    worst = max((int(c.insns.max()) for c in res.counts if " double " in c.label), default=0)
    if worst:
        lines.append(f"  ESTIMATE at {CLOCK_HZ / 1e6:g} MHz, one instruction per cycle (a lower bound on time): "
                     f"double worst {_us(worst)}; float worst "
                     f"{_us(max(int(c.insns.max()) for c in res.counts if ' float ' in c.label))}")
    lines.append("Closed loop through the target (harness plant on the host, one exchange per sample) vs SIL:")
    for lp in res.loops:
        lines.append(f"  {lp.label}: {lp.samples} samples, max |y_pil - y_sil| = {lp.max_dy:.3g} m, max |du| = "
                     f"{lp.max_du:.3g} V, {'bit for bit identical' if lp.identical else 'NOT identical'}; "
                     f"{lp.seconds:.1f} s wall")
    lines.append(f"Runtimes: build {res.build_seconds:.1f} s (cached when unchanged); "
                 + ", ".join(f"{k} {v:.1f} s" for k, v in res.timings.items()))
    return lines


def report(res: Results) -> str:
    """The docs/pil_report.md text (Markdown)."""
    qemu_v, arm_v, host_v = build.compiler_version(QEMU), target.toolchain_version(), build.compiler_version(HOST_CC)
    nom, flt = res.trajectories
    fast = [d for d in res.lockstep if "fast" in d.label]
    lines = [
        "# Processor-in-the-loop: the shipped step on an emulated Cortex-M4F",
        "",
        "Generated by `python -m harness.pil` (`make pil`: harness/pil and codegen/pil); do not edit by hand.",
        "",
        f"Emulator: `{qemu_v}`, machine `{MACHINE}` (Cortex-M4 with the single-precision FPU, fpv4-sp-d16). "
        f"Cross compiler: `{arm_v}`, newlib with rdimon semihosting. Host: `{host_v}`, x86-64.",
        "",
        "## What runs",
        "",
        "- Target image: the controller's translation unit compiled with the flags of `codegen.target` "
        f"(`{' '.join(_controller_flags('target', 'double', 'off'))}`; float adds "
        f"`{' '.join(target.FLOAT_EXTRA)}`), linked with `codegen/pil/startup.c` (vector table, .data/.bss, "
        "FPU on), `codegen/pil/link.ld` (code at 0x0, RAM at 0x20000000) and `codegen/pil/driver.c`.",
        "- Host image: the same driver and controller compiled with gcc "
        f"`{' '.join(_controller_flags('host', 'double', 'off'))}` (float adds `-Wdouble-promotion "
        "-Wfloat-conversion`, codegen.single's flags).",
        "- Sources: double = generated/ (committed), float = build/float/ from `codegen.single.emit()`; "
        "sha256 of the .c, .h and _kernel.inc compiled: "
        + ", ".join(f"{k} `{v}`" for k, v in sorted(res.sources.items())) + ".",
        "- Inputs: the controller inputs (meas[5], ref[4] per sample; t_F = 2 s) recorded from a SIL run "
        "(`harness.sil.CController`, host C library) of the paper experiment: sine reference 0.04 sin t, "
        "F_ext = 500 sin 0.5t, matched plant, bench sensors `Sensors.bench(params, seed=1)` (noisy y and "
        "pressures; v and a are NaN, which the ESO configuration does not read). "
        f"Trajectories: **nominal**, {nom.n} samples; **{flt.name}**, {flt.n} samples (p_P = NaN for 200 samples; "
        f"status bits seen in the SIL run: {_bit_census(flt)}). Both controllers get the same tables (the proposed "
        "controller's loop): for ism3 an open-loop input sequence, which is what a lockstep of the arithmetic needs.",
        "- Exchange: semihosting file I/O; every real as its IEEE-754 bit pattern in hex (exact, NaN included). "
        "Lockstep: the whole table in one file. Closed loop: `pil.in`/`pil.out` are named pipes, one record "
        "each way per sample.",
        "",
        "## Lockstep",
        "",
        "Every sample: u, the 11 diagnostics, the status word and the whole state vector x after the step "
        "(and the state after init), target against host, bit for bit.",
        "",
        "| run | samples | verdict | samples differing (status) | max abs du [V] | du / max abs u "
        "| state: max diff / range (component) | diagnostics: max diff / range (field) |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for d in res.lockstep:
        verdict = "**bit for bit**" if d.identical else "differs"
        lines.append(f"| {d.label} | {d.samples} | {verdict} | {d.mismatched_samples} ({d.status_mismatches}) | "
                     f"{d.max_abs_u:.3g} | {d.max_rel_u:.3g} | {d.max_rel_x:.3g}"
                     f"{f' ({d.worst_x})' if d.max_rel_x else ''} | {d.max_rel_diag:.3g}"
                     f"{f' ({d.worst_diag})' if d.max_rel_diag else ''} |")
    lines += ["", *[f"- {s}." for s in res.host_vs_sil], ""]
    lines += [
        "Double runs entirely in libgcc's soft-float routines on this FPU (single precision only), which round "
        "as IEEE 754 requires; newlib's sqrt, floor, fmax, fmin are exact too: hence the same bits as x86-64 SSE2. "
        "Float runs on the FPU; with `-ffp-contract=off` on both sides every operation is one correctly rounded "
        "IEEE single operation on both machines. `-ffp-contract=fast` lets the target fuse a*b+c into `vfma.f32` "
        "(one rounding instead of two), which changes the bits:",
        "",
    ]
    lines += [f"- {d.line()}" for d in fast]
    lines += ["", "Fused multiply-add instructions (vfma/vfms/vfnma/vfnms) in the float images: "
              + ", ".join(f"{k}: {v}" for k, v in res.fused.items()) + "."]
    lines += ["", "Double has nothing to contract on this FPU (no double-precision unit, so no double FMA "
              "instruction): its arithmetic is the same libgcc calls whatever -ffp-contract says.",
              "", "The shipped float flags (`-std=c99`) imply `-ffp-contract=off` in GCC; a build with "
              "`-std=gnu99` or `-ffp-contract=fast` would not match the host bit for bit.", ""]
    lines += ["## Instructions per step", "",
              "QEMU with `-icount shift=0` advances virtual time by 1 ns per executed guest instruction; SysTick "
              "(processor clock, 25 MHz in the model) then ticks once every 40 instructions (calibrated on every "
              "run with a loop of known length; QEMU 7.2 does not model the DWT cycle counter, CYCCNT reads 0). "
              "Each sample is stepped `reps` times from the same state and an "
              "empty function with the same signature is called as often, so the difference is the step's own "
              "instruction count from entry to return, to +/- 2 ticks / reps.",
              "",
              "**These are instruction counts, not cycles.** QEMU is not cycle-accurate: it does not model "
              "pipeline, flash wait states, bus contention, or the 1 to 12 cycles an instruction takes on a "
              "real Cortex-M4. The times below divide by the clock with one instruction per cycle: an **ESTIMATE**, "
              "and a lower bound, not a measurement. On an STM32F4 at 168 MHz (5 flash wait states behind the "
              "ART cache) expect more; measure with DWT CYCCNT on hardware.",
              "",
              *count_rows(res), "",
              *_init_lines(res), "",
              "By path (status bits of the step):", "", *path_rows(res), "",
              "Normal path: samples without FALLBACK, RECOVERY, REPLAN, CONTACT or SATURATED. The step runs a small "
              "verdict kernel, then the normal-path kernel `pt3sm_cs_plan` (no guard stand-ins, fallback, recovery "
              "law or contact handling) or, when the guard or the mode asks for it, the full kernel `pt3sm_cs_full`: "
              "the fallback and recovery samples take the full one, hence their larger counts (in double the "
              "fallback samples are cheaper nonetheless: their NaN pressure takes libgcc's short cuts). Within "
              "a kernel the emitted code is straight-line with selects (c ? a : b): where GCC turns a select into "
              "a branch it can skip the unused operand's arithmetic, and libgcc's soft-float routines take "
              "data-dependent short cuts (zeros, NaN). The worst case is therefore "
              "measured, per sample: it is the worst **observed** over "
              f"{sum(t.n for t in res.trajectories)} samples (normal, fallback, recovery, re-plan), not a proven "
              "worst-case execution time (no saturation or end-stop contact occurs in these runs).", ""]
    lines += ["## Closed loop through the target", "",
              "harness.simulate's truth plant (CVODES) on the host, the step on the emulated target, one "
              "exchange per sample; the same experiment with the SIL controller (double: harness.sil.CController; "
              "float: `codegen.single.controller`).", "",
              "| build | samples | max abs(y_pil - y_sil) [m] | max abs(u_pil - u_sil) [V] | verdict | wall time [s] |",
              "|---|---:|---:|---:|---|---:|"]
    for lp in res.loops:
        lines.append(f"| {lp.label} | {lp.samples} | {lp.max_dy:.3g} | {lp.max_du:.3g} | "
                     f"{'bit for bit' if lp.identical else 'differs'} | {lp.seconds:.1f} |")
    lines += ["", "## Runtimes", "", f"- build (all images, parallel; cached by digest): {res.build_seconds:.1f} s",
              *[f"- {k}: {v:.1f} s" for k, v in res.timings.items()], "",
              "## Commands", "", "```sh", "make pil                      # = python -m harness.pil",
              f"{' '.join(qemu_command(Path('build/pil/target-double-pt3sm-off/pil.elf')))}",
              "# run in a directory holding pil.in (input records); the driver writes pil.out",
              ".venv/bin/python -m pytest -q tests/test_pil.py", "```", "",
              "## What PIL shows and what it does not", "",
              "- Shows: the shipped C, compiled by the cross compiler with the shipped flags, runs on the "
              "target's instruction set (Thumb-2, hard-float ABI, soft double) with newlib's math and gives the "
              "same bits as the host build and the SIL library, on normal, fallback and recovery samples, "
              "in open and closed loop; the instruction count per step and its spread.",
              "- Does not show: timing on silicon (no cycles, wait states, caches or interrupt latency), the "
              "hardware FPU's behaviour beyond QEMU's model of it (QEMU implements VFP arithmetic in software "
              "with IEEE semantics; flush-to-zero and default-NaN modes are off, as after reset), peripherals, "
              "the real sensor/valve I/O, or stack overflow (RAM is 4 MB here; see docs/target_report.md for "
              "the worst-case stack).", ""]
    return "\n".join(lines)

