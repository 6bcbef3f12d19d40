"""Constants shared by the PIL modules: tools, paths, record sizes, status names."""

from __future__ import annotations

import shutil
from pathlib import Path

from codegen import build, target
from codegen.generate import ROOT, TARGETS
from design import control_law

QEMU = "qemu-system-arm"
MACHINE = "mps2-an386"
# -icount shift=0: one guest instruction = 1 ns of virtual time, so timers count instructions.
# No display, no default serial/monitor: nothing but the driver's files carries data.
QEMU_ARGS = ("-M", MACHINE, "-nodefaults", "-net", "none", "-display", "none",
             "-semihosting-config", "enable=on,target=native", "-icount", "shift=0")
HOST_CC = "gcc"
PIL_SRC = Path(__file__).parent  # driver.c, startup.c, link.ld
PIL_DIR = build.BUILD / "pil"
REPORT = ROOT / "docs" / "pil_report.md"
CLOCK_HZ = 168e6  # the clock of the estimate (an STM32F4-class Cortex-M4F)
T_F = 2.0
PREFIXES = tuple(t.prefix for t in TARGETS)
KIND = {t.prefix: t.kind for t in TARGETS}
PRECISIONS = ("double", "float")
NIN = 10  # reals per input record (driver.c)
NDIAG = len(control_law.DIAG_NAMES) - 1  # diagnostics without status
NX = len(control_law.STATE_NAMES)
# Status bits of the paths that are not the normal law.
OFF_NOMINAL = (control_law.STATUS_FALLBACK | control_law.STATUS_RECOVERY | control_law.STATUS_REPLAN
               | control_law.STATUS_CONTACT | control_law.STATUS_SATURATED)
STATUS_NAMES = {getattr(control_law, n): n.removeprefix("STATUS_") for n in dir(control_law)
                if n.startswith("STATUS_") and isinstance(getattr(control_law, n), int)}


def missing_tools() -> list[str]:
    """The PIL tools not on PATH (empty when PIL can run).

    Returns
    -------
    list of str
        Names among qemu-system-arm, arm-none-eabi-gcc and the host gcc.
    """
    return [t for t in (QEMU, target.ARM_CC, HOST_CC) if shutil.which(t) is None]


def status_names(status: int) -> str:
    """``0x1804`` -> ``"NOMINAL_OFF+FALLBACK+RECOVERY"`` (no ``|``: it ends a Markdown cell).

    Parameters
    ----------
    status : int
        A status word.

    Returns
    -------
    str
        The bits' names joined by ``+``; ``"0"`` for no bit.
    """
    names = [n for bit, n in sorted(STATUS_NAMES.items()) if status & bit]
    return "+".join(names) or "0"

