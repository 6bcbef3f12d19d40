"""Images of driver + controller: cross-compiled for QEMU's Cortex-M4F or compiled for the host, cached by digest."""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from codegen import build, target
from codegen.generate import GENERATED
from codegen.pil.common import HOST_CC, NX, PIL_DIR, PIL_SRC, PRECISIONS, PREFIXES
from design.params import Params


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
        """``pt3sm float target, -ffp-contract=fast``: how the report names the image.

        Returns
        -------
        str
        """
        fma = "" if self.contract == "off" else f", -ffp-contract={self.contract}"
        return f"{self.prefix} {self.precision} {self.side}{fma}"


_float_src: Path | None = None


def float_sources(params: Params | None = None) -> Path:
    """build/float/ as :func:`codegen.single.emit` writes it (once per process).

    Parameters
    ----------
    params : Params, optional
        Parameters to emit for (forces a new emit); default: the cached build of design/actuator.toml.

    Returns
    -------
    Path
        The float source directory.
    """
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
    defines = (f"-DPIL_PREFIX={prefix}", f'-DPIL_HEADER="{prefix}.h"', f"-DPIL_REAL={precision}",
               f"-DPIL_NX={NX}", f"-DPIL_HEADER_NX={prefix.upper()}_NX")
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
    """Fused multiply-add instructions (``vfma``, ``vfms``, ``vfnma``, ``vfnms``) in a target image.

    Parameters
    ----------
    image : Image
        A target image.

    Returns
    -------
    int
    """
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

