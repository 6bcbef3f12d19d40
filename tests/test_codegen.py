"""The generated C: fresh, reproducible, strict-clean with gcc and clang, exporting only the API."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen import build
from codegen.__main__ import main, stale_diff
from codegen.generate import GENERATED, ROOT, TARGETS, Generated, render, write_tree
from design import control_law, params
from harness.sil import SymbolicController

EXAMPLE = ROOT / "examples" / "loop_1ms.c"
# RTOL of the example replay: C and the CasADi VM run the same IEEE operations in the
# same order, so they agree to the last bit; 1e-12 only leaves room for a libm ulp.
RTOL = 1e-12
# Symbols the toolchain itself puts in a shared library's dynamic table.
TOOLCHAIN_SYMBOLS = {"_init", "_fini", "_edata", "_end", "__bss_start"}
DIFF_LINES = 200  # of a stale generated/ shown in the failure


@pytest.fixture(scope="module")
def fresh() -> Generated:
    return render(params.load())


@pytest.fixture(scope="module", params=build.COMPILERS)
def lib(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> build.Library:
    """The library built from the committed generated/ with one compiler, into a tmp dir."""
    cc = request.param
    if cc not in build.available_compilers():
        pytest.skip(f"{cc} not installed (CI installs gcc and clang with apt)")
    return build.build_library(cc, GENERATED, tmp_path_factory.mktemp(f"build-{cc}"))


def test_generated_is_up_to_date(fresh: Generated, tmp_path: Path) -> None:
    write_tree(fresh.files, tmp_path / "generated")  # the same writer `make codegen` uses
    on_disk = {p.name: p.read_bytes() for p in (tmp_path / "generated").iterdir()}
    assert on_disk == fresh.files
    diff = stale_diff(fresh, GENERATED).splitlines()
    if diff:
        more = f"\n... ({len(diff) - DIFF_LINES} more diff lines)" if len(diff) > DIFF_LINES else ""
        pytest.fail("generated/ is stale: run `make codegen`\n" + "\n".join(diff[:DIFF_LINES]) + more
                    + "\ngenerated/ is stale: run `make codegen`", pytrace=False)


def test_generation_is_byte_reproducible(fresh: Generated) -> None:
    again = render(params.load())
    assert again.files == fresh.files


def test_stale_tree_is_reported_with_a_diff(fresh: Generated, tmp_path: Path) -> None:
    files = dict(fresh.files)
    files["pt3sm.h"] = files["pt3sm.h"].replace(b"pt3sm_real y;", b"pt3sm_real yy;")
    assert files["pt3sm.h"] != fresh.files["pt3sm.h"]
    write_tree(files, tmp_path)
    diff = stale_diff(fresh, tmp_path)
    assert "--- generated/pt3sm.h (committed)" in diff and "+    pt3sm_real y;" in diff


def _body(data: bytes) -> bytes:
    return data.split(b"*/", 1)[1]  # without the banner, which names the parameter digest


def test_tunables_change_only_the_defaults(fresh: Generated) -> None:
    # K_ism is tunable (design.tunable): the kernels stay, the default struct changes.
    p = params.load()
    q = dataclasses.replace(p, controller=dataclasses.replace(p.controller, K_ism=1.25 * p.controller.K_ism))
    other = render(q)
    for t in TARGETS:
        assert _body(fresh.files[f"{t.prefix}_kernel.inc"]) == _body(other.files[f"{t.prefix}_kernel.inc"])
    assert _body(fresh.files["ism3.c"]) != _body(other.files["ism3.c"])
    assert f"{q.controller.K_ism!r}, /* K_ism */" in other.files["ism3.c"].decode()
    assert f"controller.K_ism = {q.controller.K_ism!r}" in " ".join(other.files["SUMMARY.txt"].decode().split())


def test_structural_parameters_are_baked_in(fresh: Generated) -> None:
    # The plant model is not tunable: the certificate holds for the model it was run on.
    p = params.load()
    q = dataclasses.replace(p, plant=dataclasses.replace(p.plant, M=1.25 * p.plant.M))
    other = render(q)
    for t in TARGETS:
        assert _body(fresh.files[f"{t.prefix}_kernel.inc"]) != _body(other.files[f"{t.prefix}_kernel.inc"])


def test_every_file_has_the_do_not_modify_banner(fresh: Generated) -> None:
    for name, data in fresh.files.items():
        head = data.decode().splitlines()[:6]
        text = "\n".join(head)
        assert "Do NOT modify by hand" in head[0] + head[1], name
        assert "design.control_law" in text and "CasADi 3.8.2" in text and "Ops:" in text, name


def test_api_layout_is_the_documented_one(fresh: Generated) -> None:
    # The stable C API of the issue: a change here breaks callers and needs a deliberate decision.
    assert control_law.MEAS_NAMES == ("p_N", "p_P", "v", "y", "a")
    assert control_law.REF_NAMES == ("y_ref", "dy_ref", "ddy_ref", "dddy_ref")
    assert control_law.DIAG_NAMES == ("sigma", "dsigma", "ddsigma", "e", "z", "u_n", "u_d", "Phi", "Psi",
                                      "u_tilde", "u_raw", "status")
    for t in TARGETS:
        h = fresh.files[f"{t.prefix}.h"].decode()
        P = t.prefix
        assert f"uint32_t {P}_init({P}_state *state, const {P}_params *par, {P}_real t_F, const {P}_meas *meas," in h
        assert f"uint32_t {P}_step({P}_state *state, const {P}_meas *meas, const {P}_ref *ref, {P}_output *out);" in h
        assert f"uint32_t {P}_set_params({P}_state *state, const {P}_params *par);" in h
        assert f"const {P}_identity *{P}_identify(void);" in h
        assert f"typedef double {P}_real;" in h
        for name in dir(control_law):
            if name.startswith("STATUS_"):
                assert f"#define {P.upper()}_{name} " in h
        for name in ("NULL_ARG", "PARAM_INVALID", "NOT_READY", "FAULT_MASK", "INFO_MASK"):
            assert f"#define {P.upper()}_STATUS_{name} " in h
        assert "Pa" in h and "m/s^2" in h and "m/s^3" in h


def test_strict_build_exports_only_the_api(lib: build.Library) -> None:
    want = build.expected_symbols()
    assert build.exported_symbols(lib.static) == want
    assert build.exported_symbols(lib.shared) - TOOLCHAIN_SYMBOLS == want


def test_no_writable_globals(lib: build.Library) -> None:
    # Re-entrancy: all state lives in the caller's struct, so the objects have no data/bss
    # symbols at all (local or global), only code and read-only constants.
    out = build.run(["nm", lib.static])
    kinds = {ln.split()[1] for ln in out.splitlines() if len(ln.split()) == 3}
    assert kinds <= {"T", "t", "r", "R", "U"}, kinds


def test_example_runs_and_matches_the_symbolic_controller(lib: build.Library, tmp_path: Path) -> None:
    exe = build.compile_program(lib.cc, EXAMPLE, tmp_path / "loop_1ms", lib)
    steps = 300
    out = subprocess.run([str(exe), str(steps), "1"], check=True, capture_output=True, text=True, timeout=30).stdout
    assert f"parameters {render(params.load()).params_digest}, 64-bit reals" in out.splitlines()[0]
    rows = np.array([[float(v) for v in ln.split()] for ln in out.splitlines() if not ln.startswith("#")])
    assert rows.shape == (steps, 15)  # k, t, meas[5], ref[4], then u and status of each controller
    u_max = params.load().domain.u_max
    assert np.all(np.isfinite(rows[:, [11, 13]])) and np.all(np.abs(rows[:, [11, 13]]) <= u_max)
    for kind, col in (("proposed", 11), ("ism", 13)):
        sym = SymbolicController(kind)
        us, status = [], []
        for k, row in enumerate(rows):
            meas, ref = row[2:7], row[7:11]  # printed with %.17g: the exact doubles the C used
            if k == 0:
                sym.init(params.load().controller.t_F, meas, ref)
            u, diag = sym.step(meas, ref)
            us.append(u)
            status.append(diag[-1])
        np.testing.assert_allclose(rows[:, col], us, rtol=RTOL, atol=0, err_msg=kind)
        np.testing.assert_array_equal(rows[:, col + 1], status, err_msg=kind)


def test_both_libraries_link_into_one_program(lib: build.Library, tmp_path: Path) -> None:
    # The example includes both headers and calls both APIs: any symbol clash fails this link.
    nm = subprocess.run(["nm", str(build.compile_program(lib.cc, EXAMPLE, tmp_path / "ex", lib))],
                        check=True, capture_output=True, text=True).stdout
    for t in TARGETS:
        assert f" T {t.prefix}_step" in nm


def test_cli_writes_the_tree(fresh: Generated, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--out", str(tmp_path / "gen")]) == 0
    assert {p.name: p.read_bytes() for p in (tmp_path / "gen").iterdir()} == fresh.files
    text = capsys.readouterr().out
    # pt3sm_x: 13 doubles, then k, N_F, mode as uint32_t and 4 B of padding to 8
    for what in ("ops", "normal path", f"pt3sm_x {13 * 8 + 3 * 4 + 4} B", "controller.k1", "parameters baked in"):
        assert what in text
