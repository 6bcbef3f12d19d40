"""Generate the C sources of both controllers into one self-contained directory.

Per controller prefix P the directory holds ``P_kernel.inc`` (codegen.emit's MISRA C
kernels of the init and step Functions of ``design.control_law``, codegen.kernels),
``P.h`` (the API) and ``P.c`` (the wrapper, which compiles the kernel in its own
translation unit so only the API of ``P.h`` is exported). ``SUMMARY.txt`` records op
counts, sizes and the baked-in parameters, so a review diff shows what changed.

Everything is rendered in memory and is a pure function of the parameters and
the pinned CasADi version; :func:`write_tree` replaces the target directory in
one rename.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import inspect
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from string import Template

import casadi as ca

from codegen import kernels
from codegen.c_text import (
    banner,
    c_double,
    c_field,
    par_checks,
    par_defaults,
    whole_checks,
    x_copy,
    zero_sum,
)
from codegen.kernels import CASADI_OPTIONS, KernelInfo  # noqa: F401  (re-exported)
from codegen.layout import Field, Layout, layout  # noqa: F401  (Layout re-exported)
from codegen.summary import baked_parameters, summary_text
from design import certificate, control_law, signals, tunable
from design.params import Params

ROOT = Path(__file__).resolve().parents[1]
# why: an installed wheel has the packages but not the repository's generated/ and build/; its outputs
# then go under the current directory, and generated/ is rendered there on demand (ensure_generated).
SOURCE_TREE = (ROOT / "pyproject.toml").is_file()
WORK = ROOT if SOURCE_TREE else Path.cwd()
GENERATED = ROOT / "generated" if SOURCE_TREE else WORK / "build" / "generated"
TEMPLATES = Path(__file__).with_name("templates")
SOURCE_MODULE = "design.control_law"

REALS = {"double": 8, "float": 4}  # the real types a build can have, and their bytes
GENERATOR_VERSION = importlib.metadata.version("pneumatic-3smc")
# Status bits of the wrapper, above the kernel's (name, meaning).
WRAPPER_BITS = (
    ("NULL_ARG", "a NULL argument: see the header's notes"),
    ("PARAM_INVALID", "a parameter is NaN, Inf or outside its range: rejected"),
    ("NOT_READY", "the state was not initialised by a successful init: 0 V"),
    ("NONFINITE", "the new state or an output would be NaN or Inf: state kept, 0 V"),
)
ID_LEN = 24  # chars of each identity string, NUL included
# The library's exported names per prefix P: P_<name> (double) or P_f32_<name> (float).
API_NAMES = ("params_default", "params_check", "init", "set_params", "step", "x_reals", "identify")
READY_WORD = 0x50543353  # P_state.ready after init ("PT3S"): a zeroed or stray state is not ready


@dataclass(frozen=True)
class Target:
    """One controller to generate: design kind, C prefix, one-line title."""

    kind: str
    prefix: str
    title: str


TARGETS: tuple[Target, ...] = (
    Target("proposed", "pt3sm", "Proposed third-order sliding-mode controller (paper eqs. (4), (14), (15))"),
    Target("ism", "ism3", "Reference integral sliding-mode controller [18] (Laghrouche, Plestan, Glumineau 2007)"),
)


def _char_list(text: str) -> str:
    """``text`` as a braced list of ID_LEN char constants, NUL-padded: every element initialised (MISRA 9.2, 9.3)."""
    return "{" + ", ".join([f"'{c}'" for c in text] + ["'\\0'"] * (ID_LEN - len(text))) + "}"


def _x_bytes(fields_: tuple[Field, ...], real_bytes: int) -> int:
    """sizeof(P_x): the reals, then the uint32_t integers, padded to the struct's alignment."""
    n = sum(fl.size * (4 if fl.integer else real_bytes) for fl in fields_)
    align = max(real_bytes, 4)
    return -(-n // align) * align


@dataclass(frozen=True)
class ControllerCode:
    """What was generated for one target: the kernels' figures and the state's size."""

    target: Target
    init: KernelInfo
    step: KernelInfo  # the full step (every path)
    verdict: KernelInfo
    plan: KernelInfo  # the normal path's step
    x_bytes: int  # bytes of P_x, the controller's state

    @property
    def ops_normal(self) -> int:
        """Kernel instructions of a sample on the normal path: verdict + plan."""
        return self.verdict.n_instructions + self.plan.n_instructions

    @property
    def ops_full(self) -> int:
        """Kernel instructions of a sample on a rare path: verdict + full."""
        return self.verdict.n_instructions + self.step.n_instructions


@dataclass(frozen=True)
class Generated:
    """The rendered tree (file name -> bytes) and its figures."""

    files: dict[str, bytes]
    controllers: tuple[ControllerCode, ...]
    params_digest: str
    params_source: str
    baked: tuple[tuple[str, str, str], ...]  # (name, value, unit)
    casadi_version: str


def params_digest(params: Params) -> str:
    """Digest of the parameter values (not of the file's comments or path).

    Parameters
    ----------
    params : Params
        Loaded parameters.

    Returns
    -------
    str
        The first 16 hex digits of the SHA-256 of their repr, ``source`` blanked.
    """
    return hashlib.sha256(repr(dataclasses.replace(params, source="")).encode()).hexdigest()[:16]


def source_name(params: Params) -> str:
    """The parameter file's name for the banners: relative to the repository when inside it.

    Parameters
    ----------
    params : Params
        Loaded parameters (``params.source`` is read).

    Returns
    -------
    str
        A POSIX path relative to the repository root, else the file's base name;
        "<in-memory parameters>" when there is no file.
    """
    if not params.source:
        return "<in-memory parameters>"
    p = Path(params.source).resolve()
    try:
        return p.relative_to(ROOT).as_posix()
    except ValueError:
        return p.name


def status_bits() -> list[tuple[str, int, str]]:
    """(name, value, comment) of every STATUS_* constant of design.signals, in bit order.

    Returns
    -------
    list of (str, int, str)
        Name, its bit value and the comment on its line in design/signals.py, by increasing value.

    Raises
    ------
    ValueError
        If a constant is not a single power of two.
    """
    src = inspect.getsource(signals)
    comments = dict(re.findall(r"^(STATUS_\w+)\s*=.*?#\s*(.*)$", src, flags=re.M))
    bits = [(n, int(getattr(signals, n)), comments.get(n, "")) for n in dir(signals) if n.startswith("STATUS_")]
    bits.sort(key=lambda b: b[1])
    for n, v, _ in bits:
        if v <= 0 or v & (v - 1):
            raise ValueError(f"control_law.{n} = {v!r}: a status bit must be a single power of two")
    return bits


def _banner_lines(target: Target, code: ControllerCode, digest: str, source: str) -> list[str]:
    return [
        "Do NOT modify by hand: generated by `python -m codegen` (codegen/generate.py).",
        f"Source: {SOURCE_MODULE}.build(params, {target.kind!r}), CasADi {ca.__version__}, "
        f"generator {GENERATOR_VERSION}.",
        f"Ops: step {code.ops_normal} instructions on the normal path (verdict {code.verdict.n_instructions} "
        f"+ plan {code.plan.n_instructions}), {code.ops_full} on a rare path (verdict + full "
        f"{code.step.n_instructions}); init {code.init.n_instructions}.",
        f"Parameters: {source}, digest {digest}.",
    ]


def render_controller(params: Params, target: Target, digest: str, source: str,
                      real: str = "double") -> tuple[ControllerCode, dict[str, str]]:
    """The C sources of one target: ``P.h``, ``P.c`` and ``P_kernel.inc``, as text.

    Parameters
    ----------
    params : Params
        Loaded parameters.
    target : Target
        Which controller and its C prefix.
    digest, source : str
        :func:`params_digest` and the parameter file's name, for the banners.
    real : str
        "double", or "float" for the single-precision build, whose entry points are named
        ``P_f32_*`` (the header maps the ``P_*`` names onto them) and whose text
        ``codegen.precision.to_float_source`` then rewrites.

    Returns
    -------
    tuple of ControllerCode and dict of str to str
        The figures and the three files.
    """
    if real not in REALS:
        raise ValueError(f"real = {real!r}: allowed values are {list(REALS)}")
    for what, text in (("generator version", GENERATOR_VERSION), ("CasADi version", ca.__version__),
                       ("parameter digest", digest)):
        if len(text) >= ID_LEN or not text.isascii() or "'" in text or "\\" in text:
            raise ValueError(f"{what} {text!r}: not {ID_LEN - 1} plain ASCII characters or fewer (the identity field)")
    cl = control_law
    ctrl = cl.build(params, target.kind)
    lay = layout(params, target.kind)
    k = f"{target.prefix}_cs"
    kernel, infos = kernels.generate(ctrl, lay, k, real, target.prefix)
    real_bytes = REALS[real]
    code = ControllerCode(target=target, init=infos["init"], step=infos["full"], verdict=infos["verdict"],
                          plan=infos["plan"], x_bytes=_x_bytes(lay.x, real_bytes))
    P, PU = target.prefix, target.prefix.upper()
    api = P if real == "double" else f"{P}_f32"
    c_banner = banner("/*", " * ", " */", _banner_lines(target, code, digest, source))

    bits = status_bits()
    kernel_mask = 0
    for _, v, _ in bits:
        kernel_mask |= v
    top = kernel_mask.bit_length()
    wrapper = [(n, 1 << (top + i), c) for i, (n, c) in enumerate(WRAPPER_BITS)]
    all_bits = bits + wrapper
    fault = cl.FAULT_MASK | sum(v for _, v, _ in wrapper)
    info_mask = cl.INFO_MASK
    if fault & info_mask or (fault | info_mask) != sum(v for _, v, _ in all_bits):
        raise ValueError(f"status masks: fault {fault:#x} and info {info_mask:#x} must split the bits "
                         f"{sum(v for _, v, _ in all_bits):#x} exactly")
    status_defines = "\n".join(f"#define {PU}_STATUS_{n[7:] if n.startswith('STATUS_') else n:<16} "
                               f"UINT32_C({v:#07x}) /* {c} */" for n, v, c in all_bits)
    cp, dom = params.controller, params.domain
    band = certificate.model_band(params)
    band_what = ("the domain" if params.certificate.model_band == "domain" else
                 f"the certified sub-domain of the domain [{dom.p_min:g}, {dom.p_max:g}] Pa")
    consts = [
        ("TS", cp.Ts, "s", "sample period"),
        ("T_F_NOMINAL", cp.t_F, "s", "predefined convergence time of the nominal design"),
        ("T_F_MIN", cp.t_F_min, "s", "smallest t_F init accepts"),
        ("T_F_MAX", cp.t_F_max, "s", "largest t_F init accepts"),
        ("U_MAX", dom.u_max, "V", "|u| <= U_MAX"),
        ("MODEL_P_MIN", band[0], "Pa", f"the model's pressures are clamped to [MODEL_P_MIN, MODEL_P_MAX]: {band_what}"),
        ("MODEL_P_MAX", band[1], "Pa", f"Phi >= {params.certificate.phi_min:g} (m/s^3)/V is proved on that band"),
        ("K_CLAMP", cl.K_CLAMP, "samples", "the sample counter x.k stops here (exact in float too)"),
    ]
    vw = max(len(c_double(v)) for _, v, _, _ in consts)
    const_defines = "\n".join(f"#define {PU}_{n:<12} {c_double(v):<{vw}} /* {u}: {c} */" for n, v, u, c in consts)
    state_bytes_text = f"{P}_x ({code.x_bytes} B), a parameter pointer and a ready word"
    aliases = ("" if real == "double" else
               "\n".join(f"#define {P}_{n} {api}_{n}" for n in API_NAMES) + "\n")
    tun = ctrl.tunables
    values = tunable.values(params, target.kind)

    out_fields = ("\n".join(c_field(fl, f"{P}_real") for fl in lay.out)
                  + f"\n    {'uint32_t status;':<26} /* {PU}_STATUS_* bits, as returned */")
    subs = {
        "BANNER": c_banner.rstrip("\n"),
        "TITLE": target.title,
        "P": P,
        "PU": PU,
        "K": k,
        "STATE_BYTES": state_bytes_text,
        "TS_TEXT": f"{cp.Ts:g} s",
        "GEN_VERSION": GENERATOR_VERSION,
        "CASADI_VERSION": ca.__version__,
        "DIGEST": digest,
        "REAL": real,
        "REAL_BITS": str(8 * real_bytes),
        "REAL_OTHER": "float" if real == "double" else "double",
        "REAL_MAX": "DBL_MAX" if real == "double" else "FLT_MAX",
        "LINK_NOTE": (f"The float build exports other names ({P}_f32_init, ...)" if real == "double"
                      else f"This float build exports {api}_init, ... (the macros below map {P}_init, ... onto "
                           f"them), the double build {P}_init, ..."),
        "ALIASES": aliases,
        "STATUS_DEFINES": status_defines,
        "KERNEL_MASK": f"UINT32_C({kernel_mask:#07x})",
        "FAULT_MASK": f"UINT32_C({fault:#07x})",
        "INFO_MASK": f"UINT32_C({info_mask:#07x})",
        "KERNEL_TOP_BIT": str(top - 1),
        "PARAMS_SOURCE": source,
        "CONST_DEFINES": const_defines,
        "MEAS_FIELDS": "\n".join(c_field(fl, f"{P}_real") for fl in lay.meas),
        "REF_FIELDS": "\n".join(c_field(fl, f"{P}_real") for fl in lay.ref),
        "X_FIELDS": "\n".join([c_field(fl, f"{P}_real") for fl in lay.x if not fl.integer]
                               + [c_field(fl, "uint32_t") for fl in lay.x if fl.integer]),
        "NX": str(len(cl.STATE_NAMES)),
        "X_TO_REALS": "\n".join("    " + ln for ln in x_copy(lay.x, P, to_reals=True).splitlines()),
        "X_FROM_REALS": x_copy(lay.x, P, to_reals=False),
        "X_WHOLE": whole_checks(lay.x, P),
        "ID_LEN": str(ID_LEN),
        "IDENTITY_STRINGS": ",\n        ".join(_char_list(t) for t in (GENERATOR_VERSION, ca.__version__, digest)),
        "NI": str(sum(fl.integer for fl in lay.x)),
        "XI_LOAD": "\n".join(f"    xi[{i}] = ({P}_real)state->x.{fl.name};"
                             for i, fl in enumerate(fl for fl in lay.x if fl.integer)),
        "PAR_FIELDS": "\n".join(c_field(fl, f"{P}_real") for fl in lay.par),
        "OUT_FIELDS": out_fields,
        "READY": f"{READY_WORD:#010x}",
        "PAR_DEFAULTS": par_defaults(tun, values),
        "OPS_NORMAL": str(code.ops_normal),
        "OPS_FULL": str(code.ops_full),
        "MEAS_NAN": ", ".join(["NAN"] * len(lay.meas)),
        "REF_NAN": ", ".join(["NAN"] * len(lay.ref)),
        "PAR_CHECKS": par_checks(tun, ctrl.orders, P),
        "X_ZERO_SUM": zero_sum([f"xr[{i}]" for i in range(len(cl.STATE_NAMES))]),
        "OUT_ZERO_SUM": zero_sum([f"out->{fl.name}" for fl in lay.out]),
        "OUT_ZERO": "\n".join(f"    out->{fl.name} = 0.0;" for fl in lay.out[1:]),
    }
    h = Template((TEMPLATES / "api.h.in").read_text()).substitute(subs)
    c = Template((TEMPLATES / "api.c.in").read_text()).substitute(subs)
    files = {
        f"{P}.h": h,
        f"{P}.c": c,
        f"{P}_kernel.inc": c_banner + "/* Included by " + f"{P}.c; not a translation unit of its own. */\n" + kernel,
    }
    return code, files


def render(params: Params) -> Generated:
    """Render the whole generated/ tree in memory.

    Parameters
    ----------
    params : Params
        The parameter set baked into every target (its digest and file name go into the banners).

    Returns
    -------
    Generated
        Every file (name -> bytes: both targets' ``P.h``, ``P.c``, ``P_kernel.inc`` and
        SUMMARY.txt) and the figures.

    Raises
    ------
    ValueError
        From :func:`render_controller` (an identity string too long, inconsistent status masks)
        or a value that cannot be baked into C.
    """
    digest, source = params_digest(params), source_name(params)
    files: dict[str, bytes] = {}
    codes = []
    for t in TARGETS:
        code, fs = render_controller(params, t, digest, source)
        codes.append(code)
        files.update({n: s.encode() for n, s in fs.items()})
    g = Generated(files=files, controllers=tuple(codes), params_digest=digest, params_source=source,
                  baked=baked_parameters(params), casadi_version=ca.__version__)
    lines = ["Do NOT modify by hand: generated by `python -m codegen` (codegen/generate.py).",
             f"Source: {SOURCE_MODULE}.build(params, kind) for kinds "
             + ", ".join(f"{c.target.kind!r} ({c.target.prefix})" for c in codes) + f", CasADi {ca.__version__}.",
             "Ops: " + "; ".join(f"{c.target.prefix} step {c.ops_normal} normal / {c.ops_full} rare, "
                                  f"init {c.init.n_instructions}" for c in codes) + " instructions.", ""]
    files["SUMMARY.txt"] = ("\n".join(lines) + "\n" + summary_text(g)).encode()
    return g


def write_tree(files: dict[str, bytes], target: Path) -> None:
    """Replace directory ``target`` by exactly ``files``: build a sibling, then swap by rename.

    Parameters
    ----------
    files : dict of str to bytes
        File name -> contents (written mode 0644, the directory 0755).
    target : Path
        The directory to replace (created with its parents if missing).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=target.parent))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
            os.chmod(tmp / name, 0o644)
        os.chmod(tmp, 0o755)
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.rmdir(old)
            os.replace(target, old)  # the window without `target` is two renames long
            os.replace(tmp, target)
            shutil.rmtree(old)
        else:
            os.replace(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def generate(params: Params, out_dir: Path = GENERATED) -> Generated:
    """Render and write the tree to ``out_dir``.

    Parameters
    ----------
    params : Params
        Loaded parameters.
    out_dir : Path, optional
        Directory to replace; default generated/.

    Returns
    -------
    Generated
        What was written (:func:`render`).
    """
    g = render(params)
    write_tree(g.files, out_dir)
    return g


def installed_sources_digest() -> str:
    """Digest of what a rendering depends on: the design and codegen sources, data files and versions.

    Returns
    -------
    str
        SHA-256 (hex) of the generator and CasADi versions and of every ``.py``, ``.toml`` and ``.in``
        file of the design and codegen packages (name and bytes).
    """
    h = hashlib.sha256(f"{GENERATOR_VERSION} {ca.__version__}".encode())
    for pkg in ("design", "codegen"):
        for p in sorted((ROOT / pkg).rglob("*")):
            if p.suffix in (".py", ".toml", ".in") and "__pycache__" not in p.parts:
                h.update(p.relative_to(ROOT).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def ensure_generated() -> Path:
    """The generated tree that builds compile (:data:`GENERATED`), rendered first in an installed copy.

    In the source tree this is the committed generated/, returned untouched (``make codegen``
    updates it). An installed copy (a wheel) has none: the tree is rendered from the installed
    design and its default parameter file into build/generated/ under the current directory, and
    again whenever :func:`installed_sources_digest` differs from the stamp written beside it.

    Returns
    -------
    Path
        :data:`GENERATED`.
    """
    if SOURCE_TREE:
        return GENERATED
    from design.params import DEFAULT_PATH, load

    stamp = GENERATED.with_name(GENERATED.name + ".stamp")
    key = installed_sources_digest()
    if not (GENERATED.is_dir() and stamp.is_file() and stamp.read_text() == key):
        generate(load(DEFAULT_PATH))
        stamp.write_text(key)
    return GENERATED
