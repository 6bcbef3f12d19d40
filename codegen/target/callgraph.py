"""The call graph of a linked image: frames and callees from its disassembly, the worst chain, reachability."""

from __future__ import annotations

import re

_FUNC = re.compile(r"^[0-9a-f]+ <([^>]+)>:$")
# Plain and conditional branches: a tail call when the target is another function's start.
_BRANCH = re.compile(r"b(?:eq|ne|cs|cc|hs|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)?(?:\.w|\.n)?")
_INSN = re.compile(r"^\s*[0-9a-f]+:\s+(\S+)\s*(.*)$")  # objdump --no-show-raw-insn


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


def frames_and_calls(disasm: str) -> tuple[dict[str, int], dict[str, set[str]]]:
    """Per function of a linked ELF's disassembly: stack bytes its prologue reserves, and its callees.

    Every stack-reserving instruction of the function is summed (an upper bound when
    a function has several entry paths). Tail calls (``b.w`` to another function's
    start) count as calls.

    Parameters
    ----------
    disasm : str
        ``arm-none-eabi-objdump -d --no-show-raw-insn`` of the image.

    Returns
    -------
    frames : dict of str to int
        {function: bytes reserved by ``push``/``stmdb``, ``vpush``/``vstmdb`` and ``sub sp, #n``} [B].
    calls : dict of str to set of str
        {function: the functions it calls or tail-calls}.

    Raises
    ------
    RuntimeError
        On a variable-sized stack adjustment or an indirect call (no static bound).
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
    """Largest sum of frames over the call chains from ``entry`` (depth-first).

    Parameters
    ----------
    entry : str
        Root function.
    frames : dict of str to int
        Frame per function [B]; a function missing here counts 0.
    calls : dict of str to set of str
        Callees per function (:func:`frames_and_calls`).

    Returns
    -------
    total : int
        Worst-case stack of ``entry`` [B].
    chain : list of (str, int)
        (function, frame [B]) along the worst chain, from ``entry`` down.

    Raises
    ------
    RuntimeError
        On recursion (no static stack bound).
    """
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


def reachable(entry: str, calls: dict[str, set[str]]) -> set[str]:
    """Every function reachable from ``entry`` in the call graph, ``entry`` included.

    Parameters
    ----------
    entry : str
        Root function.
    calls : dict of str to set of str
        Callees per function (:func:`frames_and_calls`).

    Returns
    -------
    set of str
        Function names.
    """
    seen: set[str] = set()
    todo = [entry]
    while todo:
        f = todo.pop()
        if f not in seen:
            seen.add(f)
            todo.extend(calls.get(f, ()))
    return seen
