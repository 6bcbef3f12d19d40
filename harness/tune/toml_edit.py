"""Writing the tune's choice into the parameter file, in place (``--write``).

Only the ``key = value`` lines of the given (section, key) pairs change; comments, layout and every
other byte stay as they were, and the result is checked to read back as the values written.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

_SECTION_RE = re.compile(r"^\s*\[\[?\s*(?P<name>[^\]\[]+?)\s*\]\]?\s*(?:#.*)?$")
_KEY_RE = re.compile(r"^(?P<head>\s*(?P<key>[A-Za-z0-9_-]+)\s*=\s*)(?P<rest>.*?)(?P<eol>\r?\n?)$")


def format_value(value: Any) -> str:
    """A TOML literal for a number, bool, string or list of those.

    Parameters
    ----------
    value
        The value; floats are written so that they read back exactly (integral floats of 1e4 and
        more in exponent form, e.g. ``1.0e5``).

    Returns
    -------
    str
        The literal.

    Raises
    ------
    ValueError
        For a non-finite float or an unsupported type.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"value {value!r}: not a finite number")
        if value.is_integer() and 1e4 <= abs(value) < 1e16:
            mant, exp = f"{value:.17e}".split("e")
            mant = mant.rstrip("0")
            return f"{mant}0e{int(exp)}" if mant.endswith(".") else f"{mant}e{int(exp)}"
        r = repr(value)
        if "e" in r:
            mant, exp = r.split("e")
            return f"{mant if '.' in mant else mant + '.0'}e{int(exp)}"
        return r
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    raise ValueError(f"value {value!r}: expected a number, bool, string or list")


def _split_comment(rest: str) -> tuple[str, str, str]:
    """Split the text after ``key =`` into (value, gap, comment); '#' inside strings is not a comment."""
    quote = ""
    for i, ch in enumerate(rest):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            value = rest[:i].rstrip()
            return value, rest[len(value):i], rest[i:]
    value = rest.rstrip()
    return value, rest[len(value):], ""


def _depth(value: str) -> int:
    """Open minus closed brackets and braces outside strings."""
    quote, d = "", 0
    for ch in value:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            d += 1
        elif ch in "]}":
            d -= 1
    return d


def edit_values(text: str, values: Mapping[tuple[str, str], Any], source: str = "<text>") -> str:
    """``text`` with the ``key = value`` line of each (section, key) given a new value.

    Parameters
    ----------
    text
        The TOML document.
    values
        ``{(section, key): new value}``; ``section`` may be dotted (``"profile.paper"``).
    source
        Name of the document in error messages.

    Returns
    -------
    str
        The edited document.

    Raises
    ------
    ValueError
        Naming the section and the key, when a key is found 0 or more than once in its section, or
        its value spans lines; and when the result is not valid TOML with the new values.

    Notes
    -----
    Only lines directly inside ``[section]`` (not its sub-tables) are considered; each key must
    occur there exactly once on a single-line assignment. The value is replaced, the trailing
    comment kept at its column when the new value fits, and every other byte is unchanged.
    """
    lines = text.splitlines(keepends=True)
    section = ""
    hits: dict[tuple[str, str], list[int]] = {sk: [] for sk in values}
    depth = 0  # open brackets of a multi-line value: its lines are neither headers nor keys
    for i, line in enumerate(lines):
        if depth > 0:
            depth += _depth(_split_comment(line)[0])
            continue
        m = _SECTION_RE.match(line)
        if m:
            section = m.group("name").strip()
            continue
        m = _KEY_RE.match(line)
        if m:
            depth = max(0, _depth(_split_comment(m.group("rest"))[0]))
            if (section, m.group("key")) in hits:
                hits[(section, m.group("key"))].append(i)
    for (sec, key), where in hits.items():
        if len(where) != 1:
            found = "not found" if not where else f"found {len(where)} times (lines {[w + 1 for w in where]})"
            raise ValueError(f"[{sec}] {key}: {found} in {source}; expected exactly one `{key} = ...` line there")
    for (sec, key), (i,) in hits.items():
        m = _KEY_RE.match(lines[i])
        assert m is not None
        old, gap, comment = _split_comment(m.group("rest"))
        if _depth(old) != 0:
            raise ValueError(f"[{sec}] {key}: its value spans several lines in {source}; edit it by hand")
        new = format_value(values[(sec, key)])
        if comment:
            pad = len(old) + len(gap) - len(new)
            gap = " " * (pad if pad >= 1 else max(1, min(len(gap), 2)))
        lines[i] = m.group("head") + new + gap + comment + m.group("eol")
    out = "".join(lines)
    try:
        doc = tomllib.loads(out)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: the edited file is not valid TOML ({exc})") from None
    for (sec, key), v in values.items():
        table: Any = doc
        for part in sec.split("."):
            table = table[part]
        got = table[key]
        want = list(v) if isinstance(v, tuple) else v
        if got != want:
            raise ValueError(f"[{sec}] {key}: wrote {format_value(v)} but the file reads back {got!r}")
    return out


def write_values(path: Path | str, values: Mapping[tuple[str, str], Any],
                 validate: Callable[[str], None] | None = None) -> str:
    """Rewrite the ``key = value`` lines of ``values`` in the file, atomically.

    Parameters
    ----------
    path
        The parameter file.
    values
        ``{(section, key): new value}``, see :func:`edit_values`.
    validate
        Optional check of the new text; it may raise ValueError to refuse the result before
        anything is written.

    Returns
    -------
    str
        The new text.

    Raises
    ------
    ValueError
        When the file cannot be read, a key is missing or repeated, or ``validate`` refuses.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"parameter file {str(path)!r}: cannot be read ({exc.strerror})") from None
    new = edit_values(text, values, str(path))
    if validate is not None:
        validate(new)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)
    return new
