"""What a campaign stores: the run table (``runs.parquet``, one row per run, via pyarrow) and the
provenance recorded in ``campaign.json`` (controller constants, design sources)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

Rows = list[dict]  # the table: one dict per run, sorted by index (pyarrow reads and writes it)


def read_table(path: Path) -> Rows:
    """Rows of a campaign table (empty if the file does not exist)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist() if Path(path).exists() else []


def write_table(rows: Rows, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = path.with_suffix(".tmp.parquet")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    tmp.replace(path)  # why: an interrupted write must not destroy the rows a resume relies on


def column(rows: Rows, name: str) -> np.ndarray:
    return np.array([r[name] for r in rows])


def controller_settings(params) -> dict[str, object]:
    """The controller constants a campaign's figures depend on (recorded in campaign.json and the summary)."""
    c, e = params.controller, params.estimator
    return {"k1": c.k1, "k2": c.k2, "rho": c.rho, "Q_diag": list(c.Q_diag), "K_ism": c.K_ism,
            "observer": c.observer, "z_extrapolation": c.z_extrapolation, "decomposition": c.decomposition,
            "estimator": e.kind, "q_w": e.q_w, "q_j": e.q_j, "sigma_y": e.sigma_y, "q_y": e.q_y,
            "profile": params.profile}


def source_state(params) -> dict[str, object]:
    """Which controller the figures belong to: git HEAD, and whether the design sources this process
    imported (``design/*.py`` and the parameter file) are HEAD's (``design_clean``); ``design_sha256``
    digests them. Others may edit design/ while a campaign runs: a dirty state is reported, not hidden."""
    import hashlib
    import subprocess

    import design

    ddir = Path(design.__file__).resolve().parent
    toml = Path(params.source) if params.source else ddir / "actuator.toml"
    files = {f.name: f.read_bytes() for f in sorted(ddir.glob("*.py"))}
    files[toml.name] = toml.read_bytes()

    def digest(fs_: dict[str, bytes]) -> str:
        h = hashlib.sha256()
        for name in sorted(fs_):
            h.update(name.encode() + b"\0" + fs_[name] + b"\0")
        return h.hexdigest()[:16]

    state: dict[str, object] = {"design_sha256": digest(files), "git_head": None, "design_clean": None}
    from codegen.generate import SOURCE_TREE

    if not SOURCE_TREE:
        return state  # why: an installed copy: a git repository around its site-packages is not its source
    try:
        def git(*a: str) -> bytes:
            return subprocess.run(["git", "-C", str(ROOT), *a], check=True, capture_output=True).stdout

        state["git_head"] = git("rev-parse", "--short", "HEAD").decode().strip()
        head = {name: git("show", f"HEAD:design/{name}") for name in files}
        state["design_clean"] = digest(head) == state["design_sha256"]
    except (OSError, subprocess.CalledProcessError):
        pass  # why: no git (an installed copy): the digest alone identifies the sources
    return state
