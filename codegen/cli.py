"""Command-line plumbing shared by every entry point (codegen's and harness's; design/ has no CLI)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn


class Parser(argparse.ArgumentParser):
    """argparse that answers bad arguments with one line on stderr and exit code 2 (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        """Write ``<prog>: error: <message>`` as one line on stderr and exit with code 2.

        Parameters
        ----------
        message : str
            What was wrong with the arguments (argparse's text).

        Returns
        -------
        NoReturn
            Never returns: it always raises.

        Raises
        ------
        SystemExit
            With code 2.
        """
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


# --- argument types: each checks one option's range, so argparse names the option and the value ---------------


def _number(text: str, kind: type[int] | type[float]) -> int | float | None:
    """``text`` as an int or a finite float, or None when it is not one."""
    try:
        value = kind(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool, unit: str) -> str:
    """``[0, 60) s``-style text of an interval."""
    text = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open or hi == math.inf else ']'}"
    return f"{text} {unit}".rstrip()


def int_at_least(lo: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer >= ``lo``.

    Parameters
    ----------
    lo : int
        The smallest allowed value.

    Returns
    -------
    callable
        ``str -> int``; raises :class:`argparse.ArgumentTypeError` (``-1 is not an integer >= 1``) otherwise.
    """

    def check(text: str) -> int:
        value = _number(text, int)
        if value is None or value < lo:
            raise argparse.ArgumentTypeError(f"{text} is not an integer >= {lo}")
        return int(value)

    check.__name__ = f"int_at_least({lo})"
    return check


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer in [``lo``, ``hi``].

    Parameters
    ----------
    lo, hi : int
        The smallest and the largest allowed value.

    Returns
    -------
    callable
        ``str -> int``; raises :class:`argparse.ArgumentTypeError` (``0 is not an integer in [1, 1000]``) otherwise.
    """

    def check(text: str) -> int:
        value = _number(text, int)
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text} is not an integer in [{lo}, {hi}]")
        return int(value)

    check.__name__ = f"int_in({lo}, {hi})"
    return check


def float_in(lo: float, hi: float = math.inf, unit: str = "", *, lo_open: bool = False,
             hi_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in an interval.

    Parameters
    ----------
    lo, hi : float
        The interval's ends (``hi`` may be ``math.inf``: no upper bound; nan and inf are never allowed).
    unit : str
        The unit, for the message (e.g. ``"s"``).
    lo_open, hi_open : bool
        Whether the interval excludes ``lo`` (``hi``).

    Returns
    -------
    callable
        ``str -> float``; raises :class:`argparse.ArgumentTypeError` (``-1 is not a number in (0, 60] s``)
        otherwise.
    """

    def check(text: str) -> float:
        value = _number(text, float)
        if value is None or not ((lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)):
            raise argparse.ArgumentTypeError(f"{text} is not a number in {_interval(lo, hi, lo_open, hi_open, unit)}")
        return float(value)

    check.__name__ = f"float_in({lo:g}, {hi:g})"
    return check


def positive_float(unit: str = "") -> Callable[[str], float]:
    """An argparse ``type``: a finite number > 0 (a duration, a time constant).

    Parameters
    ----------
    unit : str
        The unit, for the message (e.g. ``"s"``).

    Returns
    -------
    callable
        ``str -> float``; raises :class:`argparse.ArgumentTypeError` (``-2 is not a finite number > 0 s``) otherwise.
    """

    def check(text: str) -> float:
        value = _number(text, float)
        if value is None or not value > 0:
            raise argparse.ArgumentTypeError(f"{text} is not a finite number > 0 {unit}".rstrip())
        return float(value)

    check.__name__ = "positive_float"
    return check


def existing_file(text: str) -> Path:
    """An argparse ``type``: the path of a file that exists (an input such as the parameter file).

    Parameters
    ----------
    text : str
        The path as given.

    Returns
    -------
    pathlib.Path
        The path; raises :class:`argparse.ArgumentTypeError` (``/x.toml: no such file``) otherwise.
    """
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: {'is a directory' if path.is_dir() else 'no such file'}")
    return path


def existing_dir(text: str) -> Path:
    """An argparse ``type``: the path of a directory that exists (an input such as a source tree).

    Parameters
    ----------
    text : str
        The path as given.

    Returns
    -------
    pathlib.Path
        The path; raises :class:`argparse.ArgumentTypeError` (``/x: no such directory``) otherwise.
    """
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {'not a directory' if path.exists() else 'no such directory'}")
    return path


def output_path(text: str) -> Path:
    """An argparse ``type``: where to write a file (it may exist, but must not be a directory).

    Parameters
    ----------
    text : str
        The path as given.

    Returns
    -------
    pathlib.Path
        The path; raises :class:`argparse.ArgumentTypeError` (``docs: is a directory``) otherwise.
    """
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a directory (a file path is expected)")
    return path


def output_dir(text: str) -> Path:
    """An argparse ``type``: a directory to write into (it may exist, but must not be a file).

    Parameters
    ----------
    text : str
        The path as given.

    Returns
    -------
    pathlib.Path
        The path; raises :class:`argparse.ArgumentTypeError` (``x.md: is a file``) otherwise.
    """
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a file (a directory is expected)")
    return path
