"""Instructions per step on the emulated target (QEMU -icount shift=0, SysTick, an empty-call baseline)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.pil.common import OFF_NOMINAL
from codegen.pil.images import Image
from codegen.pil.protocol import records
from codegen.pil.qemu import run_batch
from harness.pil.experiment import Trajectory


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
        """Resolution of a per-step count: 2 ticks over the repetitions.

        Returns
        -------
        float
            Instructions.
        """
        return 2.0 * self.per_tick / self.reps

    def normal(self) -> np.ndarray:
        """Counts of the normal-path samples (no FALLBACK, RECOVERY, REPLAN, CONTACT or SATURATED bit).

        Returns
        -------
        numpy.ndarray
            Instructions per step.
        """
        return self.insns[(self.status & OFF_NOMINAL) == 0]


def count(image: Image, traj: Trajectory, reps: int, timeout: float = 600.0) -> Counts:
    """Instruction counts of every step of ``traj`` on the target.

    Parameters
    ----------
    image : Image
        A target image (:func:`codegen.pil.images.build_image`).
    traj : Trajectory
        The inputs.
    reps : int
        Repetitions per sample (1 .. 1000): the resolution is 2 ticks / reps.
    timeout : float
        Seconds before the QEMU run is killed.

    Returns
    -------
    Counts
        Instructions per step [instructions], the status words and the init's count.
    """
    calib_n = 1_000_000  # 2e6 instructions: 50000 ticks if one tick is 40 instructions
    out = run_batch(image, records(traj.t_F, traj.meas, traj.ref, image.precision, reps=reps, calibrate=calib_n),
                    timeout)
    if out.calib_ticks <= 0:
        raise RuntimeError(f"{image.label}: SysTick did not count (calibration read {out.calib_ticks} ticks)")
    per_tick = 2.0 * calib_n / out.calib_ticks
    insns = np.rint((out.ticks - out.base) * per_tick / reps).astype(np.int64)
    return Counts(image.label, per_tick, reps, insns, out.status, int(round(out.init_ticks * per_tick)))

