"""Running an image: QEMU (semihosting) or the host executable, batch or one exchange per sample over FIFOs."""

from __future__ import annotations

import errno
import fcntl
import os
import select
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from codegen.pil.common import NDIAG, NX, QEMU, QEMU_ARGS
from codegen.pil.images import Image
from codegen.pil.protocol import Output, _record, init_record, parse_output, step_record
from design import control_law

# Exit codes of the driver and start-up (codegen/pil/driver.c, startup.c).
EXIT_CODES = {3: "cannot open pil.in", 4: "cannot open pil.out", 5: "input ended without Q", 6: "malformed record",
              7: "unknown record type", 8: "write to pil.out failed", 99: "processor fault (Default_Handler)"}


def _stderr(text: str) -> str:
    """QEMU's stderr without the board's unconditional "nic lan9118.0 has no peer" warning (no network here)."""
    return "\n".join(line for line in text.strip().splitlines() if "has no peer" not in line)


def qemu_command(elf: Path) -> list[str]:
    """The QEMU command line for one ELF.

    Parameters
    ----------
    elf : Path
        A target image.

    Returns
    -------
    list of str
    """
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
        """Initialise from the first sample (the library's default parameters), as ``CController.init``.

        Parameters
        ----------
        t_F, meas, ref : float, numpy.ndarray, numpy.ndarray
            As in :func:`init_record` (its units: t_F [s], meas[5], ref[4]).

        Returns
        -------
        int
            The init's status word.
        """
        f = self._exchange(init_record(t_F, np.asarray(meas, float), np.asarray(ref, float), self.image.precision))
        self._x = self._values(f[3:])
        return int(f[2], 16)

    def step(self, meas: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
        """One sample on the target, as ``CController.step``.

        Parameters
        ----------
        meas, ref : numpy.ndarray
            As in :func:`step_record` (meas[5], ref[4], units there).

        Returns
        -------
        u : float
            Valve voltage [V].
        diag : numpy.ndarray
            The diagnostics in DIAG_NAMES order (their units), status word (as float) last.
        """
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
        """The controller state after the last call.

        Returns
        -------
        numpy.ndarray
            STATE_NAMES order (their units), widened to double.
        """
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

