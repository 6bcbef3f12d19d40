"""``python -m codegen``: generate generated/, compile it with every compiler found, print a summary.

Options: ``--out DIR`` writes elsewhere (no build); ``--check`` only compares
generated/ with a fresh rendering and exits 1 with a diff when it is stale;
``--no-build`` skips compiling; ``--params FILE`` uses another parameter file.
"""

from __future__ import annotations

import difflib
import sys
from pathlib import Path

from codegen import build
from codegen.cli import Parser, existing_file, output_dir
from codegen.generate import GENERATED, ROOT, WORK, Generated, render, summary_text, write_tree
from design import certificate
from design import params as params_mod
from design.certificate_report import verdict


def stale_diff(g: Generated, directory: Path) -> str:
    """Unified diff from ``directory`` to the fresh rendering ``g`` ('' when identical).

    Parameters
    ----------
    g : Generated
        The fresh rendering (:func:`codegen.generate.render`).
    directory : Path
        The tree on disk to compare, normally generated/ (may not exist).

    Returns
    -------
    str
        The unified diff of every file that differs, is missing or is extra; '' when identical.
    """
    directory = Path(directory)
    on_disk = {p.name for p in directory.iterdir() if p.is_file()} if directory.exists() else set()
    names = sorted(set(g.files) | on_disk)
    chunks: list[str] = []
    for name in names:
        old_p = directory / name
        old = old_p.read_bytes().decode(errors="replace") if old_p.exists() else ""
        new = g.files[name].decode() if name in g.files else ""
        if old != new:
            chunks.extend(difflib.unified_diff(old.splitlines(keepends=True), new.splitlines(keepends=True),
                                               f"generated/{name} (committed)", f"generated/{name} (fresh)"))
    return "".join(chunks)


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m codegen``: generate, optionally check or build, print the summary.

    Parameters
    ----------
    argv : list of str, optional
        ``--out DIR``, ``--check``, ``--no-build``, ``--params FILE`` (see ``--help``); None reads
        ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 on success, 1 if the certificate fails (nothing is written), generated/ is stale
        (``--check``), no compiler was found or a build failed, 2 if the parameter file is invalid.
    """
    ap = Parser(prog="python -m codegen", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=output_dir, default=None, help="write the tree here instead of generated/ (no build)")
    ap.add_argument("--check", action="store_true", help="fail with a diff if generated/ is stale")
    ap.add_argument("--no-build", action="store_true", help="generate only")
    ap.add_argument("--params", type=existing_file, default=params_mod.DEFAULT_PATH, help="parameter file (TOML)")
    a = ap.parse_args(argv)
    try:
        p = params_mod.load(a.params)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not a.check:
        cert = certificate.certify(p)
        if not cert.passed:
            print(f"error: {p.source}: the certificate does not hold, nothing generated. {verdict(cert)}",
                  file=sys.stderr)
            return 1
    g = render(p)
    if a.check:
        diff = stale_diff(g, GENERATED)
        if diff:
            sys.stdout.write(diff)
            print("generated/ is stale: run `make codegen`", file=sys.stderr)
            return 1
        print("generated/ is up to date")
        return 0
    out = a.out or GENERATED
    write_tree(g.files, out)
    shown = out.resolve().relative_to(ROOT) if out.resolve().is_relative_to(ROOT) else out
    print(f"wrote {shown}/ ({len(g.files)} files)\n")
    print(summary_text(g))
    if a.out is not None or a.no_build:
        return 0
    ccs = build.available_compilers()
    if not ccs:
        print(f"error: no C compiler found ({list(build.COMPILERS)}); generated/ is written but not compiled",
              file=sys.stderr)
        return 1
    print(f"build ({' '.join(build.STRICT_FLAGS)}):")
    for cc in ccs:
        try:
            lib = build.build_library(cc, out)
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        syms = sorted(build.exported_symbols(lib.static))
        print(f"  {cc} ({lib.version})")
        for f in (lib.static, lib.shared):
            print(f"    {f.relative_to(WORK)}  {f.stat().st_size} bytes")
        print(f"    headers {lib.include.relative_to(WORK)}/; exported: {', '.join(syms)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
