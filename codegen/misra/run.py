"""The tool runner: cppcheck with its MISRA addon on one translation unit (cached), and the two
analyses per controller prefix (wrapper with a stubbed kernel; the real unit, kernel findings only)."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from codegen.build import BUILD
from codegen.generate import GENERATED
from codegen.misra.parse import Finding, parse_xml

CPPCHECK = "cppcheck"
CACHE = BUILD / "misra"
# --max-configs=1: the kernel's #ifdef blocks are portability shims (Windows DLL export,
# pre-C99 fmin); only the configuration actually compiled (C99, GCC) matters. --xml: a parsed report
# (codegen.misra.parse), not a text template that a message with a colon could break.
BASE_ARGS = ("--addon=misra", "--std=c99", "--language=c", "--max-configs=1", "--xml", "--xml-version=2")


def available() -> bool:
    """True when cppcheck and its MISRA addon are installed.

    Returns
    -------
    bool
        Whether ``cppcheck`` is on PATH and ``cppcheck --addon=misra --version`` succeeds.
    """
    if not shutil.which(CPPCHECK):
        return False
    proc = subprocess.run([CPPCHECK, "--addon=misra", "--version"], capture_output=True, text=True)
    return proc.returncode == 0


def cppcheck_version() -> str:
    """cppcheck's ``--version`` line (e.g. ``Cppcheck 2.10``); part of the cache key and the report.

    Returns
    -------
    str
        The line, stripped.

    Raises
    ------
    subprocess.CalledProcessError
        If ``cppcheck --version`` fails.
    """
    return subprocess.run([CPPCHECK, "--version"], capture_output=True, text=True, check=True).stdout.strip()


def run_cppcheck(unit: Path, include: Path, cache: Path | None = CACHE) -> list[Finding]:
    """cppcheck + MISRA addon on one translation unit; cached by sources and command.

    Parameters
    ----------
    unit : Path
        The translation unit (``P.c``).
    include : Path
        Include directory; its .c, .h and .inc files are part of the cache key.
    cache : Path or None, optional
        Directory of cached XML reports (default build/misra/); None: always run.

    Returns
    -------
    list of Finding
        The findings (:func:`codegen.misra.parse.parse_xml`).

    Raises
    ------
    RuntimeError
        If cppcheck exits with a nonzero code.
    ValueError
        If its output is not a cppcheck version-2 XML report.

    References
    ----------
    .. [1] MISRA C:2012, *Guidelines for the use of the C language in critical systems*, MISRA, 2013.
    """
    cmd = [CPPCHECK, *BASE_ARGS, f"-I{include}", str(unit)]
    key = hashlib.sha256(cppcheck_version().encode() + " ".join(BASE_ARGS).encode())
    for p in sorted(include.iterdir()):
        if p.is_file() and p.suffix in (".c", ".h", ".inc"):
            key.update(p.name.encode() + p.read_bytes())
    key.update(unit.name.encode())
    cached = cache / f"{unit.stem}.{key.hexdigest()[:16]}.xml" if cache is not None else None
    if cached is not None and cached.exists():
        return parse_xml(cached.read_text())
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"`{' '.join(cmd)}` failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        cached.write_text(proc.stderr)
    return parse_xml(proc.stderr)  # why stderr: cppcheck writes its XML report there


def kernel_stub(kernel: str, k: str) -> str:
    """The prototypes of the kernel's entry points (and the type macros), without the bodies.

    Parameters
    ----------
    kernel : str
        The text of ``P_kernel.inc``.
    k : str
        The kernel's symbol prefix (``P_cs``).

    Returns
    -------
    str
        C text declaring every ``k_<name>`` the kernel defines (codegen.emit with codegen.kernels.bindings:
        ``void k_<name>(<struct pointers>)``), the functions the wrapper calls.

    Raises
    ------
    RuntimeError
        When the kernel has no such entry point (the emitter's output changed).
    """
    # why by signature, not by name: the wrapper calls whichever kernels codegen.generate emits
    protos = re.findall(rf"^CASADI_SYMBOL_EXPORT void {k}_\w+\([^)]*\)", kernel, flags=re.M)
    if not protos:
        raise RuntimeError(f"{k}: kernel entry points not found; has codegen.emit's output changed?")
    real = re.search(r"#define casadi_real (\w+)", kernel)
    integer = re.search(r"#define casadi_int ([\w ]+)", kernel)
    return ("/* Stub of the CasADi kernel for the wrapper-only MISRA check (codegen/misra/). */\n"
            f"#define casadi_real {real.group(1) if real else 'double'}\n"
            f"#define casadi_int {integer.group(1).strip() if integer else 'long long int'}\n"
            + "".join(f"{p};\n" for p in protos))


def check_wrapper(prefix: str, src: Path = GENERATED) -> list[Finding]:
    """Findings in ``P.c``/``P.h`` with the kernel replaced by its prototypes.

    Parameters
    ----------
    prefix : str
        The controller's C prefix, e.g. "pt3sm".
    src : Path, optional
        Directory of the generated sources (default generated/).

    Returns
    -------
    list of Finding
        The findings located in ``P.c`` or ``P.h`` (not cached).

    Raises
    ------
    RuntimeError
        If cppcheck fails or the kernel's entry points are not found.
    """
    with tempfile.TemporaryDirectory(prefix="misra-wrapper-") as tmp_s:
        tmp = Path(tmp_s)
        for name in (f"{prefix}.c", f"{prefix}.h"):
            shutil.copyfile(src / name, tmp / name)
        kernel = (src / f"{prefix}_kernel.inc").read_text()
        (tmp / f"{prefix}_kernel.inc").write_text(kernel_stub(kernel, f"{prefix}_cs"))
        found = run_cppcheck(tmp / f"{prefix}.c", tmp, cache=None)
    return [f for f in found if f.file in (f"{prefix}.c", f"{prefix}.h")]


def check_generated(prefix: str, src: Path = GENERATED) -> list[Finding]:
    """Findings located in ``P_kernel.inc`` when the real translation unit is checked (slow, cached).

    Run on a private copy: the addon writes dump files next to the sources, and two runs
    in one directory share them.

    Parameters
    ----------
    prefix, src : str, Path
        Which controller, and where its sources are: as for :func:`check_wrapper`.

    Returns
    -------
    list of Finding
        The findings located in ``P_kernel.inc``.

    Raises
    ------
    RuntimeError
        If cppcheck fails.
    """
    with tempfile.TemporaryDirectory(prefix="misra-generated-") as tmp_s:
        tmp = Path(tmp_s)
        for name in (f"{prefix}.c", f"{prefix}.h", f"{prefix}_kernel.inc"):
            shutil.copyfile(src / name, tmp / name)
        found = run_cppcheck(tmp / f"{prefix}.c", tmp)
    return [f for f in found if f.file == f"{prefix}_kernel.inc"]
