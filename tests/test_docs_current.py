"""The committed docs/ are current: each published report's stamp names today's inputs (a golden-file check).

Every report writer stamps what it writes with :func:`codegen.publish.inputs_digest` (the parameter
file's text and the committed generated/ C sources); ``make publish`` rewrites docs/. When the
parameter file or generated/ changes, the stamps no longer match and :func:`test_published_docs_are_current`
lists the stale files. The other tests check the stamp helper itself, that every writer calls it and
that no make target but codegen and publish writes into docs/ by default.
"""

from __future__ import annotations

import argparse
import importlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from codegen import cli as cli_mod
from codegen import publish

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
D1 = "params 0123456789ab generated 0123456789ab"
D2 = "params ba9876543210 generated 0123456789ab"


def test_published_docs_are_current() -> None:
    stale = publish.stale()
    if stale:
        pytest.fail(f"docs/ is not current ({len(stale)} file(s)): {publish.HINT}, which rewrites them from the "
                    f"inputs ({publish.inputs_digest()}):\n  " + "\n  ".join(stale) + f"\n{publish.HINT}",
                    pytrace=False)


# --- the stamp helper -------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".md", ".html", ".txt", ".csv"])
def test_stamp_round_trip(tmp_path: Path, suffix: str) -> None:
    body = ("<!DOCTYPE html>\n<html><body>\n<h1>T</h1>\n</body></html>\n" if suffix == ".html"
            else "# Title\n\ntext\n" if suffix == ".md" else "a,b\n1,2\n")
    path = tmp_path / f"r{suffix}"
    assert publish.check(path, D1) == "missing"
    path.write_text(body)
    assert publish.check(path, D1) == "no stamp"
    publish.write_stamped(path, body, D1)
    text = path.read_text()
    assert publish.check(path, D1) is None and publish.recorded(path) == D1
    assert publish.check(path, D2) == f"made from {D1}, inputs now {D2}"
    assert publish.unstamped(text) == body
    line = text.splitlines()[1 if suffix == ".html" else 0]
    assert line == (f"<!-- made from: {D1} -->" if suffix in (".md", ".html") else f"# made from: {D1}")
    assert publish.stamp(text, publish.kind_of(path), D2).count("made from:") == 1  # a re-stamp replaces


def test_stamp_line_past_the_first_lines_does_not_count(tmp_path: Path) -> None:
    path = tmp_path / "r.md"
    path.write_text("# T\n" + "\n" * publish.STAMP_LINES + f"<!-- made from: {D1} -->\n")
    assert publish.check(path, D1) == "no stamp"


def test_inputs_digest_follows_params_and_generated(tmp_path: Path) -> None:
    gen = tmp_path / "generated"
    shutil.copytree(publish.GENERATED, gen)
    params = tmp_path / "actuator.toml"
    params.write_bytes(publish.PARAMS.read_bytes())
    base = publish.inputs_digest(params, gen)
    assert re.fullmatch(r"params [0-9a-f]{12} generated [0-9a-f]{12}", base)
    assert base == publish.inputs_digest()  # same bytes, same digest
    params.write_text(params.read_text() + "\n# a comment\n")
    assert publish.inputs_digest(params, gen).split()[1] != base.split()[1]
    assert publish.inputs_digest(params, gen).split()[3] == base.split()[3]
    (gen / "notes.txt").write_text("not a C source")  # only *.c, *.h, *.inc count
    assert publish.sources_digest(gen) == base.split()[3]
    c = next(p for p in sorted(gen.iterdir()) if p.suffix == ".c")
    c.write_text(c.read_text() + "/* changed */\n")
    assert publish.sources_digest(gen) != base.split()[3]


def _fake_docs(tmp_path: Path) -> Path:
    docs = tmp_path / "docs"
    for name in publish.PUBLISHED:
        figs = "".join(f"\n![f]({fig})\n" for fig, md in publish.FIGURES.items() if md == name)
        publish.write_stamped(docs / name, f"# {name}\n{figs}", D1)
    for fig in publish.FIGURES:
        (docs / fig).parent.mkdir(parents=True, exist_ok=True)
        (docs / fig).write_bytes(b"\x89PNG")
    return docs


def test_stale_lists_every_problem(tmp_path: Path) -> None:
    docs = _fake_docs(tmp_path)
    assert publish.stale(docs, D1) == []
    assert publish.stale(docs, D2) == [f"{n}: made from {D1}, inputs now {D2}" for n in sorted(publish.PUBLISHED)]
    (docs / "tune.md").write_text("# no stamp\n")
    (docs / "gains.md").unlink()
    (docs / "notes.md").write_text("hand-written, not listed\n")
    stale = publish.stale(docs, D1)
    assert "tune.md: no stamp" in stale and "gains.md: missing" in stale
    assert any(s.startswith("notes.md: made by no target") for s in stale)
    assert any(s.startswith("figures/tune.png: not embedded in tune.md") for s in stale)
    assert len(stale) == 4, stale


def test_every_docs_file_is_classified() -> None:
    # A new file in docs/ must be published by some target or declared hand-written.
    assert not set(publish.PUBLISHED) & set(publish.HAND_WRITTEN)
    assert set(publish.FIGURES.values()) <= set(publish.PUBLISHED)
    names = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*") if p.is_file()}
    unknown = names - set(publish.PUBLISHED) - set(publish.HAND_WRITTEN) - set(publish.FIGURES)
    assert not unknown, f"docs/ files neither in codegen.publish.PUBLISHED/FIGURES nor HAND_WRITTEN: {sorted(unknown)}"


# --- every writer stamps, and the make targets leave docs/ alone ------------------------------------------

WRITERS = ("harness/tune/cli.py", "harness/experiments.py", "harness/campaign/summary.py", "harness/campaign/cli.py",
           "harness/pil/cli.py", "harness/bench_controller.py", "harness/bench_sim.py", "harness/codegen_report.py",
           "codegen/target/cli.py", "codegen/misra/cli.py")


@pytest.mark.parametrize("path", WRITERS)
def test_writer_stamps_what_it_writes(path: Path) -> None:
    src = (ROOT / path).read_text()
    assert re.search(r"\b(write_stamped|stamp)\(", src), f"{path} writes a report without codegen.publish's stamp"


def test_makefile_publish_makes_every_published_file() -> None:
    make = (ROOT / "Makefile").read_text()
    recipe = make.split("\npublish:", 1)[1].split("\n\n", 1)[0]
    assert "publishes into docs/" in make.split("\npublish:", 1)[0].rsplit("\n\n", 1)[1]
    for name, command in publish.PUBLISHED.items():
        module = command.split()[2]
        assert f"-m {module}" in recipe, f"make publish does not run {module} ({name})"
    assert "valve_fit.png" in recipe
    # every other target's recipe: no path into docs/
    for block in make.split("\n\n"):
        target = re.search(r"^([\w-]+):", block, re.M)
        if target and target.group(1) not in ("publish", "codegen"):
            body = "\n".join(ln for ln in block.splitlines() if ln.startswith("\t"))
            assert "docs" not in body, f"make {target.group(1)} writes into docs/:\n{body}"


# (module, the option whose default is an output path); harness.codegen_report's docs/ default is `make codegen`'s.
DEFAULT_OUTPUTS = [
    ("harness.tune.cli", "out"), ("harness.experiments", "out"), ("harness.campaign.cli", "out"),
    ("harness.pil.cli", "out"), ("harness.bench_controller", "out"), ("harness.bench_sim", "report"),
    ("codegen.target.cli", "out"), ("codegen.misra.cli", "out"), ("codegen.fmu.cli", "out"), ("codegen.single", "out"),
]


class _DefaultsError(Exception):
    def __init__(self, ns: argparse.Namespace) -> None:
        self.ns = ns


@pytest.mark.parametrize("module,option", DEFAULT_OUTPUTS, ids=[f"{m} --{o}" for m, o in DEFAULT_OUTPUTS])
def test_cli_default_output_is_outside_docs(module: str, option: str, monkeypatch: pytest.MonkeyPatch) -> None:
    def defaults(self: argparse.ArgumentParser, args: list[str] | None = None, namespace: object = None) -> None:
        raise _DefaultsError(argparse.ArgumentParser.parse_args(self, []))

    monkeypatch.setattr(cli_mod.Parser, "parse_args", defaults)
    with pytest.raises(_DefaultsError) as got:
        importlib.import_module(module).main([])
    value = Path(getattr(got.value.ns, option)).resolve()
    assert not value.is_relative_to(DOCS), f"{module} --{option} defaults to {value}, inside docs/"
    assert value.is_relative_to(publish.REPORTS) or value.is_relative_to(ROOT / "build"), value


def test_tune_help_names_the_report_folder() -> None:
    proc = subprocess.run([sys.executable, "-m", "harness.tune", "--help"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "default report/tune" in " ".join(proc.stdout.split())
