"""Cortex-M4F cross-compile (codegen.target): builds, and the size/stack figures are parsed and plausible."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from codegen import target
from codegen.generate import GENERATED

needs_arm = pytest.mark.skipif(not target.available(), reason="arm-none-eabi-gcc not installed "
                               "(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")


def test_parse_size_and_su() -> None:
    size = target.parse_size("   text\t   data\t    bss\t    dec\t    hex\tfilename\n  59936\t      4\t      8\t"
                             "  59948\t   ea2c\tpt3sm.o\n")
    assert size == target.Size(59936, 4, 8)
    su = target.parse_su("/x/pt3sm.c:61:10:pt3sm_init\t1872\tstatic\n/x/pt3sm.c:79:10:pt3sm_step\t448\tstatic\n")
    assert su == {"pt3sm_init": (1872, "static"), "pt3sm_step": (448, "static")}
    with pytest.raises(ValueError):
        target.parse_size("garbage")


def test_call_graph_analysis() -> None:
    disasm = """
00000100 <f>:
 100:	push	{r4, r5, r6, lr}
 102:	vpush	{d8-d9}
 106:	sub	sp, #24
 108:	bl	200 <g>
 10c:	b.w	300 <h>
00000200 <g>:
 200:	push	{r3, lr}
 202:	bne.w	300 <h>
 206:	b.n	208 <g+0x8>
00000300 <h>:
 300:	sub.w	sp, sp, #1024
 304:	bx	lr
"""
    frames, calls = target.frames_and_calls(disasm)
    assert frames == {"f": 16 + 16 + 24, "g": 8, "h": 1024}
    assert calls == {"f": {"g", "h"}, "g": {"h"}, "h": set()}
    total, chain = target.worst_chain("f", frames, calls)
    assert total == 56 + 8 + 1024 and [c[0] for c in chain] == ["f", "g", "h"]
    with pytest.raises(RuntimeError, match="recursion"):
        target.worst_chain("a", {"a": 4, "b": 4}, {"a": {"b"}, "b": {"a"}})
    with pytest.raises(RuntimeError, match="indirect"):
        target.frames_and_calls("00000100 <f>:\n 100:\tblx\tr3\n")


@needs_arm
def test_cross_compile_double_and_float(tmp_path: Path) -> None:
    # pt3sm only (ism3 is the same template and kernel style): keeps the test short.
    results = {(r.prefix, r.precision): r for r in target.build_all(out=tmp_path, prefixes=("pt3sm",))}
    assert set(results) == {("pt3sm", "double"), ("pt3sm", "float")}
    for (prefix, precision), r in results.items():
        assert r.size.text > 10_000, (prefix, precision)  # the kernel is really in there
        assert r.size.data == 0 and r.size.bss == 0  # no writable globals: state is caller-owned
        step = r.stacks["step"]
        assert 0 < step.own <= step.total < 4096
        assert step.chain[0] == (f"{prefix}_step", step.own)
        assert sum(b for _, b in step.chain) == step.total
    # The ARM layout of the state matches the generator's host figure (same sizes, same alignment).
    summary = (GENERATED / "SUMMARY.txt").read_text()
    m = re.search(r"sizeof\(pt3sm_state\) (\d+) B", summary)
    assert m and results[("pt3sm", "double")].state_bytes == int(m.group(1))
    assert results[("pt3sm", "float")].state_bytes < results[("pt3sm", "double")].state_bytes
    # The M4F FPU is single precision: double runs in libgcc soft-float, float in FPU instructions.
    pd, pf = results[("pt3sm", "double")], results[("pt3sm", "float")]
    assert any(c.startswith("__aeabi_d") for c in pd.callees)
    assert not any(c.startswith("__aeabi_d") for c in pf.callees)
    assert pf.size.text < pd.size.text
    text = target.report(list(results.values()))
    assert "| pt3sm | double |" in text and "| pt3sm | float |" in text
