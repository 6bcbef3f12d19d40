"""Compile generated/ into a static and a shared library per compiler: ``build/<cc>/``.

``build/<cc>/libpneu3smc.a`` and ``libpneu3smc.so`` hold both controllers (their
prefixes keep them apart), ``build/<cc>/include/`` the headers. A stamp (digest
of the sources, compiler and flags) makes :func:`ensure_built` rebuild only on a
change; each file lands by rename, so a reader never sees a half-written library.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from codegen.generate import API_NAMES, GENERATED, TARGETS, WORK, ensure_generated

BUILD = WORK / "build"
LIB_NAME = "pneu3smc"
COMPILERS = ("gcc", "clang")
STRICT_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2")
LIBS = ("-lm",)


@dataclass(frozen=True)
class Library:
    """One compiler's build products.

    Attributes
    ----------
    cc : str
        Compiler name (``"gcc"`` or ``"clang"``).
    static, shared : pathlib.Path
        ``libpneu3smc.a`` and ``libpneu3smc.so``.
    include : pathlib.Path
        Directory of the generated headers.
    version : str
        First line of ``cc --version``.
    """

    cc: str
    static: Path
    shared: Path
    include: Path
    version: str


def available_compilers() -> list[str]:
    """The COMPILERS found on PATH.

    Returns
    -------
    list of str
        Names from :data:`COMPILERS`, in that order, that ``shutil.which`` finds.
    """
    return [cc for cc in COMPILERS if shutil.which(cc)]


def default_compiler() -> str:
    """The first compiler found.

    Returns
    -------
    str
        The first of :func:`available_compilers`.

    Raises
    ------
    RuntimeError
        When neither gcc nor clang is on PATH.
    """
    ccs = available_compilers()
    if not ccs:
        raise RuntimeError(f"no C compiler found: install one of {list(COMPILERS)} (apt-get install gcc clang)")
    return ccs[0]


def compiler_version(cc: str) -> str:
    """First line of ``cc --version``.

    Parameters
    ----------
    cc : str
        Compiler command.

    Returns
    -------
    str
        Its version line (part of the build stamp).
    """
    out = subprocess.run([cc, "--version"], check=True, capture_output=True, text=True).stdout
    return out.splitlines()[0].strip()


def run(cmd: Sequence[str | Path], cwd: Path | None = None) -> str:
    """Run a build command; on failure raise with the command and the compiler's output.

    Parameters
    ----------
    cmd : sequence of str or pathlib.Path
        The command and its arguments.
    cwd : pathlib.Path, optional
        Working directory.

    Returns
    -------
    str
        The command's standard output.

    Raises
    ------
    RuntimeError
        On a nonzero exit status, with the command line, stdout and stderr.
    """
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"`{' '.join(str(c) for c in cmd)}` failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def sources(src: Path = GENERATED) -> tuple[list[Path], list[Path]]:
    """(translation units, headers) of the generated tree.

    Parameters
    ----------
    src : pathlib.Path
        The generated tree (default ``generated/``).

    Returns
    -------
    units, headers : list of pathlib.Path
        ``<prefix>.c`` and ``<prefix>.h`` of every target.

    Raises
    ------
    FileNotFoundError
        When one is missing (run ``make codegen``).
    """
    if src == GENERATED:
        ensure_generated()  # why: an installed copy renders its generated/ on first use
    units = [src / f"{t.prefix}.c" for t in TARGETS]
    headers = [src / f"{t.prefix}.h" for t in TARGETS]
    missing = [p for p in units + headers if not p.exists()]
    if missing:
        raise FileNotFoundError(f"{missing[0]}: missing; run `make codegen`")
    return units, headers


def _stamp(cc: str, src: Path) -> str:
    h = hashlib.sha256()
    h.update(compiler_version(cc).encode())
    h.update(" ".join(STRICT_FLAGS + LIBS).encode())
    for p in sorted(src.iterdir()):
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def build_library(cc: str, src: Path = GENERATED, out: Path | None = None) -> Library:
    """Compile ``src`` with ``cc`` and the strict flags into ``out`` (default build/<cc>).

    Parameters
    ----------
    cc : str
        Compiler command.
    src : pathlib.Path
        The generated tree.
    out : pathlib.Path, optional
        Output directory (default ``build/<cc>``).

    Returns
    -------
    Library
        The static and shared libraries and the include directory, each landed by rename.

    Raises
    ------
    RuntimeError
        When a compiler, ``ar`` or link step fails (:func:`run`).

    References
    ----------
    .. [1] ISO/IEC 9899:1999 (C99), the language the strict flags hold the generated code to.
    """
    out = Path(out) if out is not None else BUILD / cc
    units, headers = sources(src)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".build-", dir=out) as tmp_s:
        tmp = Path(tmp_s)
        objs = []
        for unit in units:
            obj = tmp / (unit.stem + ".o")
            run([cc, *STRICT_FLAGS, "-fPIC", f"-I{src}", "-c", unit, "-o", obj])
            objs.append(obj)
        run(["ar", "rcs", tmp / f"lib{LIB_NAME}.a", *objs])
        run([cc, "-shared", "-o", tmp / f"lib{LIB_NAME}.so", *objs, *LIBS])
        inc = tmp / "include"
        inc.mkdir()
        for h in headers:
            shutil.copyfile(h, inc / h.name)
        (tmp / "stamp").write_text(_stamp(cc, src))
        for name in (f"lib{LIB_NAME}.a", f"lib{LIB_NAME}.so"):
            os.replace(tmp / name, out / name)
        if (out / "include").exists():
            shutil.rmtree(out / "include")
        os.replace(inc, out / "include")
        os.replace(tmp / "stamp", out / "stamp")
    return Library(cc=cc, static=out / f"lib{LIB_NAME}.a", shared=out / f"lib{LIB_NAME}.so", include=out / "include",
                   version=compiler_version(cc))


def ensure_built(cc: str | None = None, src: Path = GENERATED) -> Library:
    """The library for ``cc`` (default: the first compiler found), rebuilt if stale.

    Parameters
    ----------
    cc : str, optional
        Compiler command (default :func:`default_compiler`).
    src : pathlib.Path
        The generated tree.

    Returns
    -------
    Library
        The existing build when its stamp matches, else a fresh :func:`build_library`.
    """
    cc = cc or default_compiler()
    if src == GENERATED:
        ensure_generated()  # why: the stamp below reads the tree
    out = BUILD / cc
    stamp = out / "stamp"
    if stamp.exists() and stamp.read_text() == _stamp(cc, src) and (out / f"lib{LIB_NAME}.so").exists():
        return Library(cc=cc, static=out / f"lib{LIB_NAME}.a", shared=out / f"lib{LIB_NAME}.so",
                       include=out / "include", version=compiler_version(cc))
    return build_library(cc, src, out)


def compile_program(cc: str, source: Path, exe: Path, lib: Library, extra: Sequence[str] = ()) -> Path:
    """Compile a C program against the static library with the strict flags.

    Parameters
    ----------
    cc : str
        Compiler command.
    source : pathlib.Path
        The C source.
    exe : pathlib.Path
        The executable to write (its directory is created).
    lib : Library
        The library to link (static) and its headers.
    extra : sequence of str
        Further compiler flags.

    Returns
    -------
    pathlib.Path
        ``exe``.
    """
    exe.parent.mkdir(parents=True, exist_ok=True)
    run([cc, *STRICT_FLAGS, *extra, f"-I{lib.include}", source, "-o", exe, lib.static, *LIBS])
    return exe


def exported_symbols(path: Path) -> set[str]:
    """Defined global symbols of an archive/object (``nm -g``) or a shared library (``nm -D``).

    Parameters
    ----------
    path : pathlib.Path
        Archive, object or ``.so``.

    Returns
    -------
    set of str
        The symbol names.
    """
    dyn = ["-D"] if path.suffix == ".so" else []
    out = run(["nm", *dyn, "-g", "--defined-only", path])
    syms = set()
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:  # "address type name"; archive member headers have one field
            syms.add(parts[2])
    return syms


def expected_symbols() -> set[str]:
    """The symbols the library must export: ``<prefix>_<name>`` per target for every name of API_NAMES.

    Returns
    -------
    set of str
    """
    return {f"{t.prefix}_{f}" for t in TARGETS for f in API_NAMES}
