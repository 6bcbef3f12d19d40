"""Embedded target: ``python -m codegen.target`` cross-compiles the controllers for ARM Cortex-M4F.

Each controller (``generated/<prefix>.c``, the wrapper with its kernel) is compiled
with ``arm-none-eabi-gcc`` and :data:`ARM_FLAGS`, in double (generated/) and in
float (build/float/, :mod:`codegen.single`), into ``build/arm/<precision>/``.
Reported per object: text/data/bss (``arm-none-eabi-size``), ``sizeof(<prefix>_state)``
on the target, and per entry point (``<prefix>_step``, ``<prefix>_init``) the code it
reaches and its worst-case stack.

Code of an entry point: the sizes (``arm-none-eabi-nm -S``) of the object's functions
reachable from it in the call graph below (the step reaches the static verdict, plan
and full kernels where GCC did not inline them), and separately the library code it
reaches.

Stack: the frames of the object's own functions are the ``-fstack-usage`` figures
(the entry point, and every static kernel function GCC did not inline: the step calls
``<prefix>_cs_verdict``, then ``<prefix>_cs_plan`` or ``<prefix>_cs_full``). The library callees (libgcc's soft-double
``__aeabi_*``, newlib's ``sqrt``, ``fmax``, ...) have no .su file, so the object is
linked against newlib/libgcc (``-nostartfiles``, the step as entry point,
``--gc-sections``) and every function reachable from the step gets its frame from
its prologue (``push``/``stmdb``, ``vpush``/``vstmdb``, ``sub sp``). The worst case
is the largest sum of frames along a call chain. Assumptions, checked where
possible: no recursion (a cycle raises), no indirect calls (``blx rN`` raises), no
variable-length stack (``sub sp, rN`` raises), interrupts not counted. The
worst case of the step is the larger of its two kernel paths, so it covers both.

Modules: :mod:`~codegen.target.toolchain` (the cross compiler and its flags),
:mod:`~codegen.target.parse` (``size``, ``.su`` and ``nm`` output),
:mod:`~codegen.target.callgraph` (frames and callees from the disassembly, the worst chain),
:mod:`~codegen.target.measure` (one object's figures, every controller),
:mod:`~codegen.target.report` (docs/target_report.md) and :mod:`~codegen.target.cli`.
"""

from codegen.target.callgraph import frames_and_calls, reachable, worst_chain
from codegen.target.cli import main
from codegen.target.measure import ENTRIES, Result, Stack, analyse, build_all, entry_symbol
from codegen.target.parse import Size, parse_nm_sizes, parse_nm_symbols, parse_size, parse_su
from codegen.target.report import REPORT, pil_lines, report, table
from codegen.target.toolchain import (
    ARM_CC,
    ARM_DIR,
    ARM_FLAGS,
    ARM_NM,
    ARM_OBJDUMP,
    ARM_SIZE,
    CPU_FLAGS,
    FLOAT_EXTRA,
    available,
    compile_object,
    state_size,
    toolchain_version,
)

__all__ = [
    # toolchain: the cross compiler
    "ARM_CC", "ARM_SIZE", "ARM_OBJDUMP", "ARM_NM", "CPU_FLAGS", "ARM_FLAGS", "FLOAT_EXTRA", "ARM_DIR",
    "available", "toolchain_version", "compile_object", "state_size",
    # parse, callgraph: the tools' output
    "Size", "parse_size", "parse_su", "parse_nm_symbols", "parse_nm_sizes",
    "frames_and_calls", "worst_chain", "reachable",
    # measure: one object's figures, all of them
    "ENTRIES", "Stack", "Result", "entry_symbol", "analyse", "build_all",
    # report, cli
    "REPORT", "table", "pil_lines", "report", "main",
]
