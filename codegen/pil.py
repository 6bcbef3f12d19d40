"""Processor-in-the-loop: ``python -m codegen.pil`` runs the shipped step on an emulated Cortex-M4F.

The shipped sources (generated/<prefix>.c with its kernel, in double; build/float/
from :func:`codegen.single.emit`, in float) are cross-compiled with the target flags
of :mod:`codegen.target` and linked with the start-up, linker script and driver of
``codegen/pil/`` into an ELF for QEMU's ``mps2-an386`` (Cortex-M4 with the
single-precision FPU). The same driver is compiled for the x86-64 host with gcc
against the same controller sources. QEMU runs with newlib's semihosting
(``--specs=rdimon.specs``): the driver reads its input records from the host file
``pil.in`` and writes one line per record to ``pil.out`` (codegen/pil/driver.c gives the
format; every real is its IEEE-754 bit pattern in hex, so nothing is lost on the way).

Three things are measured:

1. **Lockstep.** The inputs of a recorded closed-loop run (harness.sil's C controller
   on the paper experiment with the bench sensors) go to the target and to the host
   build; u, the diagnostics, the status and the whole controller state after every
   step are compared bit for bit. Float: both sides with ``-ffp-contract=off``; the
   target also with ``-ffp-contract=fast`` (FMA), whose differences are reported.
2. **Closed loop.** harness.simulate's plant on the host, the step on the target, one
   exchange per sample through FIFOs (``pil.in`` and ``pil.out`` are named pipes);
   compared with the SIL run.
3. **Instruction counts.** QEMU with ``-icount shift=0`` advances its virtual clock by
   1 ns per guest instruction; SysTick counts the 25 MHz processor clock of the model,
   so one tick is 40 instructions (calibrated at run time with a loop of known length).
   Each sample is stepped ``reps`` times from the same state against an empty
   function with the same signature, which gives the step's instruction count to
   +/- 2 ticks / reps. These are instructions, not cycles: QEMU is not cycle-accurate,
   and a time at a clock frequency derived from them is an estimate.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import math
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen import build, target
from codegen.generate import GENERATED, ROOT, TARGETS
from design import control_law
from design import params as params_mod
from design.cli import Parser
from design.params import Params

QEMU = "qemu-system-arm"
MACHINE = "mps2-an386"
# -icount shift=0: one guest instruction = 1 ns of virtual time, so timers count instructions.
# No display, no default serial/monitor: nothing but the driver's files carries data.
QEMU_ARGS = ("-M", MACHINE, "-nodefaults", "-net", "none", "-display", "none",
             "-semihosting-config", "enable=on,target=native", "-icount", "shift=0")
HOST_CC = "gcc"
PIL_SRC = Path(__file__).with_name("pil")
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
    """``0x1804`` -> ``"NOMINAL_OFF+FALLBACK+RECOVERY"`` (``"0"`` for no bit; no ``|``: it ends a Markdown cell)."""
    names = [n for bit, n in sorted(STATUS_NAMES.items()) if status & bit]
    return "+".join(names) or "0"


# --------------------------------------------------------------------------------------------- build


@dataclass(frozen=True)
class Image:
    """One build of driver + controller: an ELF for QEMU or a host executable."""

    prefix: str
    precision: str
    side: str  # "target" or "host"
    contract: str  # -ffp-contract value of the controller's translation unit
    path: Path
    flags: tuple[str, ...]  # the controller's compile flags
    sources: str = ""  # sha256 (16 hex) of the controller's .c, .h and _kernel.inc as compiled

    @property
    def label(self) -> str:
        fma = "" if self.contract == "off" else f", -ffp-contract={self.contract}"
        return f"{self.prefix} {self.precision} {self.side}{fma}"


_float_src: Path | None = None


def float_sources(params: Params | None = None) -> Path:
    """build/float/ as :func:`codegen.single.emit` writes it (once per process)."""
    global _float_src
    if _float_src is None or params is not None:
        from codegen import single

        _float_src = single.emit(params).src
    return _float_src


def _controller_flags(side: str, precision: str, contract: str) -> tuple[str, ...]:
    # The shipped flags of each side, plus an explicit -ffp-contract: ISO C mode (-std=c99)
    # already implies off in GCC, but the lockstep claim should not rest on a default.
    if side == "target":
        extra = target.FLOAT_EXTRA if precision == "float" else ()
        flags = tuple(f for f in target.ARM_FLAGS if f != "-fstack-usage")
        return (*flags, *extra, f"-ffp-contract={contract}")
    if precision == "float":
        from codegen import single

        return (*single.FLOAT_FLAGS, f"-ffp-contract={contract}")
    return (*build.STRICT_FLAGS, f"-ffp-contract={contract}")


def _digest(parts: Sequence[bytes | str]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else p.encode())
        h.update(b"\0")
    return h.hexdigest()


def build_image(prefix: str, precision: str, side: str, contract: str = "off", out: Path = PIL_DIR) -> Image:
    """Compile driver + controller for the target (ELF) or the host (executable), cached by digest.

    Parameters
    ----------
    prefix : str
        Controller prefix (``pt3sm`` or ``ism3``).
    precision : str
        ``"double"`` (generated/) or ``"float"`` (build/float/, codegen.single).
    side : str
        ``"target"`` (arm-none-eabi-gcc, Cortex-M4F, QEMU) or ``"host"`` (gcc, x86-64).
    contract : str
        ``-ffp-contract`` of the controller: ``"off"`` or ``"fast"`` (FMA on the target).
    out : Path
        Build directory; each image lands in its own sub-directory, by rename.

    Returns
    -------
    Image
    """
    if prefix not in PREFIXES:
        raise ValueError(f"prefix = {prefix!r}: allowed values are {list(PREFIXES)}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision = {precision!r}: allowed values are {list(PRECISIONS)}")
    if side not in ("target", "host"):
        raise ValueError(f"side = {side!r}: allowed values are 'target', 'host'")
    if contract not in ("off", "fast"):
        raise ValueError(f"contract = {contract!r}: allowed values are 'off', 'fast'")
    src = GENERATED if precision == "double" else float_sources()
    cc = target.ARM_CC if side == "target" else HOST_CC
    cflags = _controller_flags(side, precision, contract)
    defines = (f"-DPIL_PREFIX={prefix}", f"-DPIL_UPPER={prefix.upper()}", f'-DPIL_HEADER="{prefix}.h"',
               f"-DPIL_REAL={precision}")
    if side == "target":
        dflags = (*target.CPU_FLAGS, "-O2", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")
        lflags = (*target.CPU_FLAGS, "--specs=rdimon.specs", "-nostartfiles", f"-T{PIL_SRC / 'link.ld'}",
                  "-Wl,--gc-sections")
        name = "pil.elf"
    else:
        dflags = build.STRICT_FLAGS
        lflags = ()
        name = "pil"
    inputs = [src / f"{prefix}.c", src / f"{prefix}.h", src / f"{prefix}_kernel.inc",
              PIL_SRC / "driver.c", PIL_SRC / "startup.c", PIL_SRC / "link.ld"]
    data = [p.read_bytes() for p in inputs]
    stamp = _digest([build.compiler_version(cc), *cflags, *dflags, *lflags, *defines, *data])
    d = out / f"{side}-{precision}-{prefix}-{contract}"
    img = Image(prefix, precision, side, contract, d / name, cflags, _digest(data[:3])[:16])
    if (d / "stamp").exists() and (d / "stamp").read_text() == stamp and img.path.exists():
        return img
    out.mkdir(parents=True, exist_ok=True)
    # Built aside and moved into place: a reader never runs a half-linked image.
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=out))
    try:
        objs = [tmp / "ctrl.o", tmp / "driver.o"]
        build.run([cc, *cflags, f"-I{src}", "-c", src / f"{prefix}.c", "-o", objs[0]])
        build.run([cc, *dflags, *defines, f"-I{src}", "-c", PIL_SRC / "driver.c", "-o", objs[1]])
        if side == "target":
            objs.append(tmp / "startup.o")
            # The start-up is target code by nature (section attributes, inline asm, a vector table
            # mixing a data and function addresses): GNU C, not ISO.
            build.run([cc, *target.CPU_FLAGS, "-O2", "-std=gnu99", "-Wall", "-Wextra", "-Werror", "-c",
                       PIL_SRC / "startup.c", "-o", objs[2]])
        build.run([cc, *lflags, *objs, "-lm", "-o", tmp / name])
        (tmp / "stamp").write_text(stamp)
        for o in objs:
            o.unlink()
        if d.exists():
            shutil.rmtree(d)
        os.replace(tmp, d)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return img


def fused_count(image: Image) -> int:
    """Fused multiply-add instructions (``vfma``, ``vfms``, ``vfnma``, ``vfnms``) in a target image."""
    disasm = build.run([target.ARM_OBJDUMP, "-d", "--no-show-raw-insn", image.path])
    return sum(1 for line in disasm.splitlines() if line.split("\t")[1:2] and
               line.split("\t")[1].strip().startswith(("vfma", "vfms", "vfnma", "vfnms")))


def build_images(specs: Sequence[tuple[str, str, str, str]], workers: int | None = None,
                 out: Path = PIL_DIR) -> dict[tuple, Image]:
    """Build several images in parallel (each compile is its own process).

    Parameters
    ----------
    specs : sequence of (prefix, precision, side, contract)
    workers : int, optional
        Parallel builds (default: the CPU count).
    out : Path
        Build directory (see :func:`build_image`).

    Returns
    -------
    dict
        ``{spec: Image}``.
    """
    if any(s[1] == "float" for s in specs):
        float_sources()  # once, before the threads: it writes build/float/
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 2) as ex:
        futs = {s: ex.submit(build_image, *s, out=out) for s in specs}
        return {s: f.result() for s, f in futs.items()}


# ------------------------------------------------------------------------------------------ records


def _bits(values: np.ndarray, precision: str) -> np.ndarray:
    """IEEE-754 bit patterns of ``values`` rounded to ``precision`` (float: round to nearest, as a C cast)."""
    a = np.asarray(values, dtype=np.float64)
    if precision == "double":
        return a.view(np.uint64)
    with np.errstate(over="ignore"):  # beyond FLT_MAX -> +/-Inf, as the IEEE conversion (and ctypes) does
        return a.astype(np.float32).view(np.uint32)


def _width(precision: str) -> int:
    return 16 if precision == "double" else 8


def _record(kind: str, n: int, reals: np.ndarray, precision: str) -> str:
    w = _width(precision)
    b = _bits(np.asarray(reals, dtype=np.float64), precision)
    fields = "".join(f" {int(v):0{w}x}" for v in b)
    fields += f" {0:0{w}x}" * (NIN - len(b))
    return f"{kind} {n:08x}{fields}\n"


def init_record(t_F: float, meas: np.ndarray, ref: np.ndarray, precision: str) -> str:
    """The driver's ``I`` record (t_F, meas[5], ref[4])."""
    return _record("I", 0, np.concatenate([[t_F], meas, ref]), precision)


def step_record(meas: np.ndarray, ref: np.ndarray, precision: str, reps: int = 1) -> str:
    """The driver's ``S`` record (meas[5], ref[4]); ``reps`` repetitions for the instruction count."""
    if not 1 <= reps <= 1000:
        raise ValueError(f"reps = {reps!r}: allowed range is 1 .. 1000")
    return _record("S", reps, np.concatenate([meas, ref]), precision)


def records(t_F: float, meas: np.ndarray, ref: np.ndarray, precision: str, reps: int = 1,
            calibrate: int = 0) -> str:
    """The whole input file: optional calibration, init from the first sample, one step per sample, quit.

    The harness initialises with the first sample and steps that same sample next; so does this.
    """
    out = [_record("C", calibrate, np.zeros(0), precision)] if calibrate else []
    out.append(init_record(t_F, meas[0], ref[0], precision))
    out += [step_record(m, r, precision, reps) for m, r in zip(meas, ref, strict=True)]
    out.append(_record("Q", 0, np.zeros(0), precision))
    return "".join(out)


@dataclass
class Output:
    """The driver's answer to one input file, as bit patterns and values."""

    precision: str
    init_status: int = 0
    init_ticks: int = 0
    init_x: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))  # bits
    ticks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    base: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    out: np.ndarray = field(default_factory=lambda: np.zeros((0, 1 + NDIAG), np.uint64))  # u, diag: bits
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, NX), np.uint64))  # state after each step: bits
    calib_ticks: int = 0

    def values(self, bits: np.ndarray) -> np.ndarray:
        """Bit patterns -> float64 values."""
        if self.precision == "double":
            return np.asarray(bits, dtype=np.uint64).view(np.float64)
        return np.asarray(bits, dtype=np.uint64).astype(np.uint32).view(np.float32).astype(np.float64)

    @property
    def u(self) -> np.ndarray:
        return self.values(self.out[:, 0])


def parse_output(text: str, precision: str) -> Output:
    """Parse pil.out (codegen/pil/driver.c's lines) into an :class:`Output`."""
    o = Output(precision)
    ticks, base, status, outs, xs = [], [], [], [], []
    for line in text.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "I":
            o.init_ticks, o.init_status = int(f[1], 16), int(f[2], 16)
            o.init_x = np.array([int(v, 16) for v in f[3:]], dtype=np.uint64)
        elif f[0] == "S":
            ticks.append(int(f[1], 16))
            base.append(int(f[2], 16))
            status.append(int(f[3], 16))
            vals = [int(v, 16) for v in f[4:]]
            outs.append(vals[:1 + NDIAG])
            xs.append(vals[1 + NDIAG:])
        elif f[0] == "C":
            o.calib_ticks = int(f[1], 16)
        elif f[0] != "Q":
            raise ValueError(f"pil.out: unknown record {line[:40]!r}")
    o.ticks, o.base, o.status = (np.array(v, dtype=np.int64) for v in (ticks, base, status))
    o.out = np.array(outs, dtype=np.uint64).reshape(-1, 1 + NDIAG)
    o.x = np.array(xs, dtype=np.uint64).reshape(-1, NX)
    return o


# -------------------------------------------------------------------------------------------- runs

# Exit codes of the driver and start-up (codegen/pil/driver.c, startup.c).
EXIT_CODES = {3: "cannot open pil.in", 4: "cannot open pil.out", 5: "input ended without Q", 6: "malformed record",
              7: "unknown record type", 8: "write to pil.out failed", 99: "processor fault (Default_Handler)"}


def _stderr(text: str) -> str:
    """QEMU's stderr without the board's unconditional "nic lan9118.0 has no peer" warning (no network here)."""
    return "\n".join(line for line in text.strip().splitlines() if "has no peer" not in line)


def qemu_command(elf: Path) -> list[str]:
    """The QEMU command line for one ELF."""
    return [QEMU, *QEMU_ARGS, "-kernel", str(elf)]


def _check_exit(proc: subprocess.CompletedProcess | subprocess.Popen, what: str, stderr: str = "") -> None:
    rc = proc.returncode
    if rc != 0:
        detail = f": {stderr}" if stderr else ""
        raise RuntimeError(f"{what}: exit code {rc} ({EXIT_CODES.get(rc, 'see stderr')}){detail}")


def run_batch(image: Image, text: str, timeout: float = 120.0) -> Output:
    """Run one input file through an image (QEMU for the target, directly for the host) and parse the answer.

    Parameters
    ----------
    image : Image
    text : str
        The input records (:func:`records`).
    timeout : float
        Seconds before the run is killed (a hung emulator must not hang the caller).

    Returns
    -------
    Output
    """
    with tempfile.TemporaryDirectory(prefix="pil-") as d_s:
        d = Path(d_s)
        (d / "pil.in").write_text(text)
        cmd = qemu_command(image.path) if image.side == "target" else [str(image.path)]
        try:
            proc = subprocess.run(cmd, cwd=d, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired as e:
            raise RuntimeError(f"{image.label}: no answer within {timeout:g} s (`{' '.join(cmd)}`)") from e
        _check_exit(proc, image.label, _stderr(proc.stderr))
        return parse_output((d / "pil.out").read_text(), image.precision)


class TargetController:
    """The step on the emulated target, one exchange per sample: the interface of ``harness.sil.CController``.

    QEMU runs the driver with ``pil.in`` and ``pil.out`` as named pipes in a private
    directory. Use as a context manager, or call :meth:`close`. ``ticks`` collects the
    SysTick ticks of every step (one call each: +/- 1 tick, 40 instructions).

    Parameters
    ----------
    image : Image
        A target image (:func:`build_image` with ``side="target"``).
    timeout : float
        Seconds to wait for QEMU to open its files and for each answer.
    """

    def __init__(self, image: Image, timeout: float = 30.0) -> None:
        if image.side != "target":
            raise ValueError(f"{image.label}: TargetController needs a target image")
        self.image, self.timeout = image, timeout
        self.ticks: list[int] = []
        self._x = np.zeros(NX)
        self._buf = b""
        self._wfd = -1
        self._dir: tempfile.TemporaryDirectory | None = tempfile.TemporaryDirectory(prefix="pil-loop-")
        d = Path(self._dir.name)
        os.mkfifo(d / "pil.in")
        os.mkfifo(d / "pil.out")
        # The read end first and non-blocking: the guest's open for writing then never blocks,
        # and a dead emulator shows as end of file instead of a hang.
        self._rfd = os.open(d / "pil.out", os.O_RDONLY | os.O_NONBLOCK)
        # stderr to a file: a pipe nobody reads could fill and stall QEMU.
        self._err = open(d / "qemu.stderr", "w+b")  # closed in close()
        self._proc = subprocess.Popen(qemu_command(image.path), cwd=d, stdin=subprocess.DEVNULL,
                                      stdout=subprocess.DEVNULL, stderr=self._err)
        try:
            deadline = time.monotonic() + timeout
            while True:  # the write end opens once the guest has opened pil.in for reading
                try:
                    self._wfd = os.open(d / "pil.in", os.O_WRONLY | os.O_NONBLOCK)
                    break
                except OSError as e:
                    if e.errno != errno.ENXIO:
                        raise
                    if self._proc.poll() is not None or time.monotonic() > deadline:
                        raise self._failure("QEMU did not open pil.in") from e
                    time.sleep(0.005)
            # Blocking from here: a record is far below PIPE_BUF, so each write is whole.
            fcntl.fcntl(self._wfd, fcntl.F_SETFL, fcntl.fcntl(self._wfd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        except BaseException:
            self.close()
            raise

    def _failure(self, what: str) -> RuntimeError:
        """Stop QEMU and describe why the exchange failed (exit code, its meaning, QEMU's stderr)."""
        if self._proc.poll() is None:
            self._proc.kill()
        rc = self._proc.wait()
        self._err.seek(0)
        err = _stderr(self._err.read().decode(errors="replace"))
        return RuntimeError(f"{self.image.label}: {what} (exit code {rc}: {EXIT_CODES.get(rc, 'killed or QEMU error')})"
                            + (f": {err}" if err else ""))

    def _exchange(self, record: str) -> list[str]:
        try:
            os.write(self._wfd, record.encode())
        except BrokenPipeError as e:
            raise self._failure("QEMU closed pil.in") from e
        deadline = time.monotonic() + self.timeout
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._rfd], [], [], left)[0]:
                raise self._failure(f"no answer within {self.timeout:g} s")
            chunk = os.read(self._rfd, 65536)
            if not chunk:
                raise self._failure("QEMU closed pil.out")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode().split()

    def _values(self, fields: list[str]) -> np.ndarray:
        bits = np.array([int(v, 16) for v in fields], dtype=np.uint64)
        return Output(self.image.precision).values(bits)

    def init(self, t_F: float, meas: np.ndarray, ref: np.ndarray) -> int:
        """Initialise from the first sample; returns the status word."""
        f = self._exchange(init_record(t_F, np.asarray(meas, float), np.asarray(ref, float), self.image.precision))
        self._x = self._values(f[3:])
        return int(f[2], 16)

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        """One sample on the target: (u [V], diag in DIAG_NAMES order with status last)."""
        f = self._exchange(step_record(np.asarray(meas, float), np.asarray(ref, float), self.image.precision))
        self.ticks.append(int(f[1], 16))
        vals = self._values(f[4:])
        self._x = vals[1 + NDIAG:]
        diag = np.empty(len(control_law.DIAG_NAMES))
        diag[:-1] = vals[1:1 + NDIAG]
        diag[-1] = float(int(f[3], 16))
        return float(vals[0]), diag

    @property
    def x(self) -> np.ndarray:
        """The controller state after the last call (widened to double)."""
        return self._x.copy()

    def close(self) -> None:
        """Send the end record, wait for QEMU, remove the pipes (idempotent)."""
        if self._dir is None:
            return
        try:
            if self._proc.poll() is None:
                try:
                    if self._wfd >= 0:
                        os.write(self._wfd, _record("Q", 0, np.zeros(0), self.image.precision).encode())
                    self._proc.wait(timeout=self.timeout if self._wfd >= 0 else 0)
                except (OSError, subprocess.TimeoutExpired):
                    self._proc.kill()
                    self._proc.wait()
        finally:
            for fd in (self._wfd, self._rfd):
                if fd >= 0:
                    os.close(fd)
            self._err.close()
            self._dir.cleanup()
            self._dir = None

    def __enter__(self) -> TargetController:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------- experiment


@dataclass(frozen=True)
class Trajectory:
    """Recorded controller inputs of a SIL run (harness.sil.CController, host C library)."""

    name: str
    t_F: float
    meas: np.ndarray  # (N, 5)
    ref: np.ndarray  # (N, 4)
    u_sil: np.ndarray  # (N,): u of the SIL run
    y: np.ndarray  # (N,): plant position of the SIL run
    status: np.ndarray  # (N,) status words of the SIL run

    @property
    def n(self) -> int:
        return len(self.u_sil)


def dropped_pressure(start: int, stop: int) -> Callable[[int, np.ndarray], np.ndarray]:
    """A harness fault: p_P reads NaN for samples ``start <= k < stop`` (fallback, then recovery)."""

    def fault(k: int, meas: np.ndarray) -> np.ndarray:
        if start <= k < stop:
            meas = meas.copy()
            meas[1] = np.nan
        return meas

    return fault


def paper_run(params: Params, controller: object, duration: float, fault: Callable | None = None,
              label: str = "") -> object:
    """The paper experiment as the issue states it: sine reference, F_ext = 500 sin 0.5t, t_F = 2 s, bench sensors
    (seed 1), matched plant (harness.simulate defaults)."""
    from harness import simulate

    return simulate.simulate(params, controller, t_F=T_F, duration=duration, reference=simulate.SINE,
                             force=simulate.PAPER_FORCE, sensors=simulate.Sensors.bench(params, seed=1),
                             fault=fault, label=label)


def record(params: Params, duration: float, fault: Callable | None = None, name: str = "nominal") -> Trajectory:
    """Record the controller inputs of a SIL run of the paper experiment (proposed controller)."""
    from harness import sil

    run = paper_run(params, sil.CController("proposed", params=params), duration, fault, label=name)
    return Trajectory(name=name, t_F=T_F, meas=run.meas.copy(), ref=run.ref.copy(), u_sil=run.u.copy(),
                      y=run.x[:, 3].copy(), status=run.diag[:, -1].astype(np.int64))


@dataclass(frozen=True)
class Diff:
    """Target against host on one lockstep run.

    Relative differences are taken against each quantity's range over the run (max abs of the
    host value, per component): a difference relative to the value itself is meaningless where
    the value crosses zero.
    """

    label: str
    samples: int
    identical: bool  # every output, status and state bit equal (init included)
    mismatched_samples: int  # samples where any of u, diag, status, x differs
    status_mismatches: int  # samples whose status word differs
    max_abs_u: float  # V
    max_rel_u: float  # max |du| / max |u|
    max_rel_x: float  # max over state components of max |dx_j| / max |x_j|
    worst_x: str  # the state component of max_rel_x
    max_abs_worst_x: float  # max |dx_j| of that component (its unit)
    max_rel_diag: float  # the same over the 11 diagnostics
    worst_diag: str
    seconds: float  # wall time of the target run

    def line(self) -> str:
        if self.identical:
            return f"{self.label}: {self.samples} samples, bit for bit identical (u, diagnostics, status, state)"
        return (f"{self.label}: {self.samples} samples, {self.mismatched_samples} differ "
                f"({self.status_mismatches} in the status word); max |du| = {self.max_abs_u:.3g} V "
                f"({self.max_rel_u:.3g} of max |u|); state: max {self.max_rel_x:.3g} of its range "
                f"({self.worst_x}, {self.max_abs_worst_x:.3g}); diagnostics: max {self.max_rel_diag:.3g} "
                f"of its range ({self.worst_diag})")


def _range_rel(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column: max abs difference and that divided by max abs of ``b`` (NaN in both places is equal)."""
    a, b = np.atleast_2d(np.asarray(a, float).T).T, np.atleast_2d(np.asarray(b, float).T).T
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, np.abs(a - b))
    d = np.where(np.isnan(d), np.inf, d)  # NaN on one side only: as different as it gets
    dmax = d.max(axis=0, initial=0.0)
    scale = np.nanmax(np.where(np.isfinite(b), np.abs(b), np.nan), axis=0, initial=0.0)
    rel = np.where(dmax == 0, 0.0, dmax / np.where(scale > 0, scale, np.inf))
    return dmax, rel


def compare(tgt: Output, host: Output, label: str, seconds: float = math.nan) -> Diff:
    """Compare a target run with the host run of the same inputs, bit for bit and by value.

    Parameters
    ----------
    tgt, host : Output
        The two answers to the same input file.
    label : str
        Name of the comparison in the report.
    seconds : float
        Wall time of the target run, reported alongside.

    Returns
    -------
    Diff
    """
    if tgt.out.shape != host.out.shape:
        raise RuntimeError(f"{label}: {len(tgt.out)} target samples, {len(host.out)} host samples")
    same = ((tgt.out == host.out).all(axis=1) & (tgt.x == host.x).all(axis=1) & (tgt.status == host.status))
    identical = bool(same.all()) and tgt.init_status == host.init_status and bool((tgt.init_x == host.init_x).all())
    du, ru = _range_rel(tgt.u, host.u)
    dx, rx = _range_rel(tgt.values(tgt.x), host.values(host.x))
    _, rd = _range_rel(tgt.values(tgt.out[:, 1:]), host.values(host.out[:, 1:]))
    jx, jd = int(np.argmax(rx)), int(np.argmax(rd))
    return Diff(label, len(same), identical, int((~same).sum()), int((tgt.status != host.status).sum()),
                float(du[0]), float(ru[0]), float(rx[jx]), control_law.STATE_NAMES[jx], float(dx[jx]),
                float(rd[jd]), control_law.DIAG_NAMES[jd], seconds)


@dataclass(frozen=True)
class Counts:
    """Instructions per step call on the target (one trajectory, one build)."""

    label: str
    per_tick: float  # instructions per SysTick tick (calibrated)
    reps: int
    insns: np.ndarray  # (N,) instructions per step, +/- 2 per_tick / reps
    status: np.ndarray  # (N,)
    init_insns: int  # init, one call: +/- per_tick

    @property
    def resolution(self) -> float:
        return 2.0 * self.per_tick / self.reps

    def normal(self) -> np.ndarray:
        return self.insns[(self.status & OFF_NOMINAL) == 0]


def count(image: Image, traj: Trajectory, reps: int, timeout: float = 600.0) -> Counts:
    """Instruction counts of every step of ``traj`` on the target (``reps`` repetitions per sample)."""
    calib_n = 1_000_000  # 2e6 instructions: 50000 ticks if one tick is 40 instructions
    out = run_batch(image, records(traj.t_F, traj.meas, traj.ref, image.precision, reps=reps, calibrate=calib_n),
                    timeout)
    if out.calib_ticks <= 0:
        raise RuntimeError(f"{image.label}: SysTick did not count (calibration read {out.calib_ticks} ticks)")
    per_tick = 2.0 * calib_n / out.calib_ticks
    insns = np.rint((out.ticks - out.base) * per_tick / reps).astype(np.int64)
    return Counts(image.label, per_tick, reps, insns, out.status, int(round(out.init_ticks * per_tick)))


@dataclass(frozen=True)
class Loop:
    """Closed loop through the target against the SIL run."""

    label: str
    samples: int
    max_dy: float  # m: max |y_pil - y_sil|
    max_du: float  # V
    identical: bool  # u and plant trajectory bit for bit
    seconds: float  # wall time of the PIL closed loop


def closed_loop(params: Params, image: Image, duration: float) -> Loop:
    """Paper experiment with the step on the target and harness.simulate's plant on the host, against SIL."""
    from harness import sil

    t0 = time.perf_counter()
    with TargetController(image) as tc:
        run_pil = paper_run(params, tc, duration, label="pil")
    seconds = time.perf_counter() - t0
    if image.precision == "double":
        ref_ctrl: object = sil.CController(KIND[image.prefix], params=params)
    else:
        from codegen import single

        ref_ctrl = single.FloatCController(KIND[image.prefix], fb=single.emit(params))
    run_sil = paper_run(params, ref_ctrl, duration, label="sil")
    dy = np.abs(run_pil.x[:, 3] - run_sil.x[:, 3])
    du = np.abs(run_pil.u - run_sil.u)
    identical = bool(np.array_equal(run_pil.u, run_sil.u) and np.array_equal(run_pil.x, run_sil.x))
    return Loop(image.label, len(run_pil.u), float(dy.max()), float(du.max()), identical, seconds)


# -------------------------------------------------------------------------------------------- main


@dataclass
class Results:
    """Everything ``python -m codegen.pil`` measures."""

    lockstep: list[Diff] = field(default_factory=list)
    host_vs_sil: list[str] = field(default_factory=list)
    counts: list[Counts] = field(default_factory=list)
    loops: list[Loop] = field(default_factory=list)
    trajectories: list[Trajectory] = field(default_factory=list)
    fused: dict[str, int] = field(default_factory=dict)  # image label -> fused multiply-add instructions
    sources: dict[str, str] = field(default_factory=dict)  # "pt3sm double" -> digest of the compiled sources
    build_seconds: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)


def lockstep(images: dict[tuple, Image], traj: Trajectory, prefix: str, precision: str,
             contract: str = "off", timeout: float = 300.0) -> tuple[Diff, Output, Output]:
    """Target (``contract``) against host (always ``off``) on one trajectory."""
    text = records(traj.t_F, traj.meas, traj.ref, precision)
    t0 = time.perf_counter()
    tgt = run_batch(images[(prefix, precision, "target", contract)], text, timeout)
    seconds = time.perf_counter() - t0
    host = run_batch(images[(prefix, precision, "host", "off")], text, timeout)
    fma = "" if contract == "off" else f", target -ffp-contract={contract}"
    return compare(tgt, host, f"{prefix} {precision}{fma} ({traj.name})", seconds), tgt, host


def run_all(params: Params, duration: float = 3.0, fault_duration: float = 4.0, loop_duration: float = 3.0,
            reps: int = 40, prefixes: Sequence[str] = PREFIXES) -> Results:
    """The whole PIL campaign (what ``make pil`` runs)."""
    res = Results()
    t0 = time.perf_counter()
    specs = [(p, prec, side, "off") for p in prefixes for prec in PRECISIONS for side in ("target", "host")]
    specs += [(p, "float", "target", "fast") for p in prefixes]
    images = build_images(specs)
    res.build_seconds = time.perf_counter() - t0
    for spec, img in images.items():
        key = f"{img.prefix} {img.precision}"
        if res.sources.setdefault(key, img.sources) != img.sources:
            raise RuntimeError(f"{key}: the sources changed while the images were built; run again")
        if spec[1] == "float" and spec[2] == "target":
            res.fused[img.label] = fused_count(img)

    t0 = time.perf_counter()
    nominal = record(params, duration)
    # A dropped pressure sensor for 0.2 s after t_F: fallback samples, then the recovery law and a re-plan.
    k0 = int(round(2.5 / params.controller.Ts))
    faulty = record(params, fault_duration, dropped_pressure(k0, k0 + 200), name="p_P dropped 2.5-2.7 s")
    res.trajectories = [nominal, faulty]
    res.timings["record (SIL runs)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    for traj in res.trajectories:
        for p in prefixes:
            for prec in PRECISIONS:
                d, _, host = lockstep(images, traj, p, prec)
                res.lockstep.append(d)
                if prec == "double" and p == "pt3sm":
                    same = bool(np.array_equal(host.u, traj.u_sil) and np.array_equal(host.status, traj.status))
                    res.host_vs_sil.append(f"host driver vs harness.sil (build/gcc/libpneu3smc.so), {traj.name}: "
                                           f"u and status {'bit for bit identical' if same else 'DIFFER'}")
            res.lockstep.append(lockstep(images, traj, p, "float", "fast")[0])
    res.timings["lockstep"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    for prec in PRECISIONS:
        for traj in res.trajectories:
            c = count(images[("pt3sm", prec, "target", "off")], traj, reps)
            res.counts.append(Counts(f"{c.label} ({traj.name})", c.per_tick, c.reps, c.insns, c.status, c.init_insns))
    res.timings["instruction counts"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    for prec in PRECISIONS:
        res.loops.append(closed_loop(params, images[("pt3sm", prec, "target", "off")], loop_duration))
    res.timings["closed loops (PIL + SIL)"] = time.perf_counter() - t0
    return res


def _us(insns: float) -> str:
    return f"{insns / CLOCK_HZ * 1e6:.1f} us"


def _bit_census(traj: Trajectory) -> str:
    """``FALLBACK 200 samples (first 2500), ...`` for the off-nominal bits a trajectory contains."""
    parts = []
    for bit in (control_law.STATUS_FALLBACK, control_law.STATUS_RECOVERY, control_law.STATUS_REPLAN,
                control_law.STATUS_SATURATED, control_law.STATUS_CONTACT):
        idx = np.nonzero(traj.status & bit)[0]
        if idx.size:
            parts.append(f"{STATUS_NAMES[bit]} {idx.size} from sample {idx[0]}")
    return ", ".join(parts) or "none off-nominal"


def _init_lines(res: Results) -> list[str]:
    dbl = [c for c in res.counts if " double " in c.label]
    if not dbl:
        return []
    c = dbl[0]
    ratio = c.init_insns / float(np.median(c.normal()))
    return [f"Init runs once: its count is one call (+/- {c.per_tick:g} instructions). In double it costs "
            f"{ratio:.1f} steps, {_us(c.init_insns)} at one instruction per cycle ({c.init_insns / CLOCK_HZ * 1e5:.0f} "
            "% of the 1 ms period, before any wait state): call `pt3sm_init` before the sampling interrupt is "
            "enabled, not inside it."]


def count_rows(res: Results) -> list[str]:
    """Markdown rows of the instruction counts, normal and worst path per precision."""
    rows = ["| build | normal path: median / max [insns] | worst path [insns] (status) | init [insns] "
            "| ESTIMATE at 168 MHz, CPI 1: normal median / worst |",
            "|---|---:|---:|---:|---:|"]
    for prec in PRECISIONS:
        cs = [c for c in res.counts if f" {prec} " in c.label]
        if not cs:
            continue
        normal = np.concatenate([c.normal() for c in cs])
        allx = np.concatenate([c.insns for c in cs])
        alls = np.concatenate([c.status for c in cs])
        k = int(np.argmax(allx))
        med = float(np.median(normal))
        rows.append(f"| pt3sm {prec} | {med:.0f} / {normal.max()} | {allx[k]} ({status_names(int(alls[k]))}) | "
                    f"{cs[0].init_insns} | {_us(med)} / {_us(allx[k])} ({allx[k] / CLOCK_HZ * 1e3 * 100:.1f} % "
                    f"of 1 ms) |")
    return rows


def path_rows(res: Results) -> list[str]:
    """Instruction counts by path (status class) on the fault trajectory."""
    rows = ["| build | path | samples | min | median | max |", "|---|---|---:|---:|---:|---:|"]
    classes = (("normal (no fallback/recovery/saturation bits)", lambda s: (s & OFF_NOMINAL) == 0),
               ("FALLBACK", lambda s: (s & control_law.STATUS_FALLBACK) != 0),
               ("RECOVERY", lambda s: (s & control_law.STATUS_RECOVERY) != 0),
               ("REPLAN", lambda s: (s & control_law.STATUS_REPLAN) != 0))
    for c in res.counts:
        for name, sel in classes:
            m = sel(c.status)
            if m.any():
                v = c.insns[m]
                rows.append(f"| {c.label} | {name} | {int(m.sum())} | {v.min()} | {np.median(v):.0f} | {v.max()} |")
    return rows


def summary_lines(res: Results) -> list[str]:
    """The figures as plain lines (what ``make pil`` prints)."""
    lines = ["Lockstep (target vs x86-64 host build, same input table):"]
    lines += [f"  {d.line()}" for d in res.lockstep]
    lines += [f"  {s}" for s in res.host_vs_sil]
    lines.append("Instructions per step on the target (QEMU -icount shift=0, SysTick; instructions, not cycles):")
    for c in res.counts:
        n = c.normal()
        k = int(np.argmax(c.insns))
        lines.append(f"  {c.label}: normal median {np.median(n):.0f} (max {n.max() if n.size else 'n/a'}), worst "
                     f"{c.insns[k]} at sample {k} ({status_names(int(c.status[k]))}); init {c.init_insns}; "
                     f"{c.per_tick:g} insns/tick, +/-{c.resolution:g}")
    worst = max((int(c.insns.max()) for c in res.counts if " double " in c.label), default=0)
    if worst:
        lines.append(f"  ESTIMATE at {CLOCK_HZ / 1e6:g} MHz, one instruction per cycle (a lower bound on time): "
                     f"double worst {_us(worst)}; float worst "
                     f"{_us(max(int(c.insns.max()) for c in res.counts if ' float ' in c.label))}")
    lines.append("Closed loop through the target (harness plant on the host, one exchange per sample) vs SIL:")
    for lp in res.loops:
        lines.append(f"  {lp.label}: {lp.samples} samples, max |y_pil - y_sil| = {lp.max_dy:.3g} m, max |du| = "
                     f"{lp.max_du:.3g} V, {'bit for bit identical' if lp.identical else 'NOT identical'}; "
                     f"{lp.seconds:.1f} s wall")
    lines.append(f"Runtimes: build {res.build_seconds:.1f} s (cached when unchanged); "
                 + ", ".join(f"{k} {v:.1f} s" for k, v in res.timings.items()))
    return lines


def report(res: Results) -> str:
    """The docs/pil_report.md text."""
    tool = lambda cmd: subprocess.run(cmd, capture_output=True, text=True).stdout.splitlines()[0]  # noqa: E731
    qemu_v, arm_v, host_v = tool([QEMU, "--version"]), tool([target.ARM_CC, "--version"]), tool([HOST_CC, "--version"])
    nom, flt = res.trajectories
    fast = [d for d in res.lockstep if "fast" in d.label]
    lines = [
        "# Processor-in-the-loop: the shipped step on an emulated Cortex-M4F",
        "",
        "Generated by `python -m codegen.pil` (`make pil`, codegen/pil.py); do not edit by hand.",
        "",
        f"Emulator: `{qemu_v}`, machine `{MACHINE}` (Cortex-M4 with the single-precision FPU, fpv4-sp-d16). "
        f"Cross compiler: `{arm_v}`, newlib with rdimon semihosting. Host: `{host_v}`, x86-64.",
        "",
        "## What runs",
        "",
        "- Target image: the controller's translation unit compiled with the flags of `codegen.target` "
        f"(`{' '.join(_controller_flags('target', 'double', 'off'))}`; float adds "
        f"`{' '.join(target.FLOAT_EXTRA)}`), linked with `codegen/pil/startup.c` (vector table, .data/.bss, "
        "FPU on), `codegen/pil/link.ld` (code at 0x0, RAM at 0x20000000) and `codegen/pil/driver.c`.",
        "- Host image: the same driver and controller compiled with gcc "
        f"`{' '.join(_controller_flags('host', 'double', 'off'))}` (float adds `-Wdouble-promotion "
        "-Wfloat-conversion`, codegen.single's flags).",
        "- Sources: double = generated/ (committed), float = build/float/ from `codegen.single.emit()`; "
        "sha256 of the .c, .h and _kernel.inc compiled: "
        + ", ".join(f"{k} `{v}`" for k, v in sorted(res.sources.items())) + ".",
        "- Inputs: the controller inputs (meas[5], ref[4] per sample; t_F = 2 s) recorded from a SIL run "
        "(`harness.sil.CController`, host C library) of the paper experiment: sine reference 0.04 sin t, "
        "F_ext = 500 sin 0.5t, matched plant, bench sensors `Sensors.bench(params, seed=1)` (noisy y and "
        "pressures; v and a are NaN, which the ESO configuration does not read). "
        f"Trajectories: **nominal**, {nom.n} samples; **{flt.name}**, {flt.n} samples (p_P = NaN for 200 samples; "
        f"status bits seen in the SIL run: {_bit_census(flt)}). Both controllers get the same tables (the proposed "
        "controller's loop): for ism3 an open-loop input sequence, which is what a lockstep of the arithmetic needs.",
        "- Exchange: semihosting file I/O; every real as its IEEE-754 bit pattern in hex (exact, NaN included). "
        "Lockstep: the whole table in one file. Closed loop: `pil.in`/`pil.out` are named pipes, one record "
        "each way per sample.",
        "",
        "## Lockstep",
        "",
        "Every sample: u, the 11 diagnostics, the status word and the whole state vector x after the step "
        "(and the state after init), target against host, bit for bit.",
        "",
        "| run | samples | verdict | samples differing (status) | max abs du [V] | du / max abs u "
        "| state: max diff / range (component) | diagnostics: max diff / range (field) |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for d in res.lockstep:
        verdict = "**bit for bit**" if d.identical else "differs"
        lines.append(f"| {d.label} | {d.samples} | {verdict} | {d.mismatched_samples} ({d.status_mismatches}) | "
                     f"{d.max_abs_u:.3g} | {d.max_rel_u:.3g} | {d.max_rel_x:.3g}"
                     f"{f' ({d.worst_x})' if d.max_rel_x else ''} | {d.max_rel_diag:.3g}"
                     f"{f' ({d.worst_diag})' if d.max_rel_diag else ''} |")
    lines += ["", *[f"- {s}." for s in res.host_vs_sil], ""]
    lines += [
        "Double runs entirely in libgcc's soft-float routines on this FPU (single precision only), which round "
        "as IEEE 754 requires; newlib's sqrt, floor, fmax, fmin are exact too: hence the same bits as x86-64 SSE2. "
        "Float runs on the FPU; with `-ffp-contract=off` on both sides every operation is one correctly rounded "
        "IEEE single operation on both machines. `-ffp-contract=fast` lets the target fuse a*b+c into `vfma.f32` "
        "(one rounding instead of two), which changes the bits:",
        "",
    ]
    lines += [f"- {d.line()}" for d in fast]
    lines += ["", "Fused multiply-add instructions (vfma/vfms/vfnma/vfnms) in the float images: "
              + ", ".join(f"{k}: {v}" for k, v in res.fused.items()) + "."]
    lines += ["", "Double has nothing to contract on this FPU (no double-precision unit, so no double FMA "
              "instruction): its arithmetic is the same libgcc calls whatever -ffp-contract says.",
              "", "The shipped float flags (`-std=c99`) imply `-ffp-contract=off` in GCC; a build with "
              "`-std=gnu99` or `-ffp-contract=fast` would not match the host bit for bit.", ""]
    lines += ["## Instructions per step", "",
              "QEMU with `-icount shift=0` advances virtual time by 1 ns per executed guest instruction; SysTick "
              "(processor clock, 25 MHz in the model) then ticks once every 40 instructions (calibrated on every "
              "run with a loop of known length; QEMU 7.2 does not model the DWT cycle counter, CYCCNT reads 0). "
              "Each sample is stepped `reps` times from the same state and an "
              "empty function with the same signature is called as often, so the difference is the step's own "
              "instruction count from entry to return, to +/- 2 ticks / reps.",
              "",
              "**These are instruction counts, not cycles.** QEMU is not cycle-accurate: it does not model "
              "pipeline, flash wait states, bus contention, or the 1 to 12 cycles an instruction takes on a "
              "real Cortex-M4. The times below divide by the clock with one instruction per cycle: an **ESTIMATE**, "
              "and a lower bound, not a measurement. On an STM32F4 at 168 MHz (5 flash wait states behind the "
              "ART cache) expect more; measure with DWT CYCCNT on hardware.",
              "",
              *count_rows(res), "",
              *_init_lines(res), "",
              "By path (status bits of the step):", "", *path_rows(res), "",
              "Normal path: samples without FALLBACK, RECOVERY, REPLAN, CONTACT or SATURATED. CasADi's kernel is "
              "straight-line code with selects (c ? a : b), so the paths differ by a few percent only: where GCC "
              "turns a select into a branch it can skip the unused operand's arithmetic, and libgcc's "
              "soft-float routines take data-dependent short cuts (zeros, NaN: the FALLBACK samples carry a NaN "
              "pressure). The worst case is therefore measured, per sample: it is the worst **observed** over "
              f"{sum(t.n for t in res.trajectories)} samples (normal, fallback, recovery, re-plan), not a proven "
              "worst-case execution time (no saturation or end-stop contact occurs in these runs).", ""]
    lines += ["## Closed loop through the target", "",
              "harness.simulate's truth plant (CVODES) on the host, the step on the emulated target, one "
              "exchange per sample; the same experiment with the SIL controller (double: harness.sil.CController; "
              "float: codegen.single.FloatCController).", "",
              "| build | samples | max abs(y_pil - y_sil) [m] | max abs(u_pil - u_sil) [V] | verdict | wall time [s] |",
              "|---|---:|---:|---:|---|---:|"]
    for lp in res.loops:
        lines.append(f"| {lp.label} | {lp.samples} | {lp.max_dy:.3g} | {lp.max_du:.3g} | "
                     f"{'bit for bit' if lp.identical else 'differs'} | {lp.seconds:.1f} |")
    lines += ["", "## Runtimes", "", f"- build (all images, parallel; cached by digest): {res.build_seconds:.1f} s",
              *[f"- {k}: {v:.1f} s" for k, v in res.timings.items()], "",
              "## Commands", "", "```sh", "make pil                      # = python -m codegen.pil",
              f"{' '.join(qemu_command(Path('build/pil/target-double-pt3sm-off/pil.elf')))}",
              "# run in a directory holding pil.in (input records); the driver writes pil.out",
              ".venv/bin/python -m pytest -q tests/test_pil.py", "```", "",
              "## What PIL shows and what it does not", "",
              "- Shows: the shipped C, compiled by the cross compiler with the shipped flags, runs on the "
              "target's instruction set (Thumb-2, hard-float ABI, soft double) with newlib's math and gives the "
              "same bits as the host build and the SIL library, on normal, fallback and recovery samples, "
              "in open and closed loop; the instruction count per step and its spread.",
              "- Does not show: timing on silicon (no cycles, wait states, caches or interrupt latency), the "
              "hardware FPU's behaviour beyond QEMU's model of it (QEMU implements VFP arithmetic in software "
              "with IEEE semantics; flush-to-zero and default-NaN modes are off, as after reset), peripherals, "
              "the real sensor/valve I/O, or stack overflow (RAM is 4 MB here; see docs/target_report.md for "
              "the worst-case stack).", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m codegen.pil", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0, help="nominal lockstep trajectory [s] (1 sample per ms)")
    ap.add_argument("--fault-duration", type=float, default=4.0,
                    help="fault trajectory [s] (p_P dropped 2.5-2.7 s; >= 2.8 s, the re-plan comes at about 3.36 s)")
    ap.add_argument("--loop-duration", type=float, default=3.0, help="closed loop through the target [s]")
    ap.add_argument("--reps", type=int, default=40, help="repetitions per sample for the instruction counts")
    ap.add_argument("--no-report", action="store_true", help="print only; do not write docs/pil_report.md")
    a = ap.parse_args(argv)
    missing = missing_tools()
    if missing:
        print(f"error: {', '.join(missing)} not found (apt-get install qemu-system-arm gcc-arm-none-eabi "
              "libnewlib-arm-none-eabi gcc)", file=sys.stderr)
        return 1
    for name, v, lo in (("duration", a.duration, 0.001), ("fault-duration", a.fault_duration, 2.8),
                        ("loop-duration", a.loop_duration, 0.001)):
        if not (math.isfinite(v) and v >= lo):
            ap.error(f"--{name} = {v!r}: allowed range is [{lo:g}, inf)")
    if not 1 <= a.reps <= 1000:
        ap.error(f"--reps = {a.reps!r}: allowed range is 1 .. 1000")
    res = run_all(params_mod.load(), a.duration, a.fault_duration, a.loop_duration, a.reps)
    print("\n".join(summary_lines(res)))
    if not a.no_report:
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(report(res))
        print(f"wrote {REPORT.relative_to(ROOT)}")
    # The FMA build is expected to differ; everything else must agree to the bit.
    failed = [d.label for d in res.lockstep if not d.identical and "fast" not in d.label]
    failed += [lp.label + " closed loop" for lp in res.loops if not lp.identical]
    if failed:
        print(f"FAIL: not bit for bit: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
