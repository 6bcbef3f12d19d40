"""Code-generation report (harness.codegen_report): every section is there and the HTML renders."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import harness.sil
from codegen import generate
from codegen.__main__ import stale_diff
from design import control_law, params
from design.params import Params
from harness import codegen_report as report
from harness import simulate as sim
from tests.test_sil import RTOL as SIL_RTOL

SIL_HEADING = "## Lockstep and software-in-the-loop"
SIL_COLUMNS = ("| controller | samples | max abs(u_C - u_sym) [V] | max rel. diff. of diagnostics | closed loop 2 s: "
               "max abs(y_C - y_sym) [m] |")


@pytest.fixture(scope="module")
def p() -> Params:
    return params.load()


def test_report_sections_and_html(tmp_path: Path, p: Params) -> None:
    text = report.render(p, with_sil=False)
    for heading in ("## Generated functions", "## Parameter values", "## Relative-degree certificate",
                    SIL_HEADING, "## Benchmarks", "## Figures and other reports"):
        assert heading in text
    for t in generate.TARGETS:
        # Op counts: CasADi's own count of the design's Functions (design.control_law), not the generator's figures.
        ctrl = control_law.build(p, t.kind)
        n_init, n_verdict, n_plan, n_full = (f.n_instructions() for f in (ctrl.init_p, ctrl.verdict_p, ctrl.plan_p,
                                                                          ctrl.step_p))
        P = t.prefix
        assert f"| `{P}_init` | `{P}_cs_init` | {n_init} |" in text
        assert f"| `{P}_step` | `{P}_cs_verdict` | {n_verdict} |" in text
        assert f"| `{P}_step` | `{P}_cs_plan` (normal path) | {n_plan} |" in text
        assert f"| `{P}_step` | `{P}_cs_full` (rare paths) | {n_full} |" in text
        assert f"| `{P}_step` total | | {n_verdict + n_plan} normal / {n_verdict + n_full} rare |" in text
    # Paper Table I (spec section 2), V0 in the 1e-6 reading.
    for row in ("| plant.b_v | 50.0 | N/(m/s) |", "| plant.k | 1.2 | 1 |", "| plant.r | 287.0 | J/(kg K) |",
                "| plant.T | 293.0 | K |", "| plant.M | 3.4 | kg |", "| plant.S | 0.0045 | m^2 |",
                "| plant.V0 | 0.00034 | m^3 |"):
        assert row in text.splitlines(), row
    assert "relative degree r = 3" in text  # spec section 3: Phi appears in the third derivative of y
    assert "_Skipped (--no-sil)._" in sil_section(text)
    md, html = report.write(text, tmp_path / "r.md")
    assert md.read_text() == text
    n_tables = sum(ln.startswith("|---") for ln in text.splitlines())  # one separator row per Markdown table
    assert n_tables >= 2 and html.read_text().count("<table>") == n_tables


# --- the lockstep/SIL section, rendered for real (with_sil=True, about 5 s) ----------------------


def sil_section(text: str) -> str:
    """The report's lockstep/SIL section: from its heading to the next level-2 heading."""
    assert text.count(SIL_HEADING) == 1
    body = text.split(SIL_HEADING, 1)[1]
    return body.split("\n## ", 1)[0]


def sil_rows(section: str) -> dict[str, tuple[int, float, float, float]]:
    """prefix -> (samples, max |du| [V], max rel. diag diff., closed-loop max |dy| [m]) from the section's table."""
    lines = [ln for ln in section.splitlines() if ln.startswith("|")]
    assert lines[0] == SIL_COLUMNS and lines[1] == "|---|---|---|---|---|"
    rows = {}
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert len(cells) == 5, ln
        rows[cells[0]] = (int(cells[1]), float(cells[2]), float(cells[3]), float(cells[4]))
    return rows


def stated_tolerance(section: str) -> float:
    m = re.search(r"the test suite's tolerance is (\S+) relative \(tests/test_sil\.py\)", section)
    assert m is not None, section
    return float(m.group(1))


def closed_loop_tolerance(p: Params) -> float:
    """Bound on |y_C - y_sym|: tests/test_sil.py's closed-loop tolerances (10x the integrator's RTOL, ATOL),
    at |y| <= y_max."""
    return 10 * sim.RTOL * p.domain.y_max + 10 * sim.ATOL


@pytest.fixture(scope="module")
def fresh_generated(p: Params) -> None:
    # The section compiles generated/; compared with a CasADi twin of the current design/ it is only
    # meaningful if generated/ is that design's rendering (as tests/test_sil.py requires).
    if stale_diff(generate.render(p), generate.GENERATED):
        pytest.fail("generated/ is stale against design/: run `make codegen`", pytrace=False)


@pytest.mark.usefixtures("fresh_generated")
def test_report_sil_section_states_a_passing_lockstep(p: Params) -> None:
    section = sil_section(report.render(p, with_sil=True))
    assert "_Skipped" not in section
    tol = stated_tolerance(section)
    # The tolerance the report states is the one tests/test_sil.py applies (RTOL there).
    assert tol == SIL_RTOL
    rows = sil_rows(section)
    # One row per generated controller (codegen.generate.TARGETS), each over the stated sample count.
    assert list(rows) == [t.prefix for t in generate.TARGETS]
    for prefix, (samples, du, drel, dy) in rows.items():
        assert samples == report.LOCKSTEP_SAMPLES, prefix
        assert all(math.isfinite(v) and v >= 0 for v in (du, drel, dy)), prefix
        # The stated relative tolerance: on u relative to |u| <= u_max (spec section 2), on the diagnostics as is.
        assert du <= tol * p.domain.u_max, (prefix, du)
        assert drel <= tol, (prefix, drel)
        # Closed loop: tests/test_sil.py::test_closed_loop_c_matches_symbolic's tolerance on the position.
        assert dy <= closed_loop_tolerance(p), (prefix, dy)


class _OffByOnePpb(harness.sil.SymbolicController):
    """The CasADi twin with u and the diagnostics scaled by 1 + 1e-9: a C/twin mismatch 1000x the tolerance."""

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        u, diag = super().step(meas, ref)
        out = np.array(diag, dtype=float)
        out[:-1] *= 1 + 1e-9  # not the status word (last entry)
        return u * (1 + 1e-9), out


@pytest.mark.usefixtures("fresh_generated")
def test_report_sil_section_measures_the_difference(p: Params, monkeypatch: pytest.MonkeyPatch) -> None:
    # The figures are measured, not printed constants: a twin off by 1e-9 relative shows up in every column.
    monkeypatch.setattr(harness.sil, "SymbolicController", _OffByOnePpb)
    section = sil_section(report.render(p, with_sil=True))
    tol = stated_tolerance(section)
    for prefix, (_, du, drel, dy) in sil_rows(section).items():
        # |u| is a few volts at most samples, so a 1e-9 relative shift exceeds tol * u_max = 1e-11 V.
        assert du > tol * p.domain.u_max, (prefix, du)
        # Every non-zero diagnostic is off by 1e-9 relative (floating-point scaling: within 1e-15).
        np.testing.assert_allclose(drel, 1e-9, rtol=1e-5, err_msg=prefix)
        # The perturbed u moves the closed loop (the feedback keeps it to ~1e-12 m, but not to 0).
        assert dy > 0, (prefix, dy)
