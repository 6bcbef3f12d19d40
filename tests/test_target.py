"""Cortex-M4F cross-compile (codegen.target): builds, and the size/stack figures are parsed and plausible."""

from __future__ import annotations

from pathlib import Path

import pytest

from codegen import target
from design import control_law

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
    nm = "00000000 00000088 B pt3sm_state_probe\n00000010 0000002a t pt3sm_cs_plan\n         U sqrt\n"
    assert target.parse_nm_sizes(nm) == {"pt3sm_state_probe": 0x88, "pt3sm_cs_plan": 0x2a}
    assert target.entry_symbol("pt3sm", "float", "step") == "pt3sm_f32_step"
    assert target.entry_symbol("ism3", "double", "init") == "ism3_init"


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
    assert target.reachable("g", calls) == {"g", "h"} and target.reachable("f", calls) == {"f", "g", "h"}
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
        assert r.size.text > 10_000, (prefix, precision)  # the kernels are really in there
        assert r.size.data == 0 and r.size.bss == 0  # no writable globals: state is caller-owned
        for entry in target.ENTRIES:
            st = r.stacks[entry]
            name = target.entry_symbol(prefix, precision, entry)
            assert st.entry == name and st.chain[0] == (name, st.own)
            assert 0 < st.own <= st.total < 8192
            assert sum(b for _, b in st.chain) == st.total
            # The entry's own code is in the object, and no larger than the object's text.
            assert name in st.own_functions and 1000 < st.code <= r.size.text
        # The init kernel is a separate static function: its frame counts in the init's worst case.
        assert r.stacks["init"].total > r.stacks["init"].own
    # The state is the controller's 13 reals and 3 uint32_t (k, N_F, mode; AAPCS: a double struct is
    # padded to 8), a parameter pointer (4 B on ARM) and the ready word: no work area (<= 256 B).
    n_int = len(control_law.STATE_INTEGERS)
    n_real = len(control_law.STATE_NAMES) - n_int
    assert results[("pt3sm", "double")].state_bytes == -(-(n_real * 8 + n_int * 4) // 8) * 8 + 4 + 4 == 128
    assert results[("pt3sm", "float")].state_bytes == n_real * 4 + n_int * 4 + 4 + 4 == 72
    assert all(r.state_bytes <= 256 for r in results.values())
    # The M4F FPU is single precision: double runs in libgcc soft-float, float in FPU instructions.
    pd, pf = results[("pt3sm", "double")], results[("pt3sm", "float")]
    assert any(c.startswith("__aeabi_d") for c in pd.callees)
    assert not any(c.startswith("__aeabi_d") for c in pf.callees)
    assert pf.size.text < pd.size.text
    text = target.report(list(results.values()))
    # Each row carries the figures measured above (arm-none-eabi-size's text, sizeof the state).
    for r in (pd, pf):
        assert f"| pt3sm | {r.precision} | {r.size.text} | 0 | 0 | {r.state_bytes} |" in text
