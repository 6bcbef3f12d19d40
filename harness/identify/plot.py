"""The friction-velocity map: binned measured points and the identified curve (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.identify.fit import FrictionFit, friction

LINTHRESH = 1.0e-3  # m/s  linear part of the symlog velocity axis (about v_w)
BINS_PER_DECADE = 8


def binned(fit: FrictionFit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bin means of the samples used, bias removed, on log-spaced abs(v) bins per direction.

    Parameters
    ----------
    fit : FrictionFit
        The identification (its samples ``v`` [m/s], ``F`` [N] and ``bias`` [N]).

    Returns
    -------
    v, F, n : numpy.ndarray
        Mean velocity [m/s], mean friction force F - bias [N] and sample count of each non-empty bin.
    """
    vmax = float(np.abs(fit.v).max())
    edges = np.geomspace(1e-5, vmax * 1.0001, int(np.ceil(np.log10(vmax / 1e-5) * BINS_PER_DECADE)) + 1)
    out = []
    for sign in (-1.0, 1.0):
        s = sign * fit.v
        k = np.digitize(s, edges)
        for i in range(1, len(edges)):
            m = (k == i) & (s > 0)
            if m.sum() >= 3:
                out.append((fit.v[m].mean(), fit.F[m].mean() - fit.bias, m.sum()))
    arr = np.array(sorted(out))
    return arr[:, 0], arr[:, 1], arr[:, 2].astype(int)


def plot_map(fit: FrictionFit, path: Path | str, title: str = "") -> None:
    """Draw the friction-velocity map into a PNG.

    Parameters
    ----------
    fit : FrictionFit
        The identification.
    path : pathlib.Path or str
        The PNG file (its directory is created).
    title : str
        Title line (e.g. the log's name).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8.0, 5.0), constrained_layout=True)
    every = max(1, len(fit.v) // 4000)  # a thinned cloud of the samples used: the spread behind the bin means
    ax.plot(fit.v[::every], fit.F[::every] - fit.bias, ".", ms=1.5, color="0.75", label="samples used")
    vb, Fb, _ = binned(fit)
    ax.plot(vb, Fb, "o", ms=4, color="C0", label="measured, bin means")
    vmax = float(np.abs(fit.v).max())
    vv = np.concatenate([-np.geomspace(vmax, 1e-5, 400), [0.0], np.geomspace(1e-5, vmax, 400)])
    ax.plot(vv, friction(vv, **fit.values), "-", color="C3", lw=1.5, label="identified model")
    ax.set_xscale("symlog", linthresh=LINTHRESH)
    ax.set_xlabel(f"velocity v [m/s] (symlog, linear within +-{LINTHRESH:g} m/s)")
    ax.set_ylabel("friction force F_f = S (p_P - p_N) - M a - bias [N]")
    vals = fit.values
    sub = (f"b_v = {vals['b_v']:.4g} N/(m/s), F_c = {vals['F_c']:.4g} N, F_s = {vals['F_s']:.4g} N, "
           f"v_s = {vals['v_s']:.3g} m/s{'' if fit.stribeck else ' (not identified)'}, v_w = {vals['v_w']:.3g} m/s\n"
           f"bias S (o_P - o_N) = {fit.bias:.3g} N; residual rms {fit.rms:.2g} N, {fit.n_used} samples")
    ax.set_title(f"{title}\n{sub}" if title else sub, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left")
    fig.savefig(path, dpi=110)
    plt.close(fig)
