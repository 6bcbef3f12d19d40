"""The certificate's verdict (design/certificate.py): it fails when Phi >= phi_min is not proved on the
band the step clamps its model to, ``verify`` and ``python -m codegen`` refuse such a file, and the
explicit ``[certificate] model_band = "certified"`` clamps the model to a band that is proved.

Independent references: the closed form of Phi (tests/closed_forms.py, spec section 3, eq. (3)) at the
corner and over a sample of the band; the bigger cylinder's numbers are those a user reported
(M = 10 kg, S = 0.008 m^2, V0 = 700e-6 m^3: min Phi about 39.085 (m/s^3)/V, below 50).
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from design import certificate, enclosure, guard
from design import params as params_mod
from design.certificate_report import percent_floor
from design.params import Params
from tests.closed_forms import closed_form_phi

ROOT = Path(__file__).resolve().parents[1]
BAR = 1e5
PHI_TOL = 1e-9  # relative: closed form against the certificate's point value (both double evaluations)


def _bigger_cylinder_text(model_band: str) -> str:
    text = params_mod.DEFAULT_PATH.read_text()
    # A certified sub-band is for a fixed supply (the loader refuses it with a supply range).
    fixed = ("p_s_min = 5.0e5", "p_s_min = 7.0e5") if model_band == "certified" else ("", "")
    for old, new in (("M = 3.4 ", "M = 10.0"), ("S = 0.0045", "S = 0.008 "), ("V0 = 340e-6", "V0 = 700e-6"),
                     ('model_band = "domain"', f'model_band = "{model_band}"'), fixed):
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


@pytest.fixture(scope="module")
def big_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("big")
    out = {}
    for band in ("domain", "certified"):
        out[band] = d / f"big_{band}.toml"
        out[band].write_text(_bigger_cylinder_text(band))
    return out


@pytest.fixture(scope="module")
def big(big_files: dict[str, Path]) -> Params:
    return params_mod.load(big_files["domain"])


@pytest.fixture(scope="module")
def big_cert(big: Params) -> certificate.Certificate:
    return certificate.certify(big)


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_bigger_cylinder_fails_with_the_corner_and_the_bound(big: Params, big_cert: certificate.Certificate) -> None:
    assert not big_cert.passed
    worst = min(big_cert.signs, key=lambda s: s.min_upper)
    pt = worst.min_upper_point
    x = np.array([[pt["p_N"]], [pt["p_P"]], [0.0], [pt["y"]]])
    phi_cf = float(closed_form_phi(big, x, worst.sign)[0])
    # The refuting point is a point of the domain where the closed form is below the bound.
    assert phi_cf < big.certificate.phi_min
    np.testing.assert_allclose(worst.min_upper, phi_cf, rtol=PHI_TOL)
    assert worst.interval_min <= phi_cf
    # The minimum sits at the corner where the volumes are largest (p_N = 1 bar, p_P = 7 bar for u > 0).
    assert (pt["p_N"], pt["p_P"]) == ((1e5, 7e5) if worst.sign > 0 else (7e5, 1e5))
    text = certificate.format_certificate(big_cert)
    last = text.splitlines()[-1]
    assert last.startswith("FAIL: Phi >= 50 (m/s^3)/V is not proved on the model band p_N, p_P in [1, 7] bar")
    assert f"min Phi in [{worst.interval_min:.4f}, {worst.min_upper:.4f}]" in last
    assert "p_N = 1.000 bar, p_P = 7.000 bar" in last or "p_N = 7.000 bar, p_P = 1.000 bar" in last
    assert 'model_band = "certified"' in last
    # Nearly all of the domain is proved, and the fraction must not read as 100 %.
    assert 0.999 < big_cert.certified_fraction < 1.0
    assert "100 %" not in text and "100.0 %" not in text


def test_verify_and_codegen_refuse_the_bigger_cylinder(big_files: dict[str, Path], tmp_path: Path) -> None:
    v = _run("harness.design_cli", "--params", str(big_files["domain"]), "verify")
    assert v.returncode == 1, v.stdout + v.stderr
    assert v.stdout.splitlines()[-1].startswith("FAIL:")
    out = tmp_path / "gen"
    g = _run("codegen", "--params", str(big_files["domain"]), "--out", str(out))
    assert g.returncode == 1, g.stdout + g.stderr
    err = [ln for ln in g.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and "certificate does not hold, nothing generated" in err[0] and "FAIL:" in err[0]
    assert not out.exists()


def test_certified_band_is_proved_clamped_and_stated(big_files: dict[str, Path], tmp_path: Path) -> None:
    q = params_mod.load(big_files["certified"])
    c = certificate.certify(q)
    assert c.passed and c.model_band_source == "certified"
    lo, hi = c.model_band["p_N"]
    assert c.model_band["p_P"] == [lo, hi] and c.model_band["y"] == [-0.072, 0.072]
    sub_lo, sub_hi = c.certified_subdomain["p_N"]
    assert sub_lo <= lo < hi <= sub_hi and 1e5 < lo < 1.1e5 and 6.9e5 < hi < 7e5
    assert certificate.model_band(q) == (lo, hi)
    # The claim, checked on the closed form: Phi >= 50 at 2e5 random points of the band and its corners.
    rng = np.random.default_rng(24)
    n = 200_000
    X = np.vstack([rng.uniform(lo, hi, n), rng.uniform(lo, hi, n), np.zeros(n), rng.uniform(-0.072, 0.072, n)])
    X[:2, :4] = [[lo, lo, hi, hi], [hi, lo, lo, hi]]
    for sign in (1, -1):
        assert float(np.min(closed_form_phi(q, X, sign))) >= q.certificate.phi_min
    # The step's model point clamps the pressures to the band, not to the domain.
    x = ca.SX.sym("x", 4)
    mp = ca.Function("mp", [x], [guard.model_point(q, x)])
    np.testing.assert_array_equal(np.asarray(mp([0.5e5, 8e5, 0.3, 0.08])).ravel(), [lo, hi, 0.3, 0.072])
    # verify passes and says which band; the generated header states it.
    v = _run("harness.design_cli", "--params", str(big_files["certified"]), "verify")
    assert v.returncode == 0, v.stdout + v.stderr
    assert v.stdout.splitlines()[-1].startswith("PASS:") and "certified sub-domain" in v.stdout.splitlines()[-1]
    out = tmp_path / "gen"
    g = _run("codegen", "--params", str(big_files["certified"]), "--out", str(out))
    assert g.returncode == 0, g.stderr
    header = (out / "pt3sm.h").read_text()
    assert f"#define PT3SM_MODEL_P_MIN  {lo:.1f}" in header and f"#define PT3SM_MODEL_P_MAX  {hi:.1f}" in header
    assert "the certified sub-domain of the domain [100000, 700000] Pa" in header


def test_default_file_passes_on_the_whole_domain() -> None:
    p = params_mod.load()
    c = certificate.certify(p)
    assert c.passed and c.model_band_source == "domain" and c.certified_fraction == 1.0
    assert c.model_band == c.domain
    assert certificate.model_band(p) == (p.domain.p_min, p.domain.p_max)
    assert certificate.format_certificate(c).splitlines()[-1].startswith("PASS:")


def test_certified_mode_without_a_band_fails(big: Params) -> None:
    # A bound above Phi at the domain's centre (about 1196 (m/s^3)/V there for the default cylinder, closed form)
    # leaves no symmetric band: the verdict fails and the step cannot be built on a band.
    p = params_mod.load()
    centre = np.array([[4e5], [4e5], [0.0], [0.0]])
    assert max(float(closed_form_phi(p, centre, s)[0]) for s in (1, -1)) < 1250.0
    q = replace(p, certificate=replace(p.certificate, phi_min=1250.0, boxes=2, grid=5, model_band="certified"))
    c = certificate.certify(q)
    assert not c.passed and c.model_band == {}
    assert certificate.format_certificate(c).splitlines()[-1].startswith("FAIL:")
    with pytest.raises(ValueError, match="certificate.model_band = 'certified'"):
        certificate.model_band(q)


def test_unit_slip_is_bounded_by_the_box_budget() -> None:
    # V0 in cm^3 (340 for 340e-6 m^3), past the loader: Phi is tiny everywhere, nothing is provable, and the
    # proof used to split every box 14 times. The budget stops it; the verdict is FAIL.
    p = params_mod.load()
    q = replace(p, plant=replace(p.plant, V0=340.0))
    c = certificate.certify(q)
    assert not c.passed
    per_sign = (enclosure.MAX_DEPTH + 1) * 2 * enclosure.MAX_OPEN_BOXES
    assert c.boxes <= 2 * per_sign
    assert all(s.min_boxes <= (enclosure.MIN_MAX_DEPTH + 1) * 2 * enclosure.MAX_OPEN_BOXES for s in c.signs)


@pytest.mark.parametrize(("fraction", "text"), [
    (1.0, "100 %"),
    (0.9999415432965314, "99.994 % (0.00585 % not proved)"),
    (1.0 - 1e-12, "99.999 % (1e-10 % not proved)"),
    (0.5, "50.000 % (50 % not proved)"),
])
def test_percent_is_rounded_down(fraction: float, text: str) -> None:
    assert percent_floor(fraction) == text
