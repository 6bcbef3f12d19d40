"""Parameters of the actuator, the bench valve and the controller.

One human-editable TOML file (``design/actuator.toml``) is loaded into frozen,
typed dataclasses. Each field's unit and allowed range sit in its metadata,
so the unit is written in exactly one place and every bad value raises a
:class:`ValueError` that names the field, the value and what is allowed.

The schema (the section dataclasses with their units, ranges and numpydoc) is in
:mod:`design.params_schema`; this module loads and validates a file against it and re-exports the
schema's names, so ``from design.params import Params, Recovery, ...`` keeps working.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from design.params_schema import (
    INF,
    RELATIONS,
    T_F_VERIFIED,
    V0_LENGTH_STROKES,
    Certificate,
    Controller,
    Domain,
    Estimator,
    Fit,
    Guard,
    Params,
    Plant,
    Recovery,
    Relation,
    Residual,
    Sensors,
    Valve,
)

__all__ = [
    "DEFAULT_PATH",
    "INF",
    "T_F_VERIFIED",
    "Certificate",
    "Controller",
    "Domain",
    "Estimator",
    "Fit",
    "Guard",
    "Params",
    "Plant",
    "RELATIONS",
    "Recovery",
    "Relation",
    "Residual",
    "Sensors",
    "Valve",
    "field_value",
    "fit_of",
    "from_dict",
    "load",
]

DEFAULT_PATH = Path(__file__).with_name("actuator.toml")


def _check_number(name: str, value: Any, meta: dict[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {value!r}: expected a number in {meta.get('unit', '')}")
    v = float(value)
    lo, hi, lo_open = meta.get("lo", -INF), meta.get("hi", INF), meta.get("lo_open", False)
    bad = not math.isfinite(v) or v > hi or (v <= lo if lo_open else v < lo)
    if bad:
        left = "(" if lo_open else "["
        hint = f" ({meta['hint']})" if meta.get("hint") else ""
        raise ValueError(f"{name} = {value!r} {meta['unit']}: allowed range is {left}{lo:g}, {hi:g}]{hint}")
    return v


def _build(cls: type, table: Any, prefix: str) -> Any:
    if not isinstance(table, dict):
        raise ValueError(f"[{prefix}] = {table!r}: expected a table")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        key = unknown[0]
        raise ValueError(f"{prefix}.{key} = {table[key]!r}: unknown key; allowed keys are {sorted(known)}")
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        name = f"{prefix}.{f.name}"
        if f.name not in table and "default" in f.metadata:
            kwargs[f.name] = f.metadata["default"]
            continue
        if f.name not in table and "default_from" in f.metadata:
            kwargs[f.name] = kwargs[f.metadata["default_from"]]  # declared after the field it copies
            continue
        if f.name not in table:
            raise ValueError(f"{name}: missing key ({f.metadata.get('unit', '')})")
        value = table[f.name]
        meta = dict(f.metadata)
        if "choices" in meta:
            if value not in meta["choices"]:
                raise ValueError(f"{name} = {value!r}: allowed values are {list(meta['choices'])}")
            kwargs[f.name] = value
        elif f.type in ("Residual",):
            kwargs[f.name] = _build(Residual, value, name)
        elif str(f.type).startswith("tuple"):
            if not isinstance(value, list) or not value:
                raise ValueError(f"{name} = {value!r}: expected a non-empty list of numbers")
            kwargs[f.name] = tuple(_check_number(f"{name}[{i}]", x, meta) for i, x in enumerate(value))
        elif f.type == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name} = {value!r}: expected an integer")
            kwargs[f.name] = int(_check_number(name, value, meta))
        else:
            kwargs[f.name] = _check_number(name, value, meta)
    return cls(**kwargs)


def field_value(p: Params, name: str) -> float:
    """The value of a field named ``"section.field"`` (e.g. ``"guard.p_lo"``).

    Parameters
    ----------
    p : Params
        Loaded parameters.
    name : str
        Section and field, as in the parameter file.

    Returns
    -------
    float
        The field's value, in its unit (the schema's metadata).

    Raises
    ------
    ValueError
        If the section or the field does not exist.
    """
    section, _, key = name.partition(".")
    obj = getattr(p, section, None)
    if obj is None or not hasattr(obj, key):
        raise ValueError(f"field {name!r}: not a section.field of the parameter file")
    return float(getattr(obj, key))


def _cross_checks(p: Params) -> None:
    """Relations between fields that no single range expresses."""
    d, pl, c, v = p.domain, p.plant, p.controller, p.valve
    if d.p_min >= d.p_max:
        raise ValueError(f"domain.p_min = {d.p_min!r} Pa: must be below domain.p_max = {d.p_max!r} Pa")
    length = pl.V0 / pl.S
    if not d.y_max < length <= V0_LENGTH_STROKES * d.y_max:
        raise ValueError(
            f"plant.V0 = {pl.V0!r} m^3: V0 / S = {length:.4g} m (the half-chamber length at mid-stroke) must lie in "
            f"(domain.y_max, {V0_LENGTH_STROKES:g} domain.y_max] = ({d.y_max:g}, {V0_LENGTH_STROKES * d.y_max:g}] m "
            f"for plant.S = {pl.S!r} m^2; check the units (m^3, m^2)"
        )
    if not d.y_max <= pl.y_stop < pl.V0 / pl.S:
        raise ValueError(f"plant.y_stop = {pl.y_stop!r} m: allowed range is [domain.y_max, plant.V0 / plant.S) "
                         f"= [{d.y_max:g}, {pl.V0 / pl.S:g})")
    if not p.guard.y_abs < pl.V0 / pl.S:
        raise ValueError(f"guard.y_abs = {p.guard.y_abs!r} m: must be below plant.V0 / plant.S = {pl.V0 / pl.S:g} m "
                         "(a chamber volume at or below 0)")
    for rel in RELATIONS:
        a, b = field_value(p, rel.lo), field_value(p, rel.hi)
        if not rel.holds(a, b):
            section, _, key = rel.lo.partition(".")
            unit = next(f.metadata["unit"] for f in fields(getattr(p, section)) if f.name == key)
            raise ValueError(f"{rel.lo} = {a!r} {unit}: must be {'below' if rel.strict else 'at most'} {rel.hi} = "
                             f"{b!r} {unit} ({rel.why})")
    if v.p_a >= v.p_s:
        raise ValueError(f"valve.p_a = {v.p_a!r} Pa: must be below valve.p_s = {v.p_s!r} Pa")
    if not max(v.p_a, d.p_min) < v.p_s_min <= v.p_s:
        raise ValueError(f"valve.p_s_min = {v.p_s_min!r} Pa: allowed range is (max(valve.p_a, domain.p_min), "
                         f"valve.p_s] = ({max(v.p_a, d.p_min):g}, {v.p_s:g}]")
    if v.p_s_min < v.p_s and (v.p_s > d.p_max or p.certificate.model_band != "domain"):
        raise ValueError(f"valve.p_s_min = {v.p_s_min!r} Pa: a supply range needs valve.p_s <= domain.p_max "
                         f"({v.p_s:g} > {d.p_max:g}?) and certificate.model_band = 'domain'")
    if not c.t_F_min <= c.t_F <= c.t_F_max:
        raise ValueError(
            f"controller.t_F = {c.t_F!r} s: allowed range is [controller.t_F_min, controller.t_F_max]"
            f" = [{c.t_F_min:g}, {c.t_F_max:g}]"
        )
    if c.gain_condition == "enforce":
        from design.observer import check_gains  # eq. (13) is written once, in the observer

        chk = check_gains(c.k1, c.k2, c.rho)
        if not chk.k2_ok:
            raise ValueError(f"controller.k2 = {c.k2!r} m/s^4: eq. (13) needs k2 > controller.rho = {c.rho!r} m/s^4 "
                             "(or controller.gain_condition = \"waive\")")
        if not chk.k1_ok:
            raise ValueError(f"controller.k1 = {c.k1!r} (m/s^3)/(m/s^2)^(1/2): eq. (13) needs k1 > 1.4 sqrt(k2 + rho) "
                             f"= {chk.k1_required:.6g} (or controller.gain_condition = \"waive\")")
    if p.certificate.phi_min < c.phi_floor:
        raise ValueError(f"certificate.phi_min = {p.certificate.phi_min!r} (m/s^3)/V: must be >= controller.phi_floor "
                         f"= {c.phi_floor!r} (m/s^3)/V, the smallest Phi the law divides by")
    rec = p.recovery
    if not c.t_F_min <= rec.t_replan <= c.t_F_max:
        raise ValueError(f"recovery.t_replan = {rec.t_replan!r} s: allowed range is [controller.t_F_min, "
                         f"controller.t_F_max] = [{c.t_F_min:g}, {c.t_F_max:g}]")
    if len(c.Q_diag) != 3:
        raise ValueError(f"controller.Q_diag = {list(c.Q_diag)!r}: expected 3 positive weights")
    if p.fit is not None:
        for name in ("phi", "psi_pos", "psi_neg"):
            coeffs = getattr(p.fit, name)
            if len(coeffs) != 6:
                raise ValueError(f"fit.{name} = {list(coeffs)!r}: expected 6 coefficients (degree 5)")
        lo, hi = p.fit.psi_positive_bar
        if not (lo * 1e5 <= d.p_min and d.p_max <= hi * 1e5):
            raise ValueError(f"domain = [{d.p_min:g}, {d.p_max:g}] Pa: the step evaluates the flow polynomials there "
                             f"(clamped), so it must lie inside fit.psi_positive_bar = [{lo:g}, {hi:g}] bar, "
                             "where both psi fits are positive")


def _apply_profile(data: dict[str, Any], profile: str) -> dict[str, Any]:
    """The document with ``[profile.<name>]``'s values in place of the defaults (one level of tables)."""
    profiles = data.get("profile", {})
    if not isinstance(profiles, dict) or profile not in profiles:
        names = sorted(profiles) if isinstance(profiles, dict) else []
        raise ValueError(f"profile = {profile!r}: allowed values are {names}")
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items() if k != "profile"}
    for section, values in profiles[profile].items():
        if section not in out or not isinstance(values, dict):
            raise ValueError(f"profile.{profile}.{section}: not a section of the parameter file")
        for key, value in values.items():
            if key not in out[section]:
                raise ValueError(f"profile.{profile}.{section}.{key}: unknown key of [{section}]")
            out[section][key] = value
    return out


def from_dict(data: dict[str, Any], source: str = "<dict>", profile: str | None = None) -> Params:
    """Validate a parsed TOML document and build :class:`Params`.

    ``profile`` (e.g. ``"paper"``) replaces values by those of ``[profile.<name>]``.

    Parameters
    ----------
    data : dict of str to Any
        The parsed document, values in the units of each field (SI; fits per bar^i).
    source : str
        Where it came from, kept in :attr:`Params.source`.
    profile : str, optional
        Name of a ``[profile.<name>]`` table to apply.

    Returns
    -------
    Params
        The validated parameters (SI units).

    Raises
    ------
    ValueError
        On a missing or unknown section or key, a value out of its range or a violated relation
        between fields; the message names the field.
    """
    if profile is not None:
        data = _apply_profile(data, profile)
    else:
        data = {k: v for k, v in data.items() if k != "profile"}
    sections = {"plant": Plant, "domain": Domain, "valve": Valve, "controller": Controller,
                "recovery": Recovery, "guard": Guard, "certificate": Certificate, "estimator": Estimator,
                "sensors": Sensors}
    unknown = sorted(set(data) - set(sections) - {"fit"})
    if unknown:
        raise ValueError(f"[{unknown[0]}]: unknown section; allowed are {sorted([*sections, 'fit', 'profile'])}")
    built: dict[str, Any] = {}
    for name, cls in sections.items():
        if name not in data:
            raise ValueError(f"[{name}]: missing section")
        built[name] = _build(cls, data[name], name)
    fit = _build(Fit, data["fit"], "fit") if "fit" in data else None
    p = Params(**built, fit=fit, source=source, profile=profile or "")
    _cross_checks(p)
    return p


def load(path: str | Path = DEFAULT_PATH, *, require_fit: bool = True, profile: str | None = None) -> Params:
    """Load and validate the parameter file.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML file (default ``design/actuator.toml``).
    require_fit : bool
        Raise when the file has no ``[fit]``.
    profile : str, optional
        Name of a ``[profile.<name>]`` table to apply (e.g. ``"paper"``).

    Returns
    -------
    Params
        The validated parameters (SI units; fits in kg/s and kg/(s V) per bar^i).

    Raises
    ------
    ValueError
        On a missing or unreadable file, bad TOML, a missing/unknown key or
        a value out of range. The message names the field.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"parameter file {str(path)!r}: cannot be read ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"parameter file {str(path)!r}: not valid TOML ({exc})") from None
    p = from_dict(data, source=str(path), profile=profile)
    if require_fit and p.fit is None:
        raise ValueError(f"[fit] in {str(path)!r}: missing; run `python -m harness.design_cli fit` to identify the "
                         "polynomials")
    return p


def fit_of(p: Params) -> Fit:
    """The fitted polynomials, or a clear error when the file has none.

    Parameters
    ----------
    p : Params
        Loaded parameters.

    Returns
    -------
    Fit
        ``p.fit``: ascending coefficients in p [bar]; phi in kg/s, psi in kg/(s V).

    Raises
    ------
    ValueError
        When ``p.fit`` is None.
    """
    if p.fit is None:
        raise ValueError("[fit]: missing; run `python -m harness.design_cli fit` to identify the polynomials")
    return p.fit
