"""What a run's metrics are and when a run fails: the metric columns, the failure categories and
the acceptance criteria over a table."""

from __future__ import annotations

import math

from harness import fastsim as fs
from harness.campaign.storage import Rows

# Failure: max |sigma| after t_F above this: the bench criterion (>= PASS_FRACTION of the runs
# within 1 mm after t_F, none beyond the stroke, none non-finite, no simulator failure).
FAIL_MAX_SIGMA = 1e-3  # m
PASS_FRACTION = 0.99
# A campaign with seal friction and its retuned controller (friction "static", "mixed"): the accuracy a real
# cylinder must reach, max |sigma| after t_F + 0.1 s (the paper's settling margin), for PASS_FRACTION of the runs.
REAL_MAX_SIGMA = 2e-4  # m
METRIC_COLUMNS = ("sigma_tF", "xs_tF_norm", "max_sigma_after_tF", "max_sigma_after_tF_0.1", "rms_sigma_after_tF",
                  "total_variation_u", "energy_u2", "time_saturated", "time_phi_floor", "p_min", "p_max",
                  "y_absmax", "n_nonfinite")
# The simulator-failure record of each run (harness.fastsim: FastRun.metrics); in the table, not in the
# percentile summary (a failed run's metrics are NaN, and these are mostly 0 / NaN).
SIM_FAIL_COLUMNS = ("n_sim_fail", "t_sim_fail", "sim_fail_bits")
METRIC_UNITS = {"sigma_tF": "m", "xs_tF_norm": "1 (mixed SI)", "max_sigma_after_tF": "m",
                "max_sigma_after_tF_0.1": "m", "rms_sigma_after_tF": "m", "total_variation_u": "V",
                "energy_u2": "V^2 s", "time_saturated": "s", "time_phi_floor": "s", "p_min": "Pa", "p_max": "Pa",
                "y_absmax": "m", "n_nonfinite": "samples", "n_sim_fail": "samples", "t_sim_fail": "s",
                "sim_fail_bits": "1"}


# Failure categories, in the order classify tests them (a run gets the first that applies). A simulator
# failure comes first: its other metrics are NaN, and a blown-up |y| is not a stroke the controller made.
FAILURES = ("simulator failure", "beyond stroke", "non-finite controller output", "max error after t_F")


def classify(m: dict[str, float], y_max: float) -> str:
    """Failure reason of one run, ``"<one of FAILURES>: <detail>"`` ('' when the run passed).

    Parameters
    ----------
    m : dict
        ``harness.fastsim.FastRun.metrics()`` of the run.
    y_max : float
        Stroke limit [m] (``params.domain.y_max``).

    Returns
    -------
    str
        The reason; ``"simulator failure: ..."`` (the plant integration broke, see
        ``harness.fastsim.SIM_FAIL_CRITERIA``) is tested before every other category.
    """
    if m["sim_failure"] > 0 or m["n_sim_fail"] > 0:
        return (f"simulator failure: {fs.describe_sim_fail(m['sim_fail_bits'])} at t = {m['t_sim_fail']:.3f} s "
                f"({m['n_sim_fail']:.0f} samples, {m['n_nonfinite']:.0f} non-finite)")
    if m["y_absmax"] > y_max:
        return f"beyond stroke: |y| reached {m['y_absmax'] * 1e3:.1f} mm > {y_max * 1e3:.0f} mm"
    if not (math.isfinite(m["energy_u2"]) and math.isfinite(m["total_variation_u"])):
        # why: the plant state is checked by the simulator; this is the controller's own output
        return "non-finite controller output: u was NaN or +/-Inf"
    if m["max_sigma_after_tF"] > FAIL_MAX_SIGMA:  # NaN (run ends before t_F) does not fail
        return f"max error after t_F: {m['max_sigma_after_tF'] * 1e3:.2f} mm > {FAIL_MAX_SIGMA * 1e3:.0f} mm"
    return ""


def failure_counts(table: Rows) -> dict[str, int]:
    """Runs per :data:`FAILURES` category (every category, 0 included), from the rows' ``reason``."""
    counts = dict.fromkeys(FAILURES, 0)
    for r in table:
        if r["failed"]:
            k = r["reason"].split(":")[0]
            counts[k] = counts.get(k, 0) + 1
    return counts


def criteria(table: Rows, real: bool = False) -> list[tuple[str, bool, str]]:
    """The campaign's acceptance criteria on the rows: (criterion, passed, measured count).

    Within 1 mm counts the runs that did not fail (any category: a simulator failure or a run beyond
    the stroke is not within the bound either); non-finite counts a non-finite controller output or a
    non-finite plant state at any sample. ``real`` (a campaign with seal friction) adds the
    :data:`REAL_MAX_SIGMA` criterion after t_F + 0.1 s, counted the same way (a failed run is not within).
    """
    n = len(table)
    counts = failure_counts(table)
    ok = sum(not r["failed"] for r in table)
    nonfinite = sum(r["reason"].startswith(FAILURES[2]) or (math.isfinite(r["n_nonfinite"]) and r["n_nonfinite"] > 0)
                    for r in table)
    frac = ok / n if n else float("nan")
    return [
        (f">= {100 * PASS_FRACTION:g} % of the runs within {FAIL_MAX_SIGMA * 1e3:g} mm after t_F",
         frac >= PASS_FRACTION, f"{ok} / {n} = {100.0 * frac:.1f} %"),
        ("0 runs beyond the stroke", counts[FAILURES[1]] == 0, f"{counts[FAILURES[1]]}"),
        ("0 runs non-finite (controller output or plant state)", nonfinite == 0, f"{nonfinite}"),
        ("0 simulator failures", counts[FAILURES[0]] == 0, f"{counts[FAILURES[0]]}"),
    ] + ([_real_criterion(table)] if real else [])


def _real_criterion(table: Rows) -> tuple[str, bool, str]:
    n = len(table)
    ok = sum(not r["failed"] and math.isfinite(r["max_sigma_after_tF_0.1"])
             and r["max_sigma_after_tF_0.1"] <= REAL_MAX_SIGMA for r in table)
    frac = ok / n if n else float("nan")
    return (f">= {100 * PASS_FRACTION:g} % of the runs within {REAL_MAX_SIGMA * 1e3:g} mm after t_F + 0.1 s "
            "(seal friction, controller retuned)", frac >= PASS_FRACTION, f"{ok} / {n} = {100.0 * frac:.1f} %")
