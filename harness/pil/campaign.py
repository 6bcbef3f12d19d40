"""The whole PIL campaign (what ``make pil`` runs): images, trajectories, lockstep, counts, closed loops."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from codegen.pil.common import PRECISIONS, PREFIXES
from codegen.pil.images import build_images, fused_count
from design.params import Params
from harness.pil.compare import Diff, Loop, closed_loop, lockstep
from harness.pil.counts import Counts, count
from harness.pil.experiment import Trajectory, dropped_pressure, record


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



def run_all(params: Params, duration: float = 3.0, fault_duration: float = 4.0, loop_duration: float = 3.0,
            reps: int = 40, prefixes: Sequence[str] = PREFIXES) -> Results:
    """The whole PIL campaign (what ``make pil`` runs).

    Parameters
    ----------
    params : Params
        Loaded parameters.
    duration : float
        Nominal lockstep trajectory [s].
    fault_duration : float
        Fault trajectory [s] (p_P dropped 2.5-2.7 s).
    loop_duration : float
        Closed loop through the target [s].
    reps : int
        Repetitions per sample of the instruction counts.
    prefixes : sequence of str
        Controllers of the lockstep.

    Returns
    -------
    Results
    """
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

