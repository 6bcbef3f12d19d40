"""The tune's figure ``docs/figures/tune_tradeoff.png``: trade-off, per-case errors, noise level."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import choice as ch
from .evaluate import SEED
from .grid import BOUND_CASE
from .report import noise_error
from .run import Result

OFFSETS = {"chosen": (14, 8), "alternative": (-14, -16), "current file": (14, -14)}  # label offsets [pt]
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#bcbd22")  # no red


def _designs(res: Result) -> list[tuple[int, str, str]]:
    """(index, role, colour) of the chosen design, the alternative and the file's design (each once)."""
    out = [(res.choice.index, "chosen", "red")]
    if res.current is not None and res.current != res.choice.index:
        out.append((res.current, "current file", "black"))
    if res.alternative not in (i for i, _, _ in out):
        out.append((res.alternative, "alternative", "#1f77b4"))
    return out


def plot(res: Result, path: Path) -> None:
    """Write the three-panel figure.

    Parameters
    ----------
    res
        The tuning result.
    path
        The PNG to write.

    Notes
    -----
    Left: worst error against worst TV(u) of every candidate over the cases it ran (screening seed;
    hollow: only the bound case, a lower bound of its worst error).
    Middle: per-case error of the chosen design, the file's and the alternative, worst over the
    finalists' seeds, with the seed-to-seed range. Right: error against bench noise scale.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    from matplotlib.lines import Line2D

    fig, (ax, mx, bx) = plt.subplots(1, 3, figsize=(19, 7.4), gridspec_kw={"width_ratios": [1.5, 1.25, 0.8]})
    ws = sorted({s.candidate.w for s in res.eso})
    pairs = sorted({(s.candidate.k1, s.candidate.k2) for s in res.eso})
    qws = sorted({s.candidate.q_w for s in res.eso})
    colour = {w: PALETTE[i % len(PALETTE)] for i, w in enumerate(ws)}
    shapes = dict(zip(pairs, "osD^vP<>", strict=False))
    sizes = {q: 30 + 45 * i for i, q in enumerate(qws)}
    n_left = 0
    for s in res.eso:
        c, e, tv = s.candidate, s.error((SEED,)), s.tv((SEED,))
        if not (math.isfinite(e) and math.isfinite(tv)):
            n_left += 1
            continue
        adm = s.score(res.cases, (SEED,)).admissible
        full = s.complete(res.cases, (SEED,))
        face = colour[c.w] if full else "none"
        edge = ("k" if adm else "red") if full else (colour[c.w] if not s.failed() else "red")
        ax.scatter(tv, e * 1e6, s=sizes[c.q_w], marker=shapes[(c.k1, c.k2)], facecolors=face, edgecolors=edge,
                   linewidths=0.5 if adm else 1.4, zorder=3 if full else 2)
    for i, role, col in _designs(res):
        s = res.eso[i]
        ax.scatter(s.tv((SEED,)), s.error((SEED,)) * 1e6, s=420, facecolors="none", edgecolors=col, linewidths=2,
                   zorder=4)
        ax.annotate(role, (s.tv((SEED,)), s.error((SEED,)) * 1e6), textcoords="offset points", color=col,
                    xytext=OFFSETS.get(role, (12, -14)), ha="right" if role == "alternative" else "left")
    ax.axhline(ch.ERR_FACTOR * res.screen.best_error * 1e6, color="grey", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("worst total variation of u over the cases run [V]")
    ax.set_ylabel("worst max abs(sigma) after t_F + 0.1 s over the cases run [um]")
    ax.set_title(f"Every candidate, screening seed {SEED} (hollow: {BOUND_CASE} only, pruned)\n"
                 f"not shown: {n_left} that left the stroke on {BOUND_CASE}", fontsize=11)
    ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], ls="", marker="o", color=colour[w], label=f"w = {w:g}") for w in ws]
    handles += [Line2D([], [], ls="", marker=shapes[p], color="grey", label=f"k1, k2 = {p[0]:g}, {p[1]:g}")
                for p in pairs]
    handles += [Line2D([], [], ls="", marker="o", color="grey", markersize=math.sqrt(sizes[q]), label=f"q_w = {q:.0e}")
                for q in qws]
    handles += [Line2D([], [], ls="", marker="o", mfc="grey", mec="k", label="every case run"),
                Line2D([], [], ls="", marker="o", mfc="none", mec="grey", label=f"{BOUND_CASE} only (a lower bound)"),
                Line2D([], [], ls="", marker="o", mfc="none", mec="red", mew=1.4,
                       label="not admissible (saturated; filled: float)"),
                Line2D([], [], ls=":", color="grey", label=f"{ch.ERR_FACTOR:g} x best error (finalists below)")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.1), ncol=4, frameon=False)

    names = [k.name for k in res.cases]
    designs = _designs(res)
    width = 0.8 / len(designs)
    x = np.arange(len(names))
    for j, (i, role, col) in enumerate(designs):
        s = res.eso[i]
        seeds = res.seeds if i in res.finalists else (SEED,)
        per_seed = np.array([[s.case_error(n, (sd,)) for sd in seeds] for n in names]) * 1e6
        hi, lo = per_seed.max(axis=1), per_seed.min(axis=1)
        finite = np.isfinite(hi)
        mx.bar(x[finite] + (j - (len(designs) - 1) / 2) * width, hi[finite], width, color=col, alpha=0.75,
               label=f"{role}: {s.candidate.label}")
        mx.vlines(x[finite] + (j - (len(designs) - 1) / 2) * width, lo[finite], hi[finite], color="k", lw=2)
    mx.set_yscale("log")
    mx.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    mx.set_xticks(x, names, rotation=20)
    mx.set_ylabel("max abs(sigma) after t_F + 0.1 s [um]")
    mx.set_title(f"Per case: bar = worst over seeds {', '.join(map(str, res.seeds))}, line = seed range")
    mx.grid(True, axis="y", which="both", alpha=0.3)
    mx.legend(fontsize=8, loc="upper left")

    for i, role, col in designs:
        errs = [noise_error(res, i, sc) * 1e6 for sc in res.scales]
        bx.plot(res.scales, [e if math.isfinite(e) else np.nan for e in errs], "-o", color=col,
                label=f"{role}: {res.eso[i].candidate.label}")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    bx.yaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    bx.set_xticks(res.scales, [f"{sc:g}" for sc in res.scales])
    bx.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    bx.set_xlabel("bench noise scale (position and pressure noise x s)")
    bx.set_ylabel("worst error over the nominal-sensor cases [um]")
    bx.set_title(f"Error against noise level (seed {SEED})")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
