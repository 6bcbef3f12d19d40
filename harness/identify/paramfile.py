"""The identified block as TOML, and ``--write``: the [plant] friction keys of the parameter file, in place."""

from __future__ import annotations

import re
import tomllib
from dataclasses import fields
from pathlib import Path

from design.params import from_dict
from design.params_schema import Controller, Plant
from design.plant import FRICTION_NAMES
from harness.identify.fit import LR_STRIBECK, FrictionFit
from harness.tune.toml_edit import edit_values, format_value

SIGNIFICANT = 4  # digits written: the standard errors are >= 0.2 %, so 4 digits lose nothing
_SECTION = re.compile(r"^\s*\[\[?\s*(?P<name>[^\]\[]+?)\s*\]\]?\s*(?:#.*)?$")
_B_V = re.compile(r"^\s*b_v\s*=")
COMMENT_COLUMN = 24  # the parameter file's layout: `key = value`, comment at column 24, unit in 12 columns
UNIT_WIDTH = 12


def rounded(fit: FrictionFit) -> dict[str, float]:
    """The values written: each friction parameter to :data:`SIGNIFICANT` digits.

    Parameters
    ----------
    fit : FrictionFit
        The identification.

    Returns
    -------
    dict of str to float
        b_v [N/(m/s)], F_c, F_s [N], v_s, v_w [m/s]; v_s only when identified (the Stribeck term is
        significant).
    """
    out = {n: float(f"{fit.values[n]:.{SIGNIFICANT}g}") for n in FRICTION_NAMES}
    if not fit.stribeck:
        del out["v_s"]
    return out


def _meta(name: str, section: str = "plant") -> dict:
    cls = Plant if section == "plant" else Controller
    return next(f.metadata for f in fields(cls) if f.name == name)


def _line(key: str, value: float, comment: str, section: str = "plant") -> str:
    """``key = value`` with its comment at the file's comment column and the unit first."""
    head = f"{key} = {format_value(value)}"
    return f"{head.ljust(COMMENT_COLUMN - 1)} # {_meta(key, section)['unit'].ljust(UNIT_WIDTH - 2)}{comment}"


def offsets(fit: FrictionFit) -> dict[str, float]:
    """The pressure sensors' calibration offsets [Pa] from the identified bias, split antisymmetrically.

    The force balance sees S (o_P - o_N) only; the split o_P = -o_N = (o_P - o_N) / 2 is the convention of
    ``[sensors] p_offset``. The step subtracts them (``[controller] p_N_offset``, ``p_P_offset``).

    Parameters
    ----------
    fit : FrictionFit
        The identification.

    Returns
    -------
    dict of str to float
        ``p_N_offset``, ``p_P_offset`` [Pa], to :data:`SIGNIFICANT` digits.
    """
    half = float(f"{0.5 * fit.dp_offset:.{SIGNIFICANT}g}")
    return {"p_N_offset": -half, "p_P_offset": half}


def toml_block(fit: FrictionFit, source: str) -> str:
    """The identified block, ``[plant]`` keys with units in comments, and the fit's figures.

    Parameters
    ----------
    fit : FrictionFit
        The identification.
    source : str
        The log it came from (for the header comment).

    Returns
    -------
    str
        TOML text (no trailing newline).
    """
    vals = rounded(fit)
    lines = [f"[plant]                 # friction identified from {source} (+- one standard error)"]
    for n in FRICTION_NAMES:
        doc = _meta(n)["doc"]
        if n in vals:
            lines.append(_line(n, vals[n], f"{doc} (+- {fit.stderr[n]:.2g})"))
        else:
            lines.append(f"# {n} not identified: F_s = F_c within the noise (likelihood ratio {fit.lr:.3g} <= "
                         f"{LR_STRIBECK:g}), the file's v_s = {fit.values[n]:g} m/s is kept")
    off = offsets(fit)
    lines += [
        f"# pressure-sensor bias: o_P - o_N = {fit.dp_offset:.4g} Pa, force S (o_P - o_N) = {fit.bias:.4g} N "
        f"(+- {fit.bias_stderr:.2g} N), split antisymmetrically (the force balance sees the difference only):",
        "[controller]",
        _line("p_N_offset", off["p_N_offset"], "calibration offset of the p_N sensor, subtracted from its reading",
              "controller"),
        _line("p_P_offset", off["p_P_offset"], "calibration offset of the p_P sensor, subtracted from its reading",
              "controller"),
        f"# fit residual: rms {fit.rms:.3g} N, max {fit.max_abs:.3g} N over {fit.n_used} of {fit.n_total} samples "
        f"(window {1e3 * fit.window:.3g} ms)",
    ]
    return "\n".join(lines)


def _insert_absent(text: str, values: dict[str, float], source: str) -> str:
    """``text`` with a ``key = value`` line after [plant]'s b_v for each key of ``values`` absent from [plant]."""
    present = tomllib.loads(text).get("plant", {})
    absent = [n for n in values if n not in present]
    if not absent:
        return text
    lines = text.splitlines(keepends=True)
    section, at = "", None
    for i, line in enumerate(lines):
        m = _SECTION.match(line)
        if m:
            section = m.group("name").strip()
        elif section == "plant" and _B_V.match(line):
            at = i
            break
    if at is None:
        raise ValueError(f"[plant] b_v: not found in {source}; expected a `b_v = ...` line there")
    eol = "\r\n" if lines[at].endswith("\r\n") else "\n"
    if not lines[at].endswith(("\n", "\r")):
        lines[at] += eol
    new = [_line(n, values[n], _meta(n)["doc"]) + eol for n in absent]
    return "".join(lines[:at + 1] + new + lines[at + 1:])


def write_params(path: Path | str, fit: FrictionFit) -> dict[str, float]:
    """Write the identified friction into the parameter file's [plant], in place.

    Present keys get their new value (comments and layout kept, :func:`harness.tune.toml_edit.edit_values`);
    absent keys are inserted after b_v with a unit comment. The new text must load
    (:func:`design.params.from_dict`) and read back as the values written, or nothing is written.

    Parameters
    ----------
    path : pathlib.Path or str
        The parameter file.
    fit : FrictionFit
        The identification.

    Returns
    -------
    dict of str to float
        What was written (:func:`rounded`), in [plant] units.

    Raises
    ------
    ValueError
        When the file cannot be read, has no [plant] b_v line, or the result does not load.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"parameter file {str(path)!r}: cannot be read ({exc.strerror})") from None
    values = rounded(fit)
    try:
        new = _insert_absent(text, values, str(path))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"parameter file {str(path)!r}: not valid TOML ({exc})") from None
    edits = {("plant", n): v for n, v in values.items()}
    present = tomllib.loads(new).get("controller", {})
    edits.update({("controller", n): v for n, v in offsets(fit).items() if n in present})  # older files: not written
    new = edit_values(new, edits, str(path))
    from_dict(tomllib.loads(new), source=str(path))  # why: refuse a result the loader would refuse
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)
    return values
