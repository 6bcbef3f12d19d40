"""The libFuzzer harness (tests/fuzz/libfuzzer.c), short: CI's share of ``make fuzz``.

A fixed-seed run from the seed corpus must end with no finding after many real controller steps;
the harness built with a deliberately impossible output rule (``-DFUZZ_SELFTEST=1``) must report a
finding, so a broken harness cannot pass silently; and the inputs whose finite gains once made the
state non-finite without a FAULT bit are replayed. Needs clang with its libFuzzer and sanitizer
runtime (libclang-rt-14-dev): without them the tests skip, and fail under ``REQUIRE_TOOLS=1``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fuzz import run_libfuzzer as lf

SHORT_RUNS = 3000  # ~2e6 steps from the seed corpus: ~20 s of fuzzing on one core
MIN_STEPS = 200_000  # per controller: the run really stepped both
NOMINAL = 4096  # steps of a long burst program (the harness's MAX_STEPS)


@pytest.fixture(scope="module")
def toolchain() -> None:
    if problem := lf.toolchain_problem():
        pytest.skip(problem)


@pytest.fixture(scope="module")
def harness(toolchain: None) -> Path:
    return lf.build()


def test_short_run_has_no_finding(harness: Path, tmp_path: Path) -> None:
    res = lf.run(harness, tmp_path / "corpus", tmp_path / "crashes", runs=SHORT_RUNS, seed=1,
                 seed_dir=lf.write_seeds(tmp_path / "seeds"), log=tmp_path / "fuzz.log")
    assert res.findings == 0, (res.violation, res.sanitizer, res.artifacts, res.log[-3000:])
    assert res.runs >= SHORT_RUNS
    assert res.cov and res.ft, res.log[-2000:]
    for ctl in ("pt3sm", "ism3"):
        assert res.steps[ctl] >= MIN_STEPS, res.steps
        assert res.counts[ctl]["law"] >= MIN_STEPS // 2, res.counts  # the law's own path, not only fallbacks
        assert res.counts[ctl]["fault"] > 0 and res.counts[ctl]["sets_ok"] > 0, res.counts


def test_seeds_reach_the_law(harness: Path, tmp_path: Path) -> None:
    seeds = lf.write_seeds(tmp_path / "seeds")
    res = lf.replay(harness, sorted(seeds.iterdir()))
    assert res.findings == 0, res.log[-3000:]
    for ctl in ("pt3sm", "ism3"):
        assert res.counts[ctl]["law"] >= NOMINAL, res.counts  # the nominal seed runs the law every step


def test_selftest_reports_a_finding(toolchain: None, tmp_path: Path) -> None:
    exe = lf.build(selftest=True)
    res = lf.run(exe, tmp_path / "corpus", tmp_path / "crashes", runs=1000, seed=1,
                 seed_dir=lf.write_seeds(tmp_path / "seeds"))
    assert res.returncode != 0 and res.findings >= 1, res.log[-3000:]
    assert res.violation is not None and res.violation[1] == "selftest", res.log[-3000:]
    assert res.artifacts and all(p.exists() for p in res.artifacts)


def _diverging_inputs() -> dict[str, bytes]:
    """Finite parameters that pass the range checks but make the loop diverge (found by this harness)."""
    pt3sm_h, ism3_h = lf.GENERATED / "pt3sm.h", lf.GENERATED / "ism3.h"
    huge = bytes([lf.MUT_SPECIAL | 11])  # the harness's special value -1e300
    return {
        # The ESO's first gain at ~10x: the estimator is unstable and overflows after ~400 steps.
        "pt3sm-L_eso0x10": lf.program(False, lf.init_op(overwrites=[(lf.param_index(pt3sm_h, "pt3sm", "L_eso"),
                                                                     lf.scaled(10.0))]), lf.burst(256, long=True)),
        "ism3-L_eso0x10": lf.program(True, lf.init_op(overwrites=[(lf.param_index(ism3_h, "ism3", "L_eso"),
                                                                   lf.scaled(10.0))]), lf.burst(256, long=True)),
        # GS[2] = -1e300: init's plan overflows to NaN.
        "ism3-GS2-huge": lf.program(True, lf.init_op(overwrites=[(lf.param_index(ism3_h, "ism3", "GS", 2), huge)]),
                                    lf.burst(10)),
    }


@pytest.mark.parametrize("name", sorted(_diverging_inputs()))
def test_diverging_parameters_fault(harness: Path, tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(_diverging_inputs()[name])
    res = lf.replay(harness, [path])
    assert res.findings == 0, (res.violation, res.log[-2000:])
