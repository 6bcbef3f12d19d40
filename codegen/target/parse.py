"""Parsers of the ARM toolchain's text output: ``size`` (Berkeley), ``-fstack-usage`` (.su) and ``nm -S``."""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Size:
    """Section sizes of one object [bytes]."""

    text: int
    data: int
    bss: int


def parse_size(text: str) -> Size:
    """The first data row of ``arm-none-eabi-size`` (Berkeley format).

    Parameters
    ----------
    text : str
        The tool's output (a header row, then ``text data bss dec hex filename`` rows).

    Returns
    -------
    Size
        text, data and bss of the first row [B].

    Raises
    ------
    ValueError
        When no row starts with three numbers.
    """
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 3 and all(p.isdigit() for p in parts[:3]):
            return Size(int(parts[0]), int(parts[1]), int(parts[2]))
    raise ValueError(f"no size row in:\n{text}")


def parse_su(text: str) -> dict[str, tuple[int, str]]:
    """GCC's ``-fstack-usage`` file, one ``file:line:col:function<TAB>bytes<TAB>qualifier`` line per function.

    Parameters
    ----------
    text : str
        Contents of a ``.su`` file.

    Returns
    -------
    dict of str to (int, str)
        {function: (frame [B], qualifier such as ``static``)}.
    """
    out: dict[str, tuple[int, str]] = {}
    for line in text.splitlines():
        if not line.strip():
            continue
        loc, nbytes, qual = line.rsplit("\t", 2)
        out[loc.rsplit(":", 1)[-1]] = (int(nbytes), qual.strip())
    return out


def su_name(sym: str) -> str:
    """The .su spelling of a GCC clone symbol: ``f.constprop.0.isra.0`` -> ``f.constprop.isra``.

    Parameters
    ----------
    sym : str
        Symbol name as the disassembly or ``nm`` shows it.

    Returns
    -------
    str
        The name without the clone numbers.
    """
    return re.sub(r"\.\d+", "", sym)


def parse_nm_symbols(text: str) -> dict[str, tuple[int, str]]:
    """``arm-none-eabi-nm -S`` lines (``addr size type name``), the symbols with a size only.

    Parameters
    ----------
    text : str
        The tool's output.

    Returns
    -------
    dict of str to (int, str)
        {name: (size [B], nm type letter such as ``T``, ``t``, ``B``)}.
    """
    out: dict[str, tuple[int, str]] = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 4:
            out[parts[3]] = (int(parts[1], 16), parts[2])
    return out


def parse_nm_sizes(text: str) -> dict[str, int]:
    """The sizes of :func:`parse_nm_symbols`, without the type letters.

    Parameters
    ----------
    text : str
        ``arm-none-eabi-nm -S`` output.

    Returns
    -------
    dict of str to int
        {name: size [B]} of the symbols with a size.
    """
    return {name: size for name, (size, _) in parse_nm_symbols(text).items()}
