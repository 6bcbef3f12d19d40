"""Code-generation report (codegen.report): every section is there and the HTML renders."""

from __future__ import annotations

from pathlib import Path

from codegen import generate, report
from design import params


def test_report_sections_and_html(tmp_path: Path) -> None:
    p = params.load()
    text = report.render(p, with_sil=False)
    for heading in ("## Generated functions", "## Parameters baked in", "## Relative-degree certificate",
                    "## Lockstep and software-in-the-loop", "## Benchmarks", "## Figures and other reports"):
        assert heading in text
    g = generate.render(p)
    for c in g.controllers:  # op counts are the generator's own figures, not retyped
        assert f"`{c.target.prefix}_step` | `{c.step.name}` | {c.step.n_instructions} |" in text
    assert "relative degree r = 3" in text
    md, html = report.write(text, tmp_path / "r.md")
    assert md.read_text() == text
    assert html.read_text().count("<table>") >= 2
