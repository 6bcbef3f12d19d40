"""The figures of one cross-compiled object (sizes, state, code and worst-case stack per entry point), and of all."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from codegen.build import run
from codegen.generate import GENERATED, TARGETS
from codegen.target.callgraph import frames_and_calls, reachable, worst_chain
from codegen.target.parse import Size, parse_nm_sizes, parse_nm_symbols, parse_size, parse_su, su_name
from codegen.target.toolchain import (
    ARM_CC,
    ARM_DIR,
    ARM_NM,
    ARM_OBJDUMP,
    ARM_SIZE,
    CPU_FLAGS,
    compile_object,
    state_size,
)

ENTRIES = ("step", "init")


@dataclass(frozen=True)
class Stack:
    """Worst-case stack of one entry point [bytes]: own frame plus the deepest callee chain."""

    entry: str
    own: int  # from the .su file
    total: int  # own + deepest chain below
    chain: tuple[tuple[str, int], ...]  # (function, frame) from the entry down
    code: int = 0  # bytes of the object's functions reachable from the entry (the entry included)
    lib_code: int = 0  # bytes of the library functions reachable from it (libgcc, newlib)
    own_functions: tuple[str, ...] = ()  # the object's functions reachable from the entry


@dataclass(frozen=True)
class Result:
    """One controller in one precision."""

    prefix: str
    precision: str
    obj: Path
    size: Size
    stacks: dict[str, Stack] = field(default_factory=dict)
    callees: tuple[str, ...] = ()  # library functions reachable from the step
    state_bytes: int = 0  # sizeof(<prefix>_state) on the target (caller-owned RAM)


def entry_symbol(prefix: str, precision: str, entry: str) -> str:
    """The exported name of an API function: ``pt3sm_step`` in double, ``pt3sm_f32_step`` in float.

    Parameters
    ----------
    prefix : str
        Controller prefix.
    precision : str
        "double" or "float".
    entry : str
        API name without the prefix ("step", "init", ...).

    Returns
    -------
    str
    """
    return f"{prefix}_{entry}" if precision == "double" else f"{prefix}_f32_{entry}"


def analyse(obj: Path, prefix: str, precision: str, src: Path | None = None) -> Result:
    """Size, code per entry point and worst-case stack of one cross-compiled object.

    Parameters
    ----------
    obj : Path
        The object (:func:`~codegen.target.toolchain.compile_object`; its .su file next to it).
    prefix : str
        Controller prefix.
    precision : str
        "double" or "float".
    src : Path, optional
        Directory of its sources, for ``sizeof(<prefix>_state)`` (:func:`~codegen.target.toolchain.state_size`);
        0 without.

    Returns
    -------
    Result
        Sizes [B], state [B] and the stack [B] and code [B] of ``<prefix>_step`` and ``<prefix>_init``.
    """
    size = parse_size(run([ARM_SIZE, obj]))
    state_bytes = state_size(src, prefix, precision, obj.parent) if src is not None else 0
    su = parse_su(obj.with_suffix(".su").read_text())
    obj_funcs = {n for n, (_, t) in parse_nm_symbols(run([ARM_NM, "-S", obj])).items() if t in "tT"}
    stacks: dict[str, Stack] = {}
    callees: set[str] = set()
    for entry in ENTRIES:
        name = entry_symbol(prefix, precision, entry)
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
        # GCC did not inline, e.g. pt3sm_cs_full or pt3sm_cs__f0.constprop.0.isra.0, named without
        # the clone numbers in the .su file); the prologue analysis for the library functions.
        for sym in frames:
            key = sym if sym in su else su_name(sym)
            if key in su:
                if su[key][1] != "static":
                    raise RuntimeError(f"{sym}: stack usage is {su[key][1]!r}, not static")
                frames[sym] = su[key][0]
        total, chain = worst_chain(name, frames, calls)
        sizes = parse_nm_sizes(run([ARM_NM, "-S", elf]))
        reach = reachable(name, calls)
        mine = {f for f in reach if f in obj_funcs}
        stacks[entry] = Stack(entry=name, own=own, total=total, chain=tuple(chain),
                              code=sum(sizes.get(f, 0) for f in mine),
                              lib_code=sum(sizes.get(f, 0) for f in reach - mine),
                              own_functions=tuple(sorted(mine)))
        if entry == "step":
            callees = reach - mine
    return Result(prefix=prefix, precision=precision, obj=obj, size=size, stacks=stacks,
                  callees=tuple(sorted(callees)), state_bytes=state_bytes)


def build_all(precisions: tuple[str, ...] = ("double", "float"), out: Path = ARM_DIR,
              prefixes: tuple[str, ...] | None = None) -> list[Result]:
    """Cross-compile and analyse the controllers in each precision.

    Parameters
    ----------
    precisions : tuple of str
        Any of "double" (generated/) and "float" (build/float/, :func:`codegen.single.emit`).
    out : Path
        Build directory; the objects go to ``out/<precision>/``.
    prefixes : tuple of str, optional
        Controllers to build (default: all of codegen.generate.TARGETS).

    Returns
    -------
    list of Result
        One per (precision, controller), precision-major; sizes, state, code and stack in bytes.
    """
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
            results.append(analyse(obj, t.prefix, precision, src))
    return results
