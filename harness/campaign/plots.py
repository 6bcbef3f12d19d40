"""The campaign's figures: metric histograms and the worst runs' trajectories (re-simulated)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness.campaign.draws import CampaignConfig, draw
from harness.campaign.failures import FAIL_MAX_SIGMA, FAILURES, METRIC_COLUMNS, METRIC_UNITS
from harness.campaign.run import simulate, worker_sim
from harness.campaign.storage import Rows, column


def plot_histograms(table: Rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [c for c in METRIC_COLUMNS if c != "n_nonfinite"]
    nc = 4
    nr = math.ceil(len(cols) / nc)
    fig, axes = plt.subplots(nr, nc, figsize=(4 * nc, 2.8 * nr))
    for ax, col in zip(axes.ravel(), cols, strict=False):
        v = column(table, col).astype(float)
        v = v[np.isfinite(v)]
        unit = METRIC_UNITS[col]
        if unit == "Pa":  # why: pressures read better in bar
            v, unit = v / 1e5, "bar"
        if unit == "m" and col != "y_absmax" and v.size and (v > 0).all() and v.max() > 100 * v.min():
            # why log: the errors span um (most runs) to cm (failures); a linear axis hides the threshold
            ax.hist(v, bins=np.logspace(np.log10(v.min()), np.log10(v.max()), 40), color="C0")
            ax.set_xscale("log")
        else:
            ax.hist(v, bins=40, color="C0")
        if col == "max_sigma_after_tF":
            ax.axvline(FAIL_MAX_SIGMA, color="C3", ls="--", label="failure threshold")
            ax.legend(fontsize=7)
        ax.set_title(f"{col} [{unit}]", fontsize=9)
    for ax in axes.ravel()[len(cols):]:
        ax.axis("off")
    fig.suptitle(f"{len(table)} runs", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_worst(table: Rows, cfg: CampaignConfig, lib: str, p0: dict[str, list[float]], path: Path, params,
               k: int = 4) -> list[int]:
    """Re-simulate the k runs with the largest max abs(sigma) after t_F (deterministic) and plot them.

    Simulator failures rank last (their metrics are NaN; the summary lists them).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim = worker_sim(lib)
    key = np.nan_to_num(column(table, "max_sigma_after_tF").astype(float), nan=np.inf)
    # why: a simulator failure's metrics are NaN, not large; it is listed in the summary, not ranked here
    key[np.array([str(r["reason"]).startswith(FAILURES[0]) for r in table], dtype=bool)] = -np.inf
    worst = [int(table[j]["index"]) for j in np.argsort(-key, kind="stable")[:k]]
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for j, i in enumerate(worst):
        spec = draw(cfg, i, params)
        r = simulate(sim, spec, p0, cfg, params)
        lab = (f"#{i}: t_F={spec.t_F:g}, {spec.reference}, M={spec.spread['M']:.2f}, "
               f"F_c={spec.spread['F_c']:.0f} N, F_s={spec.spread['F_s']:.0f} N, "
               f"p_s={spec.spread['p_s'] / 1e5:.2f} bar")
        if cfg.sensors == "bench":
            lab += f", noise x{spec.noise_scale:.2f}, offset {spec.p_offset / 1e3:.2f} kPa, delay {spec.delay}"
        axes[0].plot(r.t, r.y * 1e3, color=f"C{j}", label=lab)
        axes[0].plot(r.t, r.r("y_ref") * 1e3, color=f"C{j}", ls=":", lw=0.8)
        sigma = r.y - r.r("y_ref")
        axes[1].plot(r.t, sigma * 1e3, color=f"C{j}")
        axes[1].axvline(spec.t_F, color=f"C{j}", ls="--", lw=0.6)
        # why: the error the criteria judge is microns, invisible on the transient's millimetre scale
        axes[2].plot(r.t, np.where(r.t >= spec.t_F, sigma * 1e6, np.nan), color=f"C{j}", lw=0.8)
        axes[3].plot(r.t, r.r("u"), color=f"C{j}", lw=0.6)
    y_max = params.domain.y_max * 1e3
    for s_ in (-1, 1):
        axes[0].axhline(s_ * y_max, color="k", lw=0.6, ls="--")
    axes[0].set_ylim(-1.15 * y_max, 1.15 * y_max)  # why: a run that blew up at the end stop would flatten the rest
    axes[0].set_ylabel("y, y_ref [mm] (dashed: stroke)")
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel("sigma [mm]")
    axes[1].set_ylim(-5, 5)
    for s_ in (-1, 1):
        axes[1].axhline(s_ * FAIL_MAX_SIGMA * 1e3, color="C3", lw=0.6, ls="--")
    axes[2].set_ylabel("sigma from t_F on [um]")
    axes[3].set_ylabel("u [V]")
    axes[3].set_xlabel("t [s]")
    fig.suptitle(f"worst {k} runs by max |sigma| after t_F (recorded every {cfg.decimation} ms)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return worst
