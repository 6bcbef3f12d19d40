"""``python -m codegen.fmu`` (``make fmu``): build the FMU and say where it went."""

from __future__ import annotations

import sys

from codegen.cli import Parser, output_path
from codegen.fmu.build import FMU_PATH, build_fmu
from codegen.generate import ROOT


def main(argv: list[str] | None = None) -> int:
    """Build the FMU (:func:`~codegen.fmu.build.build_fmu`) and print its path and size.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``): ``--out PATH``, the .fmu to write.

    Returns
    -------
    int
        Exit code 0.
    """
    description = sys.modules[__package__].__doc__.splitlines()[0]
    ap = Parser(prog="python -m codegen.fmu", description=description)
    ap.add_argument("--out", type=output_path, default=FMU_PATH, help="the .fmu to write (default build/pt3sm.fmu)")
    a = ap.parse_args(argv)
    path = build_fmu(out=a.out)
    shown = path.resolve().relative_to(ROOT) if path.resolve().is_relative_to(ROOT) else path
    print(f"wrote {shown} ({path.stat().st_size} bytes)")
    return 0
