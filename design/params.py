"""Parameters of the actuator, the bench valve and the controller.

One human-editable TOML file (``design/actuator.toml``) is loaded into frozen,
typed dataclasses. Each field's unit and allowed range sit in its metadata,
so the unit is written in exactly one place and every bad value raises a
:class:`ValueError` that names the field, the value and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

DEFAULT_PATH = Path(__file__).with_name("actuator.toml")

INF = math.inf

# Hard limits on t_F [s]: the embedded init (design.nominal.delta0_sx) is checked against the
# definition in long double to 1e-10 relative over the configured [t_F_min, t_F_max] of each
# profile (tests/test_model_domain.py); below 10 ms the plan's Gramian is near singular.
T_F_VERIFIED = (0.01, 10.0)


def _f(unit: str, lo: float = -INF, hi: float = INF, *, lo_open: bool = False) -> Any:
    """Field with unit and allowed range ``[lo, hi]`` (``(lo, hi]`` if lo_open)."""
    return field(metadata={"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open})


@dataclass(frozen=True)
class Plant:
    """Paper Table I."""

    b_v: float = _f("N/(m/s)", 0.0)
    k: float = _f("1", 1.0, 1.67)
    r: float = _f("J/(kg K)", 0.0, lo_open=True)
    T: float = _f("K", 0.0, lo_open=True)
    M: float = _f("kg", 0.0, lo_open=True)
    S: float = _f("m^2", 0.0, lo_open=True)
    V0: float = _f("m^3", 0.0, lo_open=True)
    F_max: float = _f("N", 0.0, lo_open=True)
    y_stop: float = _f("m", 0.0, lo_open=True)
    k_stop: float = _f("N/m", 0.0)
    c_stop: float = _f("N/(m/s)", 0.0)


@dataclass(frozen=True)
class Domain:
    """Operating domain of the paper's section II."""

    y_max: float = _f("m", 0.0, lo_open=True)
    v_max: float = _f("m/s", 0.0, lo_open=True)
    p_min: float = _f("Pa", 0.0, lo_open=True)
    p_max: float = _f("Pa", 0.0, lo_open=True)
    u_max: float = _f("V", 0.0, lo_open=True)


@dataclass(frozen=True)
class Valve:
    """ISO 6358 bench valve (valve-model.md)."""

    p_s: float = _f("Pa", 0.0, lo_open=True)
    p_a: float = _f("Pa", 0.0, lo_open=True)
    rho0: float = _f("kg/m^3", 0.0, lo_open=True)
    T0: float = _f("K", 0.0, lo_open=True)
    b: float = _f("1", 0.0, 1.0, lo_open=True)
    C_max: float = _f("m^3/(s Pa)", 0.0, lo_open=True)
    C_leak: float = _f("m^3/(s Pa)", 0.0)


@dataclass(frozen=True)
class Controller:
    """Design constants of the controller (paper sections III-IV)."""

    Ts: float = _f("s", 0.0, 0.1, lo_open=True)
    t_F: float = _f("s", 0.0, lo_open=True)
    t_F_min: float = _f("s", T_F_VERIFIED[0], T_F_VERIFIED[1])
    t_F_max: float = _f("s", T_F_VERIFIED[0], T_F_VERIFIED[1])
    Q_diag: tuple[float, float, float] = _f("1", 0.0, lo_open=True)
    k1: float = _f("(m/s^3)/(m/s^2)^(1/2)", 0.0, lo_open=True)
    k2: float = _f("m/s^4", 0.0, lo_open=True)
    rho: float = _f("m/s^4", 0.0)
    observer: str = field(metadata={"unit": "", "choices": ("implicit", "explicit")})
    z_extrapolation: float = _f("samples", 0.0, 2.0)
    K_ism: float = _f("m/s^3", 0.0, lo_open=True)
    phi_floor: float = _f("(m/s^3)/V", 0.0, lo_open=True)
    decomposition: str = field(metadata={"unit": "", "choices": ("model", "acceleration")})


@dataclass(frozen=True)
class Estimator:
    """The state estimator inside the step (design.estimator): what gives the law y', y''."""

    kind: str = field(metadata={"unit": "", "choices": ("measured", "levant", "eso")})
    L: float = _f("m/s^3", 0.0, lo_open=True)
    q_w: float = _f("(m/s^5)^2/Hz", 0.0, lo_open=True)
    q_j: float = _f("(m/s^3)^2/Hz", 0.0)
    sigma_y: float = _f("m", 0.0)
    q_y: float = _f("m", 0.0)


@dataclass(frozen=True)
class Sensors:
    """The bench's sensors as the simulated bench produces them (truth side; harness.sensors)."""

    y_quant: float = _f("m", 0.0)
    y_noise: float = _f("m", 0.0)
    p_noise: float = _f("Pa", 0.0)
    p_offset: float = _f("Pa", 0.0)
    delay: int = _f("samples", 0, 10)


@dataclass(frozen=True)
class Recovery:
    """Saturation-aware recovery law, used while the predefined-time plan cannot be followed.

    Linear region: :math:`s^3 + k_a s^2 + k_a k_v s + k_a k_v k_p`; Hurwitz iff k_a > k_p.
    """

    k_p: float = _f("1/s", 0.0, lo_open=True)
    k_v: float = _f("1/s", 0.0, lo_open=True)
    k_a: float = _f("1/s", 0.0, lo_open=True)
    v_lim: float = _f("m/s", 0.0, lo_open=True)
    a_lim: float = _f("m/s^2", 0.0, lo_open=True)
    exit_sigma: float = _f("m", 0.0, lo_open=True)
    exit_dsigma: float = _f("m/s", 0.0, lo_open=True)
    exit_ddsigma: float = _f("m/s^2", 0.0, lo_open=True)
    t_replan: float = _f("s", 0.0, lo_open=True)
    y_contact: float = _f("m", 0.0, lo_open=True)


@dataclass(frozen=True)
class Guard:
    """Plausibility limits the embedded step checks before using an input."""

    p_lo: float = _f("Pa", 0.0, lo_open=True)
    p_hi: float = _f("Pa", 0.0, lo_open=True)
    y_abs: float = _f("m", 0.0, lo_open=True)
    v_abs: float = _f("m/s", 0.0, lo_open=True)
    a_abs: float = _f("m/s^2", 0.0, lo_open=True)
    y_ref_abs: float = _f("m", 0.0, lo_open=True)
    dy_ref_abs: float = _f("m/s", 0.0, lo_open=True)
    ddy_ref_abs: float = _f("m/s^2", 0.0, lo_open=True)
    dddy_ref_abs: float = _f("m/s^3", 0.0, lo_open=True)
    ref_jump: float = _f("m", 0.0, lo_open=True)


@dataclass(frozen=True)
class Certificate:
    """Settings of the relative-degree certificate."""

    phi_min: float = _f("(m/s^3)/V", 0.0, lo_open=True)
    grid: int = _f("1", 3, 401)
    boxes: int = _f("1", 2, 400)


@dataclass(frozen=True)
class Residual:
    """Residual of one polynomial fit against the ISO 6358 characteristic."""

    max_abs: float = _f("kg/s or kg/(s V)", 0.0)
    rms_abs: float = _f("kg/s or kg/(s V)", 0.0)
    max_rel: float = _f("1", 0.0)
    rms_rel: float = _f("1", 0.0)


@dataclass(frozen=True)
class Fit:
    """5th-order flow polynomials, ascending coefficients, argument p in bar.

    ``phi`` gives kg/s, ``psi_pos`` and ``psi_neg`` give kg/(s V).
    """

    phi: tuple[float, ...] = _f("kg/s per bar^i")
    psi_pos: tuple[float, ...] = _f("kg/(s V) per bar^i")
    psi_neg: tuple[float, ...] = _f("kg/(s V) per bar^i")
    residual_phi: Residual = field(metadata={"unit": ""})
    residual_psi_pos: Residual = field(metadata={"unit": ""})
    residual_psi_neg: Residual = field(metadata={"unit": ""})
    psi_positive_bar: tuple[float, float] = _f("bar")


@dataclass(frozen=True)
class Params:
    """Everything the design uses, as loaded from the TOML file."""

    plant: Plant
    domain: Domain
    valve: Valve
    controller: Controller
    recovery: Recovery
    guard: Guard
    certificate: Certificate
    estimator: Estimator
    sensors: Sensors
    fit: Fit | None
    source: str = ""
    profile: str = ""


def _check_number(name: str, value: Any, meta: dict[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {value!r}: expected a number in {meta.get('unit', '')}")
    v = float(value)
    lo, hi, lo_open = meta.get("lo", -INF), meta.get("hi", INF), meta.get("lo_open", False)
    bad = not math.isfinite(v) or v > hi or (v <= lo if lo_open else v < lo)
    if bad:
        left = "(" if lo_open else "["
        raise ValueError(f"{name} = {value!r} {meta['unit']}: allowed range is {left}{lo:g}, {hi:g}]")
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


def _cross_checks(p: Params) -> None:
    """Relations between fields that no single range expresses."""
    d, pl, c, v = p.domain, p.plant, p.controller, p.valve
    if d.p_min >= d.p_max:
        raise ValueError(f"domain.p_min = {d.p_min!r} Pa: must be below domain.p_max = {d.p_max!r} Pa")
    if pl.V0 <= pl.S * d.y_max:
        raise ValueError(
            f"plant.V0 = {pl.V0!r} m^3: must exceed plant.S * domain.y_max = {pl.S * d.y_max!r} m^3 "
            "so both chamber volumes stay positive over the stroke"
        )
    if not d.y_max <= pl.y_stop < pl.V0 / pl.S:
        raise ValueError(f"plant.y_stop = {pl.y_stop!r} m: allowed range is [domain.y_max, plant.V0 / plant.S) "
                         f"= [{d.y_max:g}, {pl.V0 / pl.S:g})")
    if not pl.y_stop < p.guard.y_abs < pl.V0 / pl.S:
        raise ValueError(f"guard.y_abs = {p.guard.y_abs!r} m: allowed range is (plant.y_stop, plant.V0 / plant.S) "
                         f"= ({pl.y_stop:g}, {pl.V0 / pl.S:g}): a carriage resting on an end stop must not be a fault")
    if p.guard.p_lo >= p.guard.p_hi:
        raise ValueError(f"guard.p_lo = {p.guard.p_lo!r} Pa: must be below guard.p_hi = {p.guard.p_hi!r} Pa")
    if v.p_a >= v.p_s:
        raise ValueError(f"valve.p_a = {v.p_a!r} Pa: must be below valve.p_s = {v.p_s!r} Pa")
    if not c.t_F_min <= c.t_F <= c.t_F_max:
        raise ValueError(
            f"controller.t_F = {c.t_F!r} s: allowed range is [controller.t_F_min, controller.t_F_max]"
            f" = [{c.t_F_min:g}, {c.t_F_max:g}]"
        )
    rec = p.recovery
    if rec.k_a <= rec.k_p:
        raise ValueError(f"recovery.k_a = {rec.k_a!r} 1/s: must exceed recovery.k_p = {rec.k_p!r} 1/s "
                         "(Routh: the recovery loop is unstable otherwise)")
    if rec.v_lim >= d.v_max:
        raise ValueError(f"recovery.v_lim = {rec.v_lim!r} m/s: allowed range is (0, domain.v_max = {d.v_max:g})")
    if not p.guard.y_ref_abs < rec.y_contact <= pl.y_stop:
        raise ValueError(f"recovery.y_contact = {rec.y_contact!r} m: allowed range is (guard.y_ref_abs, plant.y_stop] "
                         f"= ({p.guard.y_ref_abs:g}, {pl.y_stop:g}]: tracking a legal reference must not read as "
                         "contact, and the stop must")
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
        raise ValueError(f"[fit] in {str(path)!r}: missing; run `python -m design fit` to identify the polynomials")
    return p


def fit_of(p: Params) -> Fit:
    """The fitted polynomials, or a clear error when the file has none."""
    if p.fit is None:
        raise ValueError("[fit]: missing; run `python -m design fit` to identify the polynomials")
    return p.fit
