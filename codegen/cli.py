"""Command-line plumbing shared by every entry point (codegen's and harness's; design/ has no CLI)."""

from __future__ import annotations

import argparse
import sys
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
