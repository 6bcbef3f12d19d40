"""Embedded target: ``python -m codegen.target`` cross-compiles the controllers for ARM Cortex-M4F.

Each controller (``generated/<prefix>.c``, the wrapper with its kernel) is compiled
with ``arm-none-eabi-gcc`` and :data:`ARM_FLAGS`, in double (generated/) and in
float (build/float/, :mod:`codegen.single`), into ``build/arm/<precision>/``.
Reported per object: text/data/bss (``arm-none-eabi-size``) and the worst-case
stack of ``<prefix>_step`` and ``<prefix>_init``.

Stack: the frames of the object's own functions are the ``-fstack-usage`` figures
(the entry point, and the CasADi kernel function when GCC does not inline it, as
happens for the 3000-op init). The library callees (libgcc's soft-double
``__aeabi_*``, newlib's ``sqrt``, ``fmax``, ...) have no .su file, so the object is
linked against newlib/libgcc (``-nostartfiles``, the step as entry point,
``--gc-sections``) and every function reachable from the step gets its frame from
its prologue (``push``/``stmdb``, ``vpush``/``vstmdb``, ``sub sp``). The worst case
is the largest sum of frames along a call chain. Assumptions, checked where
possible: no recursion (a cycle raises), no indirect calls (``blx rN`` raises), no
variable-length stack (``sub sp, rN`` raises), interrupts not counted.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from codegen.build import BUILD, header_sizes, run
from codegen.generate import GENERATED, ROOT, TARGETS
from design.cli import Parser

ARM_CC = "arm-none-eabi-gcc"
ARM_SIZE = "arm-none-eabi-size"
ARM_OBJDUMP = "arm-none-eabi-objdump"
CPU_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
ARM_FLAGS = (*CPU_FLAGS, "-O2", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
             "-ffunction-sections", "-fdata-sections", "-fstack-usage")
FLOAT_EXTRA = ("-Wdouble-promotion", "-Wfloat-conversion")
ARM_DIR = BUILD / "arm"
REPORT = ROOT / "docs" / "target_report.md"
ENTRIES = ("step", "init")


@dataclass(frozen=True)
class Size:
    """Section sizes of one object [bytes]."""

    text: int
    data: int
    bss: int


@dataclass(frozen=True)
class Stack:
    """Worst-case stack of one entry point [bytes]: own frame plus the deepest callee chain."""

    entry: str
    own: int  # from the .su file
    total: int  # own + deepest chain below
    chain: tuple[tuple[str, int], ...]  # (function, frame) from the entry down


@dataclass(frozen=True)
class Result:
    """One controller in one precision."""

    prefix: str
    precision: str
    obj: Path
    size: Size
    stacks: dict[str, Stack] = field(default_factory=dict)
    callees: tuple[str, ...] = ()  # library functions the step calls
    state_bytes: int = 0  # sizeof(<prefix>_state) on the target (caller-owned RAM)


def available() -> bool:
    """True when the ARM toolchain is on PATH."""
    return all(shutil.which(t) for t in (ARM_CC, ARM_SIZE, ARM_OBJDUMP))


def parse_size(text: str) -> Size:
    """The first data row of ``arm-none-eabi-size`` (Berkeley format)."""
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 3 and all(p.isdigit() for p in parts[:3]):
            return Size(int(parts[0]), int(parts[1]), int(parts[2]))
    raise ValueError(f"no size row in:\n{text}")


def parse_su(text: str) -> dict[str, tuple[int, str]]:
    """``file:line:col:function<TAB>bytes<TAB>qualifier`` lines -> {function: (bytes, qualifier)}."""
    out: dict[str, tuple[int, str]] = {}
    for line in text.splitlines():
        if not line.strip():
            continue
        loc, nbytes, qual = line.rsplit("\t", 2)
        out[loc.rsplit(":", 1)[-1]] = (int(nbytes), qual.strip())
    return out


def _reg_count(regs: str) -> tuple[int, int]:
    """(core registers, bytes) of a register list such as ``r4, r5, r6, lr`` or ``d8-d11``."""
    n_bytes = 0
    n = 0
    for item in regs.split(","):
        item = item.strip()
        m = re.fullmatch(r"([rsd])(\d+)-[rsd](\d+)", item)
        if m:
            k = int(m.group(3)) - int(m.group(2)) + 1
            kind = m.group(1)
        else:
            k = 1
            kind = "d" if item.startswith("d") else "s" if re.fullmatch(r"s\d+", item) else "r"
        n += k
        n_bytes += k * (8 if kind == "d" else 4)
    return n, n_bytes


_FUNC = re.compile(r"^[0-9a-f]+ <([^>]+)>:$")
# Plain and conditional branches: a tail call when the target is another function's start.
_BRANCH = re.compile(r"b(?:eq|ne|cs|cc|hs|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)?(?:\.w|\.n)?")
_INSN = re.compile(r"^\s*[0-9a-f]+:\s+(\S+)\s*(.*)$")  # objdump --no-show-raw-insn


def frames_and_calls(disasm: str) -> tuple[dict[str, int], dict[str, set[str]]]:
    """Per function of a linked ELF's disassembly: stack bytes its prologue reserves, and its callees.

    Every stack-reserving instruction of the function is summed (an upper bound when
    a function has several entry paths). Tail calls (``b.w`` to another function's
    start) count as calls.
    """
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    cur: str | None = None
    for line in disasm.splitlines():
        m = _FUNC.match(line)
        if m:
            cur = m.group(1)
            frames[cur] = 0
            calls[cur] = set()
            continue
        if cur is None:
            continue
        m = _INSN.match(line)
        if not m:
            continue
        op, args = m.group(1), re.split(r"\s[;@]\s", m.group(2))[0].strip()  # drop "@ ..." comments
        if op in ("push", "push.w", "vpush", "vpush.w") or (
                op.startswith(("stmdb", "stmfd", "vstmdb")) and args.startswith("sp!")):
            regs = re.search(r"\{([^}]*)\}", args)
            if regs:
                frames[cur] += _reg_count(regs.group(1))[1]
        elif re.fullmatch(r"subw?(\.w)?|subs", op) and re.match(r"sp,\s*(sp,\s*)?#", args):
            frames[cur] += int(re.search(r"#(\d+)", args).group(1))
        elif op.startswith("sub") and re.match(r"sp,\s*(sp,\s*)?r\d+", args):
            raise RuntimeError(f"{cur}: variable-sized stack adjustment `{op} {args}`")
        elif op.startswith("blx") and re.match(r"r\d+|ip|lr", args):
            raise RuntimeError(f"{cur}: indirect call `{op} {args}`: the call graph is not static")
        elif op in ("bl", "blx") or _BRANCH.fullmatch(op):
            t = re.search(r"<([^>+]+)(\+0x[0-9a-f]+)?>", args)
            if t and not t.group(2) and t.group(1) != cur:
                calls[cur].add(t.group(1))
    return frames, calls


def worst_chain(entry: str, frames: dict[str, int], calls: dict[str, set[str]]) -> tuple[int, list[tuple[str, int]]]:
    """Largest sum of frames over call chains from ``entry`` (depth-first; raises on recursion)."""
    memo: dict[str, tuple[int, list[tuple[str, int]]]] = {}

    def visit(f: str, path: tuple[str, ...]) -> tuple[int, list[tuple[str, int]]]:
        if f in path:
            raise RuntimeError(f"recursion: {' -> '.join((*path, f))}; no static stack bound")
        if f in memo:
            return memo[f]
        best: tuple[int, list[tuple[str, int]]] = (0, [])
        for g in sorted(calls.get(f, ())):
            sub = visit(g, (*path, f))
            if sub[0] > best[0]:
                best = sub
        res = (frames.get(f, 0) + best[0], [(f, frames.get(f, 0)), *best[1]])
        memo[f] = res
        return res

    return visit(entry, ())


def _su_name(sym: str) -> str:
    """The .su spelling of a GCC clone symbol: ``f.constprop.0.isra.0`` -> ``f.constprop.isra``."""
    return re.sub(r"\.\d+", "", sym)


def compile_object(src: Path, prefix: str, out: Path, precision: str) -> Path:
    """Cross-compile ``src/<prefix>.c`` to ``out/<prefix>.o`` (and its .su)."""
    out.mkdir(parents=True, exist_ok=True)
    extra = FLOAT_EXTRA if precision == "float" else ()
    obj = out / f"{prefix}.o"
    run([ARM_CC, *ARM_FLAGS, *extra, f"-I{src}", "-c", src / f"{prefix}.c", "-o", obj])
    return obj


def state_size(header: Path, prefix: str, precision: str) -> int:
    """sizeof(<prefix>_state) on ARM EABI from the header's sizes: real x[NX], real w[SZ_W], long long iw[SZ_IW]."""
    sz = header_sizes(header, prefix)
    real = 8 if precision == "double" else 4
    off = (sz["NX"] + sz["SZ_W"]) * real
    off = (off + 7) // 8 * 8  # long long is 8-byte aligned on AAPCS
    return off + 8 * sz["SZ_IW"]


def analyse(obj: Path, prefix: str, precision: str, header: Path | None = None) -> Result:
    """Size and worst-case stack of one cross-compiled object (``header``: its API header, for the state size)."""
    size = parse_size(run([ARM_SIZE, obj]))
    state_bytes = state_size(header, prefix, precision) if header is not None else 0
    su = parse_su(obj.with_suffix(".su").read_text())
    stacks: dict[str, Stack] = {}
    callees: set[str] = set()
    for entry in ENTRIES:
        name = f"{prefix}_{entry}"
        if name not in su:
            raise RuntimeError(f"{obj.with_suffix('.su')}: no stack figure for {name}")
        own, qual = su[name]
        if qual != "static":
            raise RuntimeError(f"{name}: stack usage is {qual!r}, not static: no compile-time bound")
        elf = obj.with_name(f"{prefix}_{entry}.elf")
        # Link only to resolve library callees; the entry point keeps exactly the reachable code.
        run([ARM_CC, *CPU_FLAGS, "-nostartfiles", "-Wl,--gc-sections", f"-Wl,-e,{name}", "-o", elf, obj,
             "-lm", "-lc", "-lgcc"])
        frames, calls = frames_and_calls(run([ARM_OBJDUMP, "-d", "--no-show-raw-insn", elf]))
        # The compiler's figures for our own functions (the entry point and any kernel function
        # GCC did not inline, e.g. pt3sm_cs__f0.constprop.0.isra.0, named without the clone
        # numbers in the .su file); the prologue analysis for the library functions.
        for sym in frames:
            key = sym if sym in su else _su_name(sym)
            if key in su:
                if su[key][1] != "static":
                    raise RuntimeError(f"{sym}: stack usage is {su[key][1]!r}, not static")
                frames[sym] = su[key][0]
        total, chain = worst_chain(name, frames, calls)
        stacks[entry] = Stack(entry=name, own=own, total=total, chain=tuple(chain))
        if entry == "step":
            callees = set(calls[name])
    return Result(prefix=prefix, precision=precision, obj=obj, size=size, stacks=stacks,
                  callees=tuple(sorted(callees)), state_bytes=state_bytes)


def build_all(precisions: tuple[str, ...] = ("double", "float"), out: Path = ARM_DIR,
              prefixes: tuple[str, ...] | None = None) -> list[Result]:
    """Cross-compile and analyse the controllers (default: all of codegen.generate.TARGETS) in each precision."""
    results = []
    for precision in precisions:
        if precision == "double":
            src = GENERATED
        elif precision == "float":
            from codegen import single

            src = single.emit().src
        else:
            raise ValueError(f"precision = {precision!r}: allowed values are 'double', 'float'")
        for t in TARGETS:
            if prefixes is not None and t.prefix not in prefixes:
                continue
            obj = compile_object(src, t.prefix, out / precision, precision)
            results.append(analyse(obj, t.prefix, precision, src / f"{t.prefix}.h"))
    return results


def table(results: list[Result]) -> list[str]:
    """Markdown table of the figures."""
    rows = ["| controller | precision | text [B] | data [B] | bss [B] | state [B] | step frame [B] "
            "| step worst-case [B] | init frame [B] | init worst-case [B] |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        s, i = r.stacks["step"], r.stacks["init"]
        rows.append(f"| {r.prefix} | {r.precision} | {r.size.text} | {r.size.data} | {r.size.bss} | "
                    f"{r.state_bytes} | {s.own} | {s.total} | {i.own} | {i.total} |")
    return rows


def _toolchain_version() -> str:
    return subprocess.run([ARM_CC, "--version"], capture_output=True, text=True, check=True).stdout.splitlines()[0]


def _accuracy_lines(acc: object | None) -> list[str]:
    if acc is None:
        return []
    return ["## Single precision in closed loop", "",
            "`python -m codegen.single --compare` (codegen/single.py): float controller (build/float, loaded "
            "through ctypes with float fields; inputs rounded to float) against the double one "
            "(harness.sil.CController), same truth plant (harness.simulate, CVODES).", "",
            "```", *acc.lines(), "```", ""]


def _sources_digest() -> str:
    h = hashlib.sha256()
    for t in TARGETS:
        for suffix in (".c", ".h", "_kernel.inc"):
            h.update((GENERATED / f"{t.prefix}{suffix}").read_bytes())
    return h.hexdigest()[:16]


def pil_lines() -> list[str]:
    """The instruction counts of the last `make pil` (docs/pil_report.md), next to size and stack."""
    pil = ROOT / "docs" / "pil_report.md"
    if not pil.exists():
        return ["## Instructions per step", "", "_Run `make pil` (processor-in-the-loop on QEMU) for them._", ""]
    text = pil.read_text().splitlines()
    head = next((i for i, ln in enumerate(text) if ln.startswith("| build | normal path")), None)
    if head is None:
        return []
    end = next((i for i in range(head, len(text)) if not text[i].startswith("|")), len(text))
    rows = text[head:end]  # the table only: it ends at the first line that is not a row
    return ["## Instructions per step (from `make pil`, docs/pil_report.md)", "",
            "Counted by QEMU (`-icount shift=0`) on the emulated Cortex-M4F: instructions, not cycles; the "
            "times are an estimate at one instruction per cycle, a lower bound.", "", *rows, ""]


def report(results: list[Result], accuracy: object | None = None) -> str:
    """The docs/target_report.md text (``accuracy``: a codegen.single.Accuracy, optional)."""
    lines = ["# Embedded target: ARM Cortex-M4F", "",
             "Generated by `python -m codegen.target` (codegen/target.py); do not edit by hand.", "",
             f"generated/ sources digest (sha256 of the .c, .h, _kernel.inc): `{_sources_digest()}`.", "",
             f"Toolchain: `{_toolchain_version()}`.", "",
             f"Flags: `{' '.join(ARM_FLAGS)}`; the float build adds `{' '.join(FLOAT_EXTRA)}`.", "",
             "Sources: double = `generated/<prefix>.c` (wrapper + CasADi kernel, one translation unit); "
             "float = `build/float/<prefix>.c` from `python -m codegen.single`.", "",
             "## Figures", "", *table(results), "",
             "text/data/bss: `arm-none-eabi-size` of the object (both entry points, `init` and `step`). "
             "state: `sizeof(<prefix>_state)` on the target (controller state + CasADi work area), caller-owned "
             "RAM, so not in bss.", "",
             "Frame: the `-fstack-usage` figure of the entry point (all qualifiers `static`). Worst case: the "
             "largest sum of frames along a call chain from the entry point: own functions (the CasADi kernel "
             "function when GCC does not inline it) from the .su file, library callees (libgcc, newlib: no .su "
             "files) from their prologues in the linked image.", "",
             *_accuracy_lines(accuracy), *pil_lines(),
             "## Worst-case call chains", ""]
    for r in results:
        for e in ENTRIES:
            s = r.stacks[e]
            chain = " -> ".join(f"{f} ({b})" for f, b in s.chain)
            lines.append(f"- {r.prefix} {r.precision} `{s.entry}`: {s.total} B = {chain}")
    lines += ["", "## Library functions called by the step", ""]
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
              "- Sample counter: the state counts samples (x[K], x[N_F]) in integer values, exact in float "
              "below 2^24; it stops at K_CLAMP = 2^23 samples (2.3 h at 1 ms), so the t_F switch `k < N_F` "
              "is exact in both builds (the earlier floating time drifted 0.41 ms over 10 s in float).",
              "- Exception entry (8 words, 26 with lazy FPU state stacking) and interrupt nesting are "
              "not included; add them for the task's stack budget.",
              "- The figures are for the objects; a linked firmware adds the newlib/libgcc callees' code "
              "(`text` of the analysis image is larger).", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m codegen.target", description=__doc__.splitlines()[0])
    ap.add_argument("--precision", choices=("double", "float", "both"), default="both")
    ap.add_argument("--no-report", action="store_true", help="print only; do not write docs/target_report.md")
    ap.add_argument("--no-accuracy", action="store_true", help="skip the float vs double closed loop in the report")
    ap.add_argument("--duration", type=float, default=6.0, help="closed-loop duration [s] of the accuracy run")
    a = ap.parse_args(argv)
    if not available():
        print(f"error: {ARM_CC} not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)",
              file=sys.stderr)
        return 1
    precisions = ("double", "float") if a.precision == "both" else (a.precision,)
    results = build_all(precisions)
    print("\n".join(table(results)))
    for r in results:
        print(f"{r.prefix} {r.precision} step calls: {', '.join(r.callees) or 'none'}")
    if not a.no_report:
        acc = None
        if "float" in precisions and not a.no_accuracy:
            from codegen import single

            acc = single.compare(a.duration)
            print("\n".join(acc.lines()))
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(report(results, acc))
        print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
