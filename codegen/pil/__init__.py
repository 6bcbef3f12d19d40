"""Processor-in-the-loop, the target side: building and running the shipped step on an emulated Cortex-M4F.

``python -m harness.pil`` (``harness/pil/``: the recorded trajectories, lockstep, closed loop,
counts, the report and the CLI) drives what this package builds and runs.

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

The package, one concept per module:

- :mod:`codegen.pil.common`: tools, paths, record sizes, status names;
- :mod:`codegen.pil.images`: building the target and host images (cached by digest);
- :mod:`codegen.pil.protocol`: the driver's records and answers (bit patterns in hex);
- :mod:`codegen.pil.qemu`: running an image, batch or one exchange per sample (FIFOs);
- in the harness layer (they run the host-side plant and the SIL controller): :mod:`harness.pil.experiment`
  (the recorded SIL trajectories), :mod:`harness.pil.compare` (lockstep, closed loop),
  :mod:`harness.pil.counts` (instructions per step), :mod:`harness.pil.campaign` (everything ``make pil``
  runs), :mod:`harness.pil.report` (docs/pil_report.md), :mod:`harness.pil.cli` (``python -m harness.pil``).

C sources next to them: ``driver.c`` (the same on target and host), ``startup.c`` and
``link.ld`` (the bare-metal image).
"""

from __future__ import annotations

from codegen.pil.common import (
                                CLOCK_HZ,
                                HOST_CC,
                                KIND,
                                MACHINE,
                                NDIAG,
                                NIN,
                                NX,
                                OFF_NOMINAL,
                                PIL_DIR,
                                PIL_SRC,
                                PRECISIONS,
                                PREFIXES,
                                QEMU,
                                QEMU_ARGS,
                                REPORT,
                                STATUS_NAMES,
                                T_F,
                                missing_tools,
                                status_names,
)
from codegen.pil.images import Image, build_image, build_images, float_sources, fused_count
from codegen.pil.protocol import Output, init_record, parse_output, records, step_record
from codegen.pil.qemu import EXIT_CODES, TargetController, qemu_command, run_batch

__all__ = [
    "CLOCK_HZ", "EXIT_CODES", "HOST_CC", "KIND", "MACHINE", "NDIAG", "NIN", "NX", "OFF_NOMINAL", "PIL_DIR", "PIL_SRC",
    "PRECISIONS", "PREFIXES", "QEMU", "QEMU_ARGS", "REPORT", "STATUS_NAMES", "T_F", "EXIT_CODES", "Image", "Output",
    "TargetController", "build_image", "build_images", "float_sources", "fused_count", "init_record",
    "missing_tools", "parse_output", "qemu_command", "records", "run_batch", "status_names", "step_record",
]
