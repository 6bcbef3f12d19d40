"""A non-editable install is complete: the wheel, installed in a fresh venv, generates the C and runs a campaign.

The wheel is built from a copy of the checkout (an in-tree build would write build/lib and the
egg-info into the checkout, which others use concurrently) and installed with ``--no-deps`` into a
venv in tmp_path. The third-party dependencies come from this venv's site-packages through a plain
path line in a ``.pth`` file: that adds the directory but does not run the ``.pth`` files in it, so
the editable install of the source tree stays inactive and every project module is the wheel's.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("design", "codegen", "harness")
C_FILES = ("pt3sm.h", "pt3sm.c", "pt3sm_kernel.inc", "ism3.h", "ism3.c", "ism3_kernel.inc", "SUMMARY.txt")
# What a build of the checkout must not copy: VCS, venvs, build outputs and caches.
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "report", "*.egg-info", "__pycache__", ".pytest_cache",
                                ".ruff_cache", ".mypy_cache", ".hypothesis")


def run(cmd: list[str | Path], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` in ``cwd`` without PYTHONPATH (which could reach the source tree); output captured.

    Parameters
    ----------
    cmd : list of str or Path
        The command.
    cwd : Path
        Working directory.
    timeout : float
        Seconds before the command is killed.

    Returns
    -------
    subprocess.CompletedProcess of str
        The finished process (not checked).
    """
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def ok(proc: subprocess.CompletedProcess[str]) -> str:
    """stdout of a process that must have exited 0; else fail with its command and output.

    Parameters
    ----------
    proc : subprocess.CompletedProcess of str
        The finished process.

    Returns
    -------
    str
        Its stdout.
    """
    assert proc.returncode == 0, f"{' '.join(proc.args)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_source_tree(tmp_path: Path) -> None:
    if run([sys.executable, "-m", "pip", "--version"], tmp_path).returncode != 0:
        pytest.skip(f"pip is not available to {sys.executable}: cannot build a wheel")
    src, dist, venv, work = (tmp_path / n for n in ("src", "dist", "venv", "work"))
    shutil.copytree(ROOT, src, ignore=IGNORE)
    built = run([sys.executable, "-m", "pip", "wheel", src, "--no-deps", "-w", dist, "-v"], tmp_path)
    log = ok(built) + built.stderr
    assert "would be ignored" not in log, log
    (wheel,) = dist.glob("pneumatic_3smc-*.whl")

    ok(run([sys.executable, "-m", "venv", venv], tmp_path))
    py = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    ok(run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel], tmp_path))
    site = Path(ok(run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path)).strip())
    (site / "dev_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    work.mkdir()
    where = ok(run([py, "-c", "import design, codegen, harness, harness.campaign, codegen.generate as g; "
                    "print(design.__file__, codegen.__file__, harness.__file__, g.SOURCE_TREE)"], work)).split()
    for f in where[:3]:
        assert Path(f).resolve().is_relative_to(site.resolve()), f"{f}: not the wheel's copy (under {site})"
    assert where[3] == "False", "the installed copy believes it is the source tree"

    ok(run([py, "-m", "codegen", "--out", "OUT"], work))
    for name in C_FILES:
        assert (work / "OUT" / name).stat().st_size > 0, name
    # The same bytes as the checkout's generator (run on the copy, so concurrent edits cannot differ).
    ok(run([sys.executable, "-m", "codegen", "--out", tmp_path / "REF"], src))
    for name in C_FILES:
        assert (work / "OUT" / name).read_bytes() == (tmp_path / "REF" / name).read_bytes(), name

    text = ok(run([py, "-m", "harness.campaign", "--n", "5", "--workers", "0"], work))
    assert "# Monte-Carlo campaign: 5 runs" in text, text
    assert (work / "report" / "campaign" / "runs.parquet").is_file()
    assert (work / "build" / "fastsim").is_dir()
    leaked = [p.name for p in site.iterdir() if p.name in ("build", "report", "generated", "docs")]
    assert not leaked, f"written into site-packages: {leaked}"
