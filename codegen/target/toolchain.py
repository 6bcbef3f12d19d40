"""The Cortex-M4F cross toolchain: its tools and flags, compiling a controller, probing its state size."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from codegen.build import BUILD, run
from codegen.target.parse import parse_nm_sizes

ARM_CC = "arm-none-eabi-gcc"
ARM_SIZE = "arm-none-eabi-size"
ARM_OBJDUMP = "arm-none-eabi-objdump"
ARM_NM = "arm-none-eabi-nm"
CPU_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
ARM_FLAGS = (*CPU_FLAGS, "-O2", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
             "-ffunction-sections", "-fdata-sections", "-fstack-usage")
FLOAT_EXTRA = ("-Wdouble-promotion", "-Wfloat-conversion")
ARM_DIR = BUILD / "arm"


def available() -> bool:
    """Whether the ARM toolchain is on PATH.

    Returns
    -------
    bool
        True when ``arm-none-eabi-gcc``, ``-size``, ``-objdump`` and ``-nm`` are all found.
    """
    return all(shutil.which(t) for t in (ARM_CC, ARM_SIZE, ARM_OBJDUMP, ARM_NM))


def toolchain_version() -> str:
    """The first line of ``arm-none-eabi-gcc --version``.

    Returns
    -------
    str
        E.g. ``arm-none-eabi-gcc (15:12.2.rel1-1) 12.2.1 20221205``.
    """
    return subprocess.run([ARM_CC, "--version"], capture_output=True, text=True, check=True).stdout.splitlines()[0]


def compile_object(src: Path, prefix: str, out: Path, precision: str) -> Path:
    """Cross-compile ``src/<prefix>.c`` to ``out/<prefix>.o`` (and its .su) with :data:`ARM_FLAGS`.

    Parameters
    ----------
    src : Path
        Directory of the controller sources (``<prefix>.c``, ``.h``, ``_kernel.inc``).
    prefix : str
        Controller prefix.
    out : Path
        Directory for the object and its ``-fstack-usage`` file (created if missing).
    precision : str
        "double" or "float" (float adds :data:`FLOAT_EXTRA`).

    Returns
    -------
    Path
        The object ``out/<prefix>.o``.
    """
    out.mkdir(parents=True, exist_ok=True)
    extra = FLOAT_EXTRA if precision == "float" else ()
    obj = out / f"{prefix}.o"
    run([ARM_CC, *ARM_FLAGS, *extra, f"-I{src}", "-c", src / f"{prefix}.c", "-o", obj])
    return obj


def state_size(src: Path, prefix: str, precision: str, out: Path) -> int:
    """sizeof(<prefix>_state) on the target, as the cross compiler lays it out.

    A probe translation unit defines ``char probe[sizeof(<prefix>_state)]``; its symbol
    size (``arm-none-eabi-nm -S``) is the answer, so no layout rule is re-derived here.

    Parameters
    ----------
    src : Path
        Directory holding ``<prefix>.h``.
    prefix : str
        Controller prefix.
    precision : str
        "double" or "float" (only the build directory name; the header fixes the real type).
    out : Path
        Directory for the probe source and object.

    Returns
    -------
    int
        Bytes of the state struct on ARM EABI (controller state, parameter pointer, ready word, padding).
    """
    out.mkdir(parents=True, exist_ok=True)
    probe = out / f"{prefix}_state_probe.c"
    probe.write_text(f'#include "{prefix}.h"\nchar {prefix}_state_probe[sizeof({prefix}_state)];\n')
    obj = probe.with_suffix(".o")
    run([ARM_CC, *CPU_FLAGS, "-std=c99", "-fno-common", f"-I{src}", "-c", probe, "-o", obj])
    sizes = parse_nm_sizes(run([ARM_NM, "-S", obj]))
    if f"{prefix}_state_probe" not in sizes:
        raise RuntimeError(f"{obj}: no size for {prefix}_state_probe ({precision})")
    return sizes[f"{prefix}_state_probe"]
