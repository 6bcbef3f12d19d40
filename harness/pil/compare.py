"""Target against host (lockstep) and against the SIL controller (closed loop through the target)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from codegen.pil.common import KIND
from codegen.pil.images import Image
from codegen.pil.protocol import Output, records
from codegen.pil.qemu import TargetController, run_batch
from design import control_law
from design.params import Params
from harness.pil.experiment import Trajectory, host_controller, paper_run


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
        """The comparison in one line.

        Returns
        -------
        str
        """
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
class Loop:
    """Closed loop through the target against the SIL run."""

    label: str
    samples: int
    max_dy: float  # m: max |y_pil - y_sil|
    max_du: float  # V
    identical: bool  # u and plant trajectory bit for bit
    seconds: float  # wall time of the PIL closed loop


def closed_loop(params: Params, image: Image, duration: float) -> Loop:
    """Paper experiment with the step on the target and harness.simulate's plant on the host, against SIL.

    The SIL reference is the same library on the host: ``harness.sil.CController`` in double,
    ``codegen.single.controller`` in float.

    Parameters
    ----------
    params : Params
        Loaded parameters.
    image : Image
        A target image.
    duration : float
        Length of the run [s].

    Returns
    -------
    Loop
        max abs(dy) [m], max abs(du) [V], whether the runs are bit for bit identical, wall time [s].
    """
    t0 = time.perf_counter()
    with TargetController(image) as tc:
        run_pil = paper_run(params, tc, duration, label="pil")
    seconds = time.perf_counter() - t0
    ref_ctrl = host_controller(params, KIND[image.prefix], image.precision)
    run_sil = paper_run(params, ref_ctrl, duration, label="sil")
    dy = np.abs(run_pil.x[:, 3] - run_sil.x[:, 3])
    du = np.abs(run_pil.u - run_sil.u)
    identical = bool(np.array_equal(run_pil.u, run_sil.u) and np.array_equal(run_pil.x, run_sil.x))
    return Loop(image.label, len(run_pil.u), float(dy.max()), float(du.max()), identical, seconds)



def lockstep(images: dict[tuple, Image], traj: Trajectory, prefix: str, precision: str,
             contract: str = "off", timeout: float = 300.0) -> tuple[Diff, Output, Output]:
    """Target (``contract``) against host (always ``off``) on one trajectory.

    Parameters
    ----------
    images : dict
        ``{(prefix, precision, side, contract): Image}`` (:func:`codegen.pil.images.build_images`).
    traj : Trajectory
        The inputs.
    prefix : str
        Controller prefix.
    precision : str
        "double" or "float".
    contract : str
        The target image's ``-ffp-contract`` ("off" or "fast").
    timeout : float
        Seconds before a run is killed.

    Returns
    -------
    diff : Diff
        The comparison.
    target, host : Output
        The two answers.
    """
    text = records(traj.t_F, traj.meas, traj.ref, precision)
    t0 = time.perf_counter()
    tgt = run_batch(images[(prefix, precision, "target", contract)], text, timeout)
    seconds = time.perf_counter() - t0
    host = run_batch(images[(prefix, precision, "host", "off")], text, timeout)
    fma = "" if contract == "off" else f", target -ffp-contract={contract}"
    return compare(tgt, host, f"{prefix} {precision}{fma} ({traj.name})", seconds), tgt, host

