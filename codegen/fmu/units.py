"""SI decomposition of the unit strings of design.control_law and design.tunable, and their FMI spelling."""

from __future__ import annotations

# SI base-unit exponents (kg, m, s, A) of the units the variables use.
_BASE = {"kg": (1, 0, 0, 0), "m": (0, 1, 0, 0), "s": (0, 0, 1, 0), "A": (0, 0, 0, 1)}
_V = (1, 2, -3, -1)


def fmi_unit(unit: str) -> str:
    """FMI/Modelica-style unit name: ``m/s^2`` -> ``m/s2``.

    Parameters
    ----------
    unit : str
        Unit as design.control_law writes it.

    Returns
    -------
    str
    """
    return unit.replace("^", "")


_UNITS: dict[str, tuple[int, int, int, int]] = {
    "Pa": (1, -1, -2, 0), "m": _BASE["m"], "m/s": (0, 1, -1, 0), "m/s^2": (0, 1, -2, 0), "m/s^3": (0, 1, -3, 0),
    "m/s^4": (0, 1, -4, 0), "V": _V, "s": _BASE["s"], "1/s": (0, 0, -1, 0), "1/s^2": (0, 0, -2, 0),
    "1/s^3": (0, 0, -3, 0), "1/s^4": (0, 0, -4, 0), "N": (1, 1, -2, 0), "N/(m/s)": (1, 0, -1, 0),
    "(m/s^3)/V": tuple(a - b for a, b in zip((0, 1, -3, 0), _V, strict=True)),  # type: ignore[dict-item]
}


def base_exponents(unit: str) -> tuple[int, int, int, int]:
    """SI base-unit exponents of a unit string of design.control_law or design.tunable.

    Parameters
    ----------
    unit : str
        E.g. ``"m/s^2"``, ``"(m/s^3)/V"``, ``"1/s"``.

    Returns
    -------
    tuple of int
        Exponents of (kg, m, s, A).

    Raises
    ------
    ValueError
        For a unit without a known integer decomposition.
    """
    if unit not in _UNITS:
        raise ValueError(f"unit {unit!r}: no SI decomposition known; add it to codegen.fmu.units._UNITS")
    return _UNITS[unit]



def known(unit: str) -> bool:
    """Whether a unit string has an SI decomposition here (so FMI can carry it as a unit attribute).

    Parameters
    ----------
    unit : str
        Unit as design.control_law or design.tunable writes it.

    Returns
    -------
    bool
        True when :func:`base_exponents` accepts it.
    """
    return unit in _UNITS
