"""Parameter file: loading and validation (design/params.py).

Every bad value must raise a ValueError whose message names the field and the
offending value, so that a user editing ``design/actuator.toml`` by hand knows
what to fix.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from design import params

TOML_PATH = Path(params.DEFAULT_PATH)


@pytest.fixture()
def doc() -> dict[str, Any]:
    """A fresh, mutable copy of the real parameter document."""
    with TOML_PATH.open("rb") as fh:
        return copy.deepcopy(tomllib.load(fh))


def _raises(data: dict[str, Any], *fragments: str) -> str:
    with pytest.raises(ValueError) as info:
        params.from_dict(data)
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in error message {msg!r}"
    return msg


# --- the real file -----------------------------------------------------------


def test_load_real_file() -> None:
    p = params.load()
    assert p.source == str(TOML_PATH)
    # Paper Table I (spec section 2), V0 in the 1e-6 reading.
    np.testing.assert_allclose(
        [p.plant.b_v, p.plant.k, p.plant.r, p.plant.T, p.plant.M, p.plant.S, p.plant.V0],
        [50.0, 1.2, 287.0, 293.0, 3.4, 0.0045, 340e-6], rtol=0, atol=0)
    # Operating domain, spec section 2: |y| < 72 mm, |v| < 1 m/s, 1..7 bar, |u| <= 10 V.
    np.testing.assert_allclose(
        [p.domain.y_max, p.domain.v_max, p.domain.p_min, p.domain.p_max, p.domain.u_max],
        [0.072, 1.0, 1e5, 7e5, 10.0], rtol=0, atol=0)
    # valve-model.md table.
    np.testing.assert_allclose(
        [p.valve.p_s, p.valve.p_a, p.valve.rho0, p.valve.T0, p.valve.b, p.valve.C_max, p.valve.C_leak],
        [7e5, 1e5, 1.185, 293.15, 0.3, 2.5e-8, 2.5e-10], rtol=0, atol=0)
    # Every other value as the file states it, read here with tomllib (the file is in SI units, so the
    # loader keeps each value unchanged): a key landing in the wrong field or a changed value fails.
    with TOML_PATH.open("rb") as fh:
        doc = tomllib.load(fh)
    doc.pop("profile")
    assert set(doc) == {"plant", "domain", "valve", "controller", "estimator", "sensors", "recovery", "guard",
                        "certificate", "fit"}

    def same(obj: Any, table: dict[str, Any], prefix: str) -> int:
        n = 0
        for key, value in table.items():
            got = getattr(obj, key)
            if isinstance(value, dict):
                n += same(got, value, f"{prefix}{key}.")
                continue
            want = tuple(value) if isinstance(value, list) else value
            assert got == want, (f"{prefix}{key}", got, want)
            n += 1
        return n

    n_values = sum(same(getattr(p, sec), table, f"{sec}.") for sec, table in doc.items())
    assert n_values >= 90  # not vacuous: the file holds 95
    assert isinstance(p.certificate.grid, int)  # integer fields stay integers


def test_from_dict_equals_load(doc: dict[str, Any]) -> None:
    a = params.from_dict(doc)
    b = params.load()
    assert a.plant == b.plant and a.domain == b.domain and a.fit == b.fit and a.controller == b.controller


def test_params_are_frozen() -> None:
    p = params.load()
    with pytest.raises(AttributeError):
        p.plant.M = 1.0  # type: ignore[misc]


# --- single bad values ---------------------------------------------------------


@pytest.mark.parametrize("value", [-3.4, 0.0])
def test_nonpositive_mass(doc: dict[str, Any], value: float) -> None:
    doc["plant"]["M"] = value
    _raises(doc, "plant.M", repr(value))


@pytest.mark.parametrize("value", [math.inf, math.nan])
def test_nonfinite_value(doc: dict[str, Any], value: float) -> None:
    doc["plant"]["M"] = value
    _raises(doc, "plant.M", repr(value))


@pytest.mark.parametrize("section,key,value", [
    ("plant", "k", 2.0),            # polytropic constant above 1.67
    ("valve", "b", 1.5),            # critical ratio above 1
    ("controller", "Ts", 0.5),      # sample period above 0.1 s
    ("certificate", "grid", 2),     # fewer than 3 grid points
    ("domain", "u_max", -10.0),
])
def test_out_of_range(doc: dict[str, Any], section: str, key: str, value: float) -> None:
    doc[section][key] = value
    _raises(doc, f"{section}.{key}", repr(value))


def test_v0_not_above_stroke_volume(doc: dict[str, Any]) -> None:
    # V0 <= S * y_max would make V_N(y_max) <= 0 (spec section 2, the 1e-6 reading of V0).
    bad = doc["plant"]["S"] * doc["domain"]["y_max"]
    doc["plant"]["V0"] = bad
    _raises(doc, "plant.V0", repr(bad))
    doc["plant"]["V0"] = 0.5 * bad
    _raises(doc, "plant.V0", repr(0.5 * bad))


def test_v0_length_beyond_ten_strokes(doc: dict[str, Any]) -> None:
    # V0 / S is the half-chamber length at mid-stroke; 0.05 m^3 on 0.0045 m^2 is 11 m for a 72 mm stroke.
    doc["plant"]["V0"] = 0.05
    msg = _raises(doc, "plant.V0 = 0.05 m^3", "V0 / S = 11.11 m", "(0.072, 0.72] m")
    assert "\n" not in msg
    doc["plant"]["V0"] = 10 * 0.072 * doc["plant"]["S"]  # exactly 10 strokes: allowed
    params.from_dict(doc)


@pytest.mark.parametrize(("key", "value", "unit", "hi"), [
    ("V0", 340.0, "m^3", "0.1"),     # 340 cm^3 written in m^3 units
    ("S", 45.0, "m^2", "0.1"),       # 45 cm^2
    ("M", 3400.0, "kg", "1000"),     # grams
])
def test_unit_slips_name_the_field(doc: dict[str, Any], key: str, value: float, unit: str, hi: str) -> None:
    # The field itself is named, not a relation that involves it (S = 45 used to blame V0).
    doc["plant"][key] = value
    msg = _raises(doc, f"plant.{key} = {value!r} {unit}: allowed range is (0, {hi}]", "unit")
    assert msg.startswith(f"plant.{key} ")


def test_gain_condition_is_a_load_error_unless_waived(doc: dict[str, Any]) -> None:
    # The paper, eq. (13) as read (spec section 6): k2 > rho, k1 > 1.4 sqrt(k2 + rho).
    doc["controller"]["k2"] = 30.0
    _raises(doc, "controller.k2 = 30.0 m/s^4", "k2 > controller.rho = 40.5", 'gain_condition = "waive"')
    doc["controller"]["k2"] = 1500.0
    k1_req = 1.4 * math.sqrt(1500.0 + 40.5)  # 54.95...
    doc["controller"]["k1"] = 0.99 * k1_req
    _raises(doc, f"controller.k1 = {0.99 * k1_req!r}", f"{k1_req:.6g}")
    doc["controller"]["gain_condition"] = "waive"
    assert params.from_dict(doc).controller.gain_condition == "waive"


def test_paper_profile_waives_the_gain_condition() -> None:
    # The paper's gains k1 = 700, k2 = 1000 against rho = 1100 (spec section 9) fail eq. (13) as read.
    p = params.load(profile="paper")
    assert (p.controller.k2, p.controller.rho, p.controller.gain_condition) == (1000.0, 1100.0, "waive")


def test_optional_keys_take_their_defaults(doc: dict[str, Any]) -> None:
    del doc["controller"]["gain_condition"], doc["certificate"]["model_band"]
    p = params.from_dict(doc)
    assert (p.controller.gain_condition, p.certificate.model_band) == ("enforce", "domain")
    doc["certificate"]["model_band"] = "sub"
    _raises(doc, "certificate.model_band = 'sub'", "['domain', 'certified']")


def test_certificate_bound_below_the_law_floor(doc: dict[str, Any]) -> None:
    doc["certificate"]["phi_min"] = 40.0
    _raises(doc, "certificate.phi_min = 40.0", "controller.phi_floor = 50.0")


@pytest.mark.parametrize("p_min", [7.0e5, 8.0e5])
def test_p_min_not_below_p_max(doc: dict[str, Any], p_min: float) -> None:
    doc["domain"]["p_min"] = p_min
    _raises(doc, "domain.p_min", repr(p_min), "domain.p_max")


def test_p_a_not_below_p_s(doc: dict[str, Any]) -> None:
    doc["valve"]["p_a"] = 8.0e5
    _raises(doc, "valve.p_a", repr(8.0e5))


def test_y_stop_outside_stroke(doc: dict[str, Any]) -> None:
    # End stops must lie between the operating stroke and the cylinder end V0/S (75.6 mm).
    for bad in (0.07, 0.08):
        doc["plant"]["y_stop"] = bad
        _raises(doc, "plant.y_stop", repr(bad))


def test_guard_band_inverted(doc: dict[str, Any]) -> None:
    doc["guard"]["p_lo"] = 9.5e5
    _raises(doc, "guard.p_lo", repr(9.5e5))


def test_t_f_outside_its_bounds(doc: dict[str, Any]) -> None:
    doc["controller"]["t_F"] = 20.0
    _raises(doc, "controller.t_F", repr(20.0))


@pytest.mark.parametrize("section,key", [("plant", "M"), ("valve", "C_max"), ("controller", "observer"),
                                         ("certificate", "boxes"), ("fit", "phi")])
def test_missing_key(doc: dict[str, Any], section: str, key: str) -> None:
    del doc[section][key]
    msg = _raises(doc, f"{section}.{key}")
    assert "missing" in msg


def test_missing_section(doc: dict[str, Any]) -> None:
    del doc["valve"]
    _raises(doc, "[valve]", "missing")


def test_typo_key(doc: dict[str, Any]) -> None:
    doc["plant"]["Mass"] = doc["plant"].pop("M")
    msg = _raises(doc, "plant.Mass", "3.4")
    assert "unknown key" in msg


def test_extra_key(doc: dict[str, Any]) -> None:
    doc["controller"]["k3"] = 5.0
    _raises(doc, "controller.k3", "5.0")


def test_unknown_section(doc: dict[str, Any]) -> None:
    doc["plnat"] = {"M": 3.4}
    msg = _raises(doc, "[plnat]")
    assert "unknown section" in msg


@pytest.mark.parametrize("value", ["heavy", "3.4", True, {"x": 1}])
def test_non_numeric(doc: dict[str, Any], value: Any) -> None:
    # A list for a scalar field is covered separately (test_list_for_scalar_field).
    doc["plant"]["M"] = value
    _raises(doc, "plant.M", repr(value))


def test_list_for_scalar_field(doc: dict[str, Any]) -> None:
    doc["plant"]["M"] = [3.4]
    _raises(doc, "plant.M", "[3.4]")


def test_non_integer_for_integer_field(doc: dict[str, Any]) -> None:
    doc["certificate"]["grid"] = 41.5
    _raises(doc, "certificate.grid", "41.5")


def test_bad_list_entry(doc: dict[str, Any]) -> None:
    doc["controller"]["Q_diag"] = [1.0, -1.0, 1.0]
    _raises(doc, "controller.Q_diag[1]", "-1.0")
    doc["controller"]["Q_diag"] = [1.0, 1.0]
    _raises(doc, "controller.Q_diag", "[1.0, 1.0]")


def test_fit_wrong_degree(doc: dict[str, Any]) -> None:
    doc["fit"]["phi"] = doc["fit"]["phi"][:5]
    _raises(doc, "fit.phi")


def test_section_not_a_table(doc: dict[str, Any]) -> None:
    doc["plant"] = 3.4
    _raises(doc, "[plant]", "3.4")


@pytest.mark.parametrize("value", ["kalman", "Implicit", 1])
def test_observer_not_in_choices(doc: dict[str, Any], value: Any) -> None:
    doc["controller"]["observer"] = value
    msg = _raises(doc, "controller.observer", repr(value))
    assert "implicit" in msg and "explicit" in msg


# --- files ---------------------------------------------------------------------------


def test_load_bad_value_from_file(tmp_path: Path) -> None:
    text = TOML_PATH.read_text()
    bad, n = re.subn(r"(?m)^M = 3\.4", "M = -3.4", text)
    assert n == 1
    path = tmp_path / "bad.toml"
    path.write_text(bad)
    with pytest.raises(ValueError, match=r"plant\.M = -3\.4"):
        params.load(path)


def test_bad_toml(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(TOML_PATH.read_text() + "\nthis is = = not toml\n")
    with pytest.raises(ValueError) as info:
        params.load(path)
    assert str(path) in str(info.value) and "TOML" in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ValueError) as info:
        params.load(path)
    assert str(path) in str(info.value)


def test_missing_fit_section(tmp_path: Path, doc: dict[str, Any]) -> None:
    text = TOML_PATH.read_text()
    no_fit = text[: text.index("# --- BEGIN FIT")]
    path = tmp_path / "nofit.toml"
    path.write_text(no_fit)
    with pytest.raises(ValueError, match=r"\[fit\]"):
        params.load(path)
    p = params.load(path, require_fit=False)
    assert p.fit is None
    with pytest.raises(ValueError, match=r"\[fit\]"):
        params.fit_of(p)
