"""Stamps of the reports: which inputs a report was made from, and whether the committed docs/ are current.

Every report writer (``harness.tune``, ``harness.experiments``, ``harness.campaign``, ``harness.pil``,
``harness.bench_*``, ``harness.codegen_report``, ``codegen.target``, ``codegen.misra``) writes its text
through :func:`stamp` (or :func:`write_stamped`), which puts one line near the top::

    <!-- made from: params 0123456789ab generated 0123456789ab -->   (.md, .html)
    # made from: params 0123456789ab generated 0123456789ab          (.txt, .csv)

``params`` is the first 12 hex digits of the sha256 of the parameter file's text
(design/actuator.toml), ``generated`` that of the committed C sources in generated/ (``*.c``,
``*.h``, ``*.inc``, sorted by name; each file's name and bytes): :func:`inputs_digest`. The
figures (PNG) carry no stamp; the Markdown that embeds them stands for them (:data:`FIGURES`).

By default the make targets write into report/<target>/ (git-ignored); ``make publish`` alone
rewrites the committed docs/ (:data:`PUBLISHED`), and ``tests/test_docs_current.py`` fails on a
published file whose stamp is missing or names other inputs (:func:`stale`). This module lives in
codegen/ (not harness/) because codegen's own report writers (target, misra) stamp too.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from codegen.generate import GENERATED, ROOT, WORK, ensure_generated
from design.params import DEFAULT_PATH as PARAMS

DOCS = ROOT / "docs"
SOURCE_SUFFIXES = (".c", ".h", ".inc")
REPORTS = WORK / "report"  # where the make targets write by default (git-ignored): report/<target>/
STAMP_LINES = 5  # the stamp must be within the first lines of a file
STAMP_RE = re.compile(r"made from: (params [0-9a-f]{12} generated [0-9a-f]{12})")
KINDS = {".md": "md", ".html": "html", ".txt": "txt", ".csv": "csv"}
HINT = "run `make publish`"

# Every file in docs/ that some target makes -> the command of `make publish` that writes it.
PUBLISHED: dict[str, str] = {
    "tune.md": "python -m harness.tune --out docs",
    "realism.md": "python -m harness.realism --out docs",
    "identify_acceptance.md": "python -m harness.identify acceptance --out docs",
    "metrics_bench.md": "python -m harness.experiments --out docs --sensors bench",
    "metrics_bench.csv": "python -m harness.experiments --out docs --sensors bench",
    "metrics_ideal.md": "python -m harness.experiments --out docs --sensors ideal",
    "metrics_ideal.csv": "python -m harness.experiments --out docs --sensors ideal",
    "gains.md": "python -m harness.experiments --out docs --sensors ideal",
    "acceptance.md": "python -m harness.experiments --out docs --acceptance --duration 10",
    "campaign_summary.md": "python -m harness.campaign --n 1000 --seed 0 --friction none --publish docs",
    "misra_report.md": "python -m codegen.misra --out docs/misra_report.md",
    "pil_report.md": "python -m harness.pil --out docs/pil_report.md",
    "target_report.md": "python -m codegen.target --out docs/target_report.md",
    "bench_controller.txt": "python -m harness.bench_controller --out docs/bench_controller.txt",
    "bench_sim.txt": "python -m harness.bench_sim --report docs/bench_sim.txt",
    "codegen_report.md": "python -m harness.codegen_report (also `make codegen`)",
    "codegen_report.html": "python -m harness.codegen_report (also `make codegen`)",
}
# Each figure in docs/ -> the published Markdown that embeds it (and whose stamp stands for it).
FIGURES: dict[str, str] = {
    "figures/tune.png": "tune.md",
    "figures/fig_sine_bench.png": "metrics_bench.md",
    "figures/fig_constant_bench.png": "metrics_bench.md",
    "figures/fig_sine_ideal.png": "metrics_ideal.md",
    "figures/fig_constant_ideal.png": "metrics_ideal.md",
    "figures/campaign_histograms.png": "campaign_summary.md",
    "figures/campaign_worst_trajectories.png": "campaign_summary.md",
    "figures/valve_fit.png": "codegen_report.md",  # `make publish`: design_cli fit on a copy of the parameter file
}
# Files in docs/ that no target makes (hand-written): the check ignores them.
HAND_WRITTEN: tuple[str, ...] = (
    "specification.md",  # the specification this repository implements
    "valve-model.md",  # the servodistributor flow model (complements specification.md)
    "guide.md",  # the user guide (the README's long form): its pages, in the order below
    "getting_started.md",
    "design.md",
    "adapting.md",
    "tuning.md",
    "integrating.md",
    "verification.md",
    "reports.md",
    "limitations.md",
    "index.md",  # `make docs` (Sphinx): the start page, its configuration and the API reference
    "conf.py",
    "api.md",
    "api/design.rst",
    "api/codegen.rst",
    "api/harness.rst",
)


def report_dir(target: str) -> Path:
    """The default output folder of a make target: ``report/<target>/`` (git-ignored).

    Parameters
    ----------
    target : str
        The make target's name (``"tune"``, ``"pil"``, ...).

    Returns
    -------
    pathlib.Path
        ``<repository>/report/<target>``.
    """
    return REPORTS / target


def _short(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:12]


def sources_digest(generated: Path = GENERATED) -> str:
    """First 12 hex digits of the sha256 of the C sources in ``generated`` (each name and its bytes).

    Parameters
    ----------
    generated : pathlib.Path
        The directory of the committed C sources (default generated/).

    Returns
    -------
    str
        12 hex digits.
    """
    h = hashlib.sha256()
    if generated == GENERATED:
        generated = ensure_generated()  # an installed copy renders its tree on first use
    for path in sorted(p for p in generated.iterdir() if p.is_file() and p.suffix in SOURCE_SUFFIXES):
        h.update(path.name.encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def inputs_digest(params: Path = PARAMS, generated: Path = GENERATED) -> str:
    """The inputs every report depends on: ``params <sha256-12> generated <sha256-12>``.

    Parameters
    ----------
    params : pathlib.Path
        The parameter file (default design/actuator.toml); its text is hashed.
    generated : pathlib.Path
        The directory of the committed C sources (default generated/; :func:`sources_digest`).

    Returns
    -------
    str
        ``"params 0123456789ab generated 0123456789ab"``.
    """
    return f"params {_short(params.read_bytes())} generated {sources_digest(generated)}"


def kind_of(path: Path) -> str:
    """The stamp kind of a report file from its suffix.

    Parameters
    ----------
    path : pathlib.Path
        A report file (``.md``, ``.html``, ``.txt`` or ``.csv``).

    Returns
    -------
    str
        ``"md"``, ``"html"``, ``"txt"`` or ``"csv"``.

    Raises
    ------
    ValueError
        For another suffix.
    """
    try:
        return KINDS[path.suffix]
    except KeyError:
        raise ValueError(f"{path}: no stamp for {path.suffix!r} files (allowed: {sorted(KINDS)})") from None


def stamp_line(kind: str, digest: str | None = None) -> str:
    """The stamp line of a report of ``kind``.

    Parameters
    ----------
    kind : str
        ``"md"`` or ``"html"`` (an HTML comment), ``"txt"`` or ``"csv"`` (a ``#`` line).
    digest : str, optional
        The inputs (default: :func:`inputs_digest` now).

    Returns
    -------
    str
        The line, without its newline.
    """
    digest = digest if digest is not None else inputs_digest()
    if kind in ("md", "html"):
        return f"<!-- made from: {digest} -->"
    if kind in ("txt", "csv"):
        return f"# made from: {digest}"
    raise ValueError(f"stamp kind {kind!r}: allowed values are ['csv', 'html', 'md', 'txt']")


def unstamped(text: str) -> str:
    """``text`` without its stamp line (if any).

    Parameters
    ----------
    text : str
        A report's text.

    Returns
    -------
    str
        The text with the first stamp line among the first :data:`STAMP_LINES` lines removed.
    """
    lines = text.splitlines(keepends=True)
    for i, line in enumerate(lines[:STAMP_LINES]):
        if STAMP_RE.search(line):
            return "".join(lines[:i] + lines[i + 1:])
    return text


def stamp(text: str, kind: str, digest: str | None = None) -> str:
    """``text`` with the stamp of the current inputs (replacing an older stamp).

    Parameters
    ----------
    text : str
        The report.
    kind : str
        ``"md"``, ``"txt"``, ``"csv"``: the stamp becomes the first line; ``"html"``: the line after
        ``<!DOCTYPE html>`` (the first line otherwise).
    digest : str, optional
        The inputs (default: :func:`inputs_digest` now).

    Returns
    -------
    str
        The stamped text.
    """
    line = stamp_line(kind, digest) + "\n"
    text = unstamped(text)
    if kind == "html" and text.lstrip().lower().startswith("<!doctype"):
        head, _, rest = text.partition("\n")
        return head + "\n" + line + rest
    return line + text


def write_stamped(path: Path, text: str, digest: str | None = None) -> Path:
    """Write ``text`` to ``path`` with the stamp its suffix calls for (the folder is created).

    Parameters
    ----------
    path : pathlib.Path
        The report file (``.md``, ``.html``, ``.txt`` or ``.csv``).
    text : str
        Its text, unstamped.
    digest : str, optional
        The inputs (default: :func:`inputs_digest` now; a CLI run on another parameter file passes
        ``inputs_digest(that_file)``).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(stamp(text, kind_of(path), digest))
    return path


def recorded(path: Path) -> str | None:
    """The inputs a report records in its first lines, or None without a stamp.

    Parameters
    ----------
    path : pathlib.Path
        A report file.

    Returns
    -------
    str or None
        ``"params ... generated ..."``.
    """
    with path.open(errors="replace") as fh:
        for _, line in zip(range(STAMP_LINES), fh, strict=False):
            m = STAMP_RE.search(line)
            if m:
                return m.group(1)
    return None


def check(path: Path, digest: str | None = None) -> str | None:
    """Why the report at ``path`` is not current, or None when its stamp names the current inputs.

    Parameters
    ----------
    path : pathlib.Path
        A report file.
    digest : str, optional
        The current inputs (default: :func:`inputs_digest` now).

    Returns
    -------
    str or None
        ``"missing"``, ``"no stamp"`` or ``"made from <old>, inputs now <new>"``; None when current.
    """
    if not path.is_file():
        return "missing"
    digest = digest if digest is not None else inputs_digest()
    got = recorded(path)
    if got is None:
        return "no stamp"
    return None if got == digest else f"made from {got}, inputs now {digest}"


def stale(docs: Path = DOCS, digest: str | None = None) -> list[str]:
    """Every published file of ``docs`` that is not current, with the reason.

    Parameters
    ----------
    docs : pathlib.Path
        The published reports (default docs/).
    digest : str, optional
        The current inputs (default: :func:`inputs_digest` now).

    Returns
    -------
    list of str
        ``"<name>: <reason>"`` for each file of :data:`PUBLISHED` that :func:`check` rejects, each file
        of ``docs`` in neither :data:`PUBLISHED` nor :data:`HAND_WRITTEN` nor :data:`FIGURES`, and each
        figure its Markdown does not embed; empty when docs/ is current.
    """
    digest = digest if digest is not None else inputs_digest()
    out = []
    for name in sorted(PUBLISHED):
        why = check(docs / name, digest)
        if why is not None:
            out.append(f"{name}: {why}")
    known = set(PUBLISHED) | set(HAND_WRITTEN) | set(FIGURES)
    for path in sorted(p for p in docs.rglob("*") if p.is_file()):
        name = path.relative_to(docs).as_posix()
        if name not in known:
            out.append(f"{name}: made by no target in codegen.publish.PUBLISHED/FIGURES, and not in HAND_WRITTEN")
    for fig, md in sorted(FIGURES.items()):
        if (docs / fig).is_file() and (docs / md).is_file() and f"({fig})" not in (docs / md).read_text():
            out.append(f"{fig}: not embedded in {md}, whose stamp should stand for it")
    return out


class _Tee(io.TextIOBase):
    """A text stream that writes to ``stream`` and keeps a copy."""

    def __init__(self, stream: TextIO) -> None:
        self.stream, self.copy = stream, io.StringIO()

    def write(self, s: str) -> int:
        """Write ``s`` to both.

        Parameters
        ----------
        s : str
            Text.

        Returns
        -------
        int
            ``len(s)``.
        """
        self.stream.write(s)
        return self.copy.write(s)

    def flush(self) -> None:
        """Flush the stream."""
        self.stream.flush()


@contextlib.contextmanager
def tee_stdout() -> Iterator[io.StringIO]:
    """Print as usual and keep a copy of what went to stdout (what ``| tee FILE`` did in the Makefile).

    Yields
    ------
    io.StringIO
        The copy; its ``getvalue()`` is the text printed inside the block.
    """
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):  # type: ignore[type-var]
        yield tee.copy
