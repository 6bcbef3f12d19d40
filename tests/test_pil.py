"""Processor-in-the-loop (codegen.pil, harness.pil): the shipped step on QEMU's Cortex-M4F, in lockstep.

Short versions of ``make pil``: 300 samples of lockstep in double and float, a 200-sample
closed loop through the emulated target, instruction counts on a few samples. Skipped,
naming the tool, where qemu-system-arm, arm-none-eabi-gcc or gcc is missing.
"""

from __future__ import annotations

import numpy as np
import pytest

from codegen import pil
from design import control_law
from design import params as params_mod
from design.params import Params
from harness import pil as hpil


@pytest.fixture(scope="module")
def tools() -> None:
    missing = pil.missing_tools()
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (apt-get install qemu-system-arm gcc-arm-none-eabi "
                    "libnewlib-arm-none-eabi gcc)")


@pytest.fixture(scope="module")
def params() -> Params:
    return params_mod.load()


@pytest.fixture(scope="module")
def images(tools: None) -> dict[tuple, pil.Image]:
    # Four compiles of the 130 kB kernel, two at a time; cached in build/pil/ by digest.
    specs = [("pt3sm", prec, side, "off") for prec in pil.PRECISIONS for side in ("target", "host")]
    return pil.build_images(specs)


@pytest.fixture(scope="module")
def trajectory(tools: None, params: Params) -> hpil.Trajectory:
    return hpil.record(params, 0.3)


def test_record_format_is_exact_and_fixed_length() -> None:
    meas = np.array([3.5e5, np.nan, -np.inf, 1e-310, -0.0])
    ref = np.array([0.04, 5e-324, 1.7976931348623157e308, -1.0])
    for prec, width in (("double", 16), ("float", 8)):
        rec = pil.step_record(meas, ref, prec, reps=7)
        assert len(rec) == 1 + 1 + 8 + pil.NIN * (1 + width) + 1  # driver.c's IN_LEN
        assert rec.startswith("S 00000007 ") and rec.endswith("\n")
        assert len(pil.init_record(2.0, meas, ref, prec)) == len(rec)
        fields = rec.split()[2:]
        if prec == "double":
            back = np.array([int(f, 16) for f in fields[:9]], dtype=np.uint64).view(np.float64)
            np.testing.assert_array_equal(back, np.concatenate([meas, ref]))  # NaN, Inf, denormal, -0 kept
            assert fields[1] == "7ff8000000000000" and fields[4] == "8000000000000000"
        else:
            assert fields[1] == "7fc00000" and fields[3] == "00000000"  # 1e-310 rounds to +0 in float
    with pytest.raises(ValueError, match="reps"):
        pil.step_record(meas, ref, "double", reps=0)


def test_parse_output_round_trip() -> None:
    x = np.arange(pil.NX, dtype=np.float64)
    out = np.concatenate([[1.5], np.full(pil.NDIAG, -2.0)])
    hexs = lambda v: " ".join(f"{int(b):016x}" for b in np.asarray(v).view(np.uint64))  # noqa: E731
    text = (f"C 0000c350\nI 00000d65 00000000 {hexs(x)}\n"
            f"S 00000226 00000003 00001804 {hexs(out)} {hexs(x + 1)}\nQ\n")
    o = pil.parse_output(text, "double")
    assert o.calib_ticks == 50000 and o.init_ticks == 0xd65 and o.init_status == 0
    assert o.ticks.tolist() == [0x226] and o.base.tolist() == [3] and o.status.tolist() == [0x1804]
    assert o.u.tolist() == [1.5]
    np.testing.assert_array_equal(o.values(o.x[0]), x + 1)
    assert pil.status_names(0x1804) == "NOMINAL_OFF+FALLBACK+RECOVERY"
    with pytest.raises(ValueError, match="unknown record"):
        pil.parse_output("Z 1\n", "double")


@pytest.mark.parametrize("precision", pil.PRECISIONS)
def test_lockstep_bit_for_bit(images: dict, trajectory: hpil.Trajectory, precision: str) -> None:
    diff, tgt, host = hpil.lockstep(images, trajectory, "pt3sm", precision)
    assert diff.samples == trajectory.n == 300
    assert diff.identical, diff.line()
    assert (tgt.status & control_law.STATUS_FALLBACK == 0).all()  # the normal law ran
    if precision == "double":
        # The host driver reproduces the SIL library the trajectory was recorded with.
        np.testing.assert_array_equal(host.u, trajectory.u_sil)
    # SysTick really counted on the target, and the host build has no timer.
    assert (tgt.ticks > 0).all() and (host.ticks == 0).all()


@pytest.mark.parametrize("precision", pil.PRECISIONS)
def test_closed_loop_through_the_target_matches_sil(images: dict, params: Params, precision: str) -> None:
    # Double against harness.sil.CController, float against codegen.single.controller.
    n = 200 if precision == "double" else 100
    loop = hpil.closed_loop(params, images[("pt3sm", precision, "target", "off")], n / 1000)
    assert loop.samples == n
    assert loop.identical and loop.max_dy == 0.0 and loop.max_du == 0.0, loop


def test_images_link_the_precision_s_symbols(images: dict) -> None:
    """The float image calls pt3sm_f32_*, the double one pt3sm_*: the header's macros, same driver source."""
    from codegen import build, target

    for prec in pil.PRECISIONS:
        syms = build.run([target.ARM_NM, images[("pt3sm", prec, "target", "off")].path]).split()
        have = {n for n in ("pt3sm_step", "pt3sm_init", "pt3sm_f32_step", "pt3sm_f32_init", "pt3sm_params_default",
                            "pt3sm_f32_params_default") if n in syms}
        if prec == "double":
            assert have == {"pt3sm_step", "pt3sm_init", "pt3sm_params_default"}
        else:
            assert have == {"pt3sm_f32_step", "pt3sm_f32_init", "pt3sm_f32_params_default"}


def test_instruction_counts(images: dict, trajectory: hpil.Trajectory) -> None:
    short = hpil.Trajectory("short", trajectory.t_F, trajectory.meas[:30], trajectory.ref[:30],
                           trajectory.u_sil[:30], trajectory.y[:30], trajectory.status[:30])
    c = {prec: hpil.count(images[("pt3sm", prec, "target", "off")], short, reps=8) for prec in pil.PRECISIONS}
    for prec, counts in c.items():
        assert counts.per_tick == 40.0, prec  # 25 MHz SysTick at 1 instruction per ns (icount shift=0)
        assert (counts.insns > 500).all(), prec
        # Past the first samples from rest (zeros take libgcc's short cuts) the cost hardly varies.
        assert np.ptp(counts.insns[2:]) < 0.1 * np.median(counts.insns), prec
    # Double runs in libgcc soft-float on the single-precision FPU: an order of magnitude more instructions.
    assert np.median(c["double"].insns) > 5 * np.median(c["float"].insns)


def test_driver_rejects_a_malformed_record(images: dict) -> None:
    bad = pil.step_record(np.zeros(5), np.zeros(4), "double").replace(" 0", " g", 1)
    with pytest.raises(RuntimeError, match="malformed record"):
        pil.run_batch(images[("pt3sm", "double", "target", "off")], bad, timeout=30)
