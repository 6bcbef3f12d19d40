"""docs/target_report.md: the figures of this API, the previous API's beside them, chains, callees and notes."""

from __future__ import annotations

import hashlib

from codegen.generate import GENERATED, ROOT, TARGETS
from codegen.target.measure import ENTRIES, Result
from codegen.target.toolchain import ARM_FLAGS, FLOAT_EXTRA, toolchain_version

REPORT = ROOT / "docs" / "target_report.md"

# The previous API (state with the CasADi work area, one kernel per step), from the committed
# docs/target_report.md of commit 0380609 (generated/ sources digest 288a3028ad798de6), same
# toolchain and flags: (prefix, precision) -> text, state, step frame, step worst case,
# init frame, init worst case [B].
BEFORE_REF = "commit 0380609, generated/ sources digest `288a3028ad798de6`"
BEFORE: dict[tuple[str, str], tuple[int, int, int, int, int, int]] = {
    ("pt3sm", "double"): (127092, 3664, 760, 832, 120, 2924),
    ("ism3", "double"): (125160, 3656, 680, 712, 120, 2932),
    ("pt3sm", "float"): (67692, 1840, 368, 384, 80, 1584),
    ("ism3", "float"): (65904, 1832, 344, 360, 80, 1584),
}


def table(results: list[Result]) -> list[str]:
    """Markdown table of the figures of this API.

    Parameters
    ----------
    results : list of Result
        One per controller and precision (:func:`~codegen.target.measure.build_all`), one row each.

    Returns
    -------
    list of str
        Table rows; sizes, state, code and stack in bytes.
    """
    rows = ["| controller | precision | text [B] | data [B] | bss [B] | state [B] | step code [B] (+ library) "
            "| step frame [B] | step worst-case [B] | init code [B] (+ library) | init frame [B] "
            "| init worst-case [B] |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        s, i = r.stacks["step"], r.stacks["init"]
        rows.append(f"| {r.prefix} | {r.precision} | {r.size.text} | {r.size.data} | {r.size.bss} | "
                    f"{r.state_bytes} | {s.code} (+ {s.lib_code}) | {s.own} | {s.total} | "
                    f"{i.code} (+ {i.lib_code}) | {i.own} | {i.total} |")
    return rows


def _change(before: int, after: int) -> str:
    """``before -> after (+x %)`` of two figures [B]."""
    pct = f" ({(after - before) / before * 100:+.0f} %)" if before else ""
    return f"{before} -> {after}{pct}"


def comparison(results: list[Result]) -> list[str]:
    """Markdown table: the previous API's figures (:data:`BEFORE`) against these, side by side.

    Parameters
    ----------
    results : list of Result
        The figures after; a result without an entry in :data:`BEFORE` gets no row.

    Returns
    -------
    list of str
        Rows ``before -> after (change)`` of text, state and the step's and init's frames and worst cases [B].
    """
    rows = ["| controller | precision | text [B] | state [B] | step frame [B] | step worst-case [B] "
            "| init frame [B] | init worst-case [B] | state + step worst-case [B] |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        b = BEFORE.get((r.prefix, r.precision))
        if b is None:
            continue
        s, i = r.stacks["step"], r.stacks["init"]
        after = (r.size.text, r.state_bytes, s.own, s.total, i.own, i.total)
        cells = [_change(x, y) for x, y in zip(b, after, strict=True)]
        cells.append(_change(b[1] + b[3], r.state_bytes + s.total))
        rows.append(f"| {r.prefix} | {r.precision} | " + " | ".join(cells) + " |")
    return rows


def _accuracy_lines(acc: object | None) -> list[str]:
    """The closed-loop section: ``acc.lines()`` when a harness-layer caller gives it, else a pointer."""
    if acc is None:
        # codegen may not import the harness: the closed loop is `make float`'s.
        return ["## Single precision in closed loop", "",
                "Float against double in closed loop: `make float` (`python -m harness.precision`, the harness "
                "layer, which codegen does not import).", ""]
    return ["## Single precision in closed loop", "",
            "`python -m harness.precision` (`make float`): float controller (build/float, `codegen.single."
            "controller`, loaded through ctypes with float fields; inputs rounded to float) against the double "
            "one (harness.sil.CController), same truth plant (harness.simulate, CVODES).", "",
            "```", *acc.lines(), "```", ""]


def _sources_digest() -> str:
    """First 16 hex digits of the sha256 of every controller's .c, .h and _kernel.inc in generated/."""
    h = hashlib.sha256()
    for t in TARGETS:
        for suffix in (".c", ".h", "_kernel.inc"):
            h.update((GENERATED / f"{t.prefix}{suffix}").read_bytes())
    return h.hexdigest()[:16]


def pil_lines() -> list[str]:
    """The instruction counts of the last `make pil` (docs/pil_report.md), next to size and stack.

    Returns
    -------
    list of str
        A Markdown section with the counts table and the before/after one [instructions].
    """
    pil = ROOT / "docs" / "pil_report.md"
    if not pil.exists():
        return ["## Instructions per step", "", "_Run `make pil` (processor-in-the-loop on QEMU) for them._", ""]
    text = pil.read_text().splitlines()
    rows: list[str] = []
    # The counts table and the before/after one: each ends at the first line that is not a row.
    for start in ("| build | normal path", "| build | normal median before"):
        head = next((i for i, ln in enumerate(text) if ln.startswith(start)), None)
        if head is None:
            continue
        end = next((i for i in range(head, len(text)) if not text[i].startswith("|")), len(text))
        rows += [*text[head:end], ""]
    if not rows:
        return []
    return ["## Instructions per step (from `make pil`, docs/pil_report.md)", "",
            "Counted by QEMU (`-icount shift=0`) on the emulated Cortex-M4F: instructions, not cycles; the "
            "times are an estimate at one instruction per cycle, a lower bound. The second table is the previous "
            "API against this one.", "", *rows]


def report(results: list[Result], accuracy: object | None = None) -> str:
    """The docs/target_report.md text.

    Parameters
    ----------
    results : list of Result
        From :func:`~codegen.target.measure.build_all`.
    accuracy : harness.precision.Accuracy, optional
        The float against double closed loop, reported when a harness-layer caller gives it.

    Returns
    -------
    str
        Markdown.
    """
    lines = ["# Embedded target: ARM Cortex-M4F", "",
             "Generated by `python -m codegen.target` (codegen/target/); do not edit by hand.", "",
             f"generated/ sources digest (sha256 of the .c, .h, _kernel.inc): `{_sources_digest()}`.", "",
             f"Toolchain: `{toolchain_version()}`.", "",
             f"Flags: `{' '.join(ARM_FLAGS)}`; the float build adds `{' '.join(FLOAT_EXTRA)}`.", "",
             "Sources: double = `generated/<prefix>.c` (wrapper + its static CasADi kernels `<prefix>_cs_init`, "
             "`_cs_verdict`, `_cs_plan`, `_cs_full` from `<prefix>_kernel.inc`, one translation unit); "
             "float = `build/float/<prefix>.c` from `python -m codegen.single` (entry points `<prefix>_f32_*`).", "",
             "## Figures", "", *table(results), "",
             "text/data/bss: `arm-none-eabi-size` of the object (every entry point; `P_params_default` is const, "
             "in text). state: `sizeof(<prefix>_state)` on the target (the controller state `<prefix>_x`, the "
             "parameter pointer and the ready word; no CasADi work area any more: the kernels use stack locals), "
             "caller-owned RAM, so not in bss. Code of an entry point: the object's functions reachable from it "
             "(`arm-none-eabi-nm -S`; the step's verdict, plan and full kernels are inlined into it by GCC, "
             "the init kernel is not), and the library code it reaches (libgcc, newlib).", "",
             "Frame: the `-fstack-usage` figure of the entry point (all qualifiers `static`). Worst case: the "
             "largest sum of frames along a call chain from the entry point: own functions (the entry point and "
             "every static kernel function GCC did not inline) from the .su file, library callees (libgcc, newlib: "
             "no .su files) from their prologues in the linked image. The step's worst case covers both of its "
             "paths (verdict + plan, verdict + full): the call graph holds both.", "",
             "## This API against the previous one", "",
             f"Before: the previous API (`double x[NX]` plus the CasADi work area in the state, one kernel per "
             f"step), from the committed docs/target_report.md of {BEFORE_REF}, same toolchain and flags. After: "
             "this API (named state fields, parameters in a caller-owned struct, split step kernels, kernel "
             "scratch on the stack).", "",
             *comparison(results), "",
             "The state no longer holds the CasADi work area: it shrinks to the controller's 16 reals, the "
             "parameter pointer and the ready word. The kernels' scratch is stack locals now: the step's frame is "
             "smaller than before, the init's worst case larger (its kernel, which GCC does not inline, keeps its "
             "locals on the stack, where it used to borrow the state's work area). The last column, caller-owned "
             "RAM plus the step's worst-case stack, is what a sampling task needs per instance. The text grows: "
             "the step carries two kernels (plan and full) next to the verdict, and the wrapper validates the "
             "parameter struct.", "",
             *_accuracy_lines(accuracy), *pil_lines(),
             "## Worst-case call chains", ""]
    for r in results:
        for e in ENTRIES:
            s = r.stacks[e]
            chain = " -> ".join(f"{f} ({b})" for f, b in s.chain)
            lines.append(f"- {r.prefix} {r.precision} `{s.entry}`: {s.total} B = {chain}")
    lines += ["", "## Library functions reachable from the step", ""]
    for r in results:
        lines.append(f"- {r.prefix} {r.precision}: {', '.join(f'`{c}`' for c in r.callees) or 'none'}")
    lines += ["", "## Assumptions and notes", "",
              "- The Cortex-M4F FPU (fpv4-sp-d16) is single precision only: the double build runs every "
              "operation in libgcc's soft-float routines (`__aeabi_dmul`, ...), the float build in FPU "
              "instructions. This is why the float build is smaller and much faster.",
              "- No recursion, no indirect calls, no variable-sized frames: checked on the disassembly "
              "(the analysis raises otherwise).",
              "- Frames of library functions are summed over every stack-reserving instruction of the "
              "function (an upper bound when a function has several prologue paths).",
              "- Sample counter: the state counts samples (x.k, x.N_F) in integer values, exact in float "
              "below 2^24; it stops at K_CLAMP = 2^23 samples (2.3 h at 1 ms), so the t_F switch `k < N_F` "
              "is exact in both builds (the earlier floating time drifted 0.41 ms over 10 s in float).",
              "- Exception entry (8 words, 26 with lazy FPU state stacking) and interrupt nesting are "
              "not included; add them for the task's stack budget.",
              "- The figures are for the objects; a linked firmware adds the newlib/libgcc callees' code "
              "(`text` of the analysis image is larger).", ""]
    return "\n".join(lines)
