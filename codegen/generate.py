"""Generate the C sources of both controllers into one self-contained directory.

Per controller prefix P the directory holds ``P_kernel.inc`` (CasADi's CodeGenerator
output for the init and step Functions of ``design.control_law``), ``P.h`` (the
API) and ``P.c`` (the wrapper, which compiles the kernel in its own translation
unit so only ``P_init`` and ``P_step`` are exported). ``SUMMARY.txt`` records op
counts, sizes and the baked-in parameters, so a review diff shows what changed.

Everything is rendered in memory and is a pure function of the parameters and
the pinned CasADi version; :func:`write_tree` replaces the target directory in
one rename.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from string import Template
from typing import Any

import casadi as ca

from design import control_law
from design.params import Params

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
TEMPLATES = Path(__file__).with_name("templates")
SOURCE_MODULE = "design.control_law"

# CasADi options. avoid_stack: the kernel's intermediates live in the caller-owned work
# area of P_state instead of ~200 locals on the stack (init has 3000+ ops); static_aux:
# CasADi's helpers (casadi_fmin, ...) get internal linkage.
CASADI_OPTIONS: dict[str, Any] = {
    "with_header": False,  # the kernel is private to the wrapper; P.h is the header
    "casadi_real": "double",
    "casadi_int": "long long int",
    "avoid_stack": True,
    "static_aux": True,
}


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


@dataclass(frozen=True)
class KernelInfo:
    """Size figures of one CasADi Function as generated."""

    name: str
    n_instructions: int
    n_nodes: int
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int


@dataclass(frozen=True)
class ControllerCode:
    """What was generated for one target."""

    target: Target
    init: KernelInfo
    step: KernelInfo
    sz_w: int  # doubles in P_state.w: the larger of init and step
    sz_iw: int  # entries of P_state.iw (at least 1: C99 has no empty arrays)

    @property
    def x_bytes(self) -> int:
        return 8 * len(control_law.STATE_NAMES)

    @property
    def state_bytes(self) -> int:
        return self.x_bytes + 8 * self.sz_w + 8 * self.sz_iw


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
    """Digest of the parameter values (not of the file's comments or path)."""
    return hashlib.sha256(repr(dataclasses.replace(params, source="")).encode()).hexdigest()[:16]


def _source_name(params: Params) -> str:
    if not params.source:
        return "<in-memory parameters>"
    p = Path(params.source).resolve()
    try:
        return p.relative_to(ROOT).as_posix()
    except ValueError:
        return p.name


def baked_parameters(params: Params) -> tuple[tuple[str, str, str], ...]:
    """The parameter values the controllers depend on, as (name, repr, unit)."""
    out: list[tuple[str, str, str]] = []
    for section in ("plant", "domain", "valve", "controller"):
        obj = getattr(params, section)
        for f in dataclasses.fields(obj):
            out.append((f"{section}.{f.name}", _fmt_value(getattr(obj, f.name)), f.metadata.get("unit", "")))
    if params.fit is not None:
        for name in ("phi", "psi_pos", "psi_neg"):
            unit = next(f for f in dataclasses.fields(params.fit) if f.name == name).metadata["unit"]
            out.append((f"fit.{name}", _fmt_value(getattr(params.fit, name)), unit))
    return tuple(out)


def _fmt_value(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    return repr(v)


def _c_double(v: float) -> str:
    """Shortest round-trip literal, which C parses to the same double."""
    s = repr(float(v))
    if not all(c in "0123456789.e+-" for c in s):
        raise ValueError(f"constant {v!r}: not a finite double, cannot be baked into C")
    return s


def status_bits() -> list[tuple[str, int, str]]:
    """(name, value, comment) of every STATUS_* constant of design.control_law, in bit order."""
    src = inspect.getsource(control_law)
    comments = dict(re.findall(r"^(STATUS_\w+)\s*=.*?#\s*(.*)$", src, flags=re.M))
    bits = [(n, int(getattr(control_law, n)), comments.get(n, "")) for n in dir(control_law) if n.startswith("STATUS_")]
    bits.sort(key=lambda b: b[1])
    for n, v, _ in bits:
        if v <= 0 or v & (v - 1):
            raise ValueError(f"control_law.{n} = {v!r}: a status bit must be a single power of two")
    return bits


def _prefixed(f: ca.Function, name: str) -> ca.Function:
    """The same SX Function under a new name (CasADi names the C entry point after it)."""
    if not f.is_a("SXFunction"):
        raise ValueError(f"{f.name()}: expected an SX Function, got {f.class_name()}")
    x = f.sx_in()
    return ca.Function(name, x, f.call(x), f.name_in(), f.name_out())


def _info(f: ca.Function) -> KernelInfo:
    return KernelInfo(f.name(), f.n_instructions(), f.n_nodes(), f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w())


def _kernel_work(code: str, name: str) -> tuple[int, int, int, int]:
    """The (sz_arg, sz_res, sz_iw, sz_w) the generated code itself reports."""
    m = re.search(
        rf"int {name}_work\(.*?\*sz_arg = (\d+);.*?\*sz_res = (\d+);.*?\*sz_iw = (\d+);.*?\*sz_w = (\d+);",
        code, flags=re.S)
    if m is None:
        raise RuntimeError(f"{name}_work: not found in the CasADi output; has the CasADi version changed?")
    a, r, iw, w = (int(g) for g in m.groups())
    return a, r, iw, w


def banner(comment_open: str, comment_line: str, comment_close: str, lines: list[str]) -> str:
    body = [comment_open, *(f"{comment_line}{ln}".rstrip() for ln in lines)]
    body += [comment_close] if comment_close else []
    return "\n".join(body) + "\n"


def _banner_lines(target: Target, init: KernelInfo, step: KernelInfo, digest: str, source: str) -> list[str]:
    return [
        "Do NOT modify by hand: generated by `python -m codegen` (codegen/generate.py).",
        f"Source: {SOURCE_MODULE}.build(params, {target.kind!r}), CasADi {ca.__version__}.",
        f"Ops: step {step.n_instructions} instructions ({step.n_nodes} nodes), "
        f"init {init.n_instructions} instructions ({init.n_nodes} nodes).",
        f"Parameters: {source}, digest {digest}.",
    ]


def _field_lines(names: tuple[str, ...], units: tuple[str, ...], width: int = 24) -> str:
    return "\n".join(f"    {('double ' + n + ';'):<{width}} /* {u} */" for n, u in zip(names, units, strict=True))


def _render_controller(params: Params, target: Target, digest: str,
                       source: str) -> tuple[ControllerCode, dict[str, str]]:
    cl = control_law
    ctrl = cl.build(params, target.kind)
    k = f"{target.prefix}_cs"
    step = _prefixed(ctrl.step, f"{k}_step")
    init = _prefixed(ctrl.init, f"{k}_init")
    gen = ca.CodeGenerator(f"{target.prefix}_kernel.inc", {**CASADI_OPTIONS, "prefix": f"{k}_"})
    gen.add(init)
    gen.add(step)
    kernel = gen.dump()
    i_info, s_info = _info(init), _info(step)
    for info in (i_info, s_info):
        got = _kernel_work(kernel, info.name)
        if got[0] > info.sz_arg or got[1] > info.sz_res or got[2] > info.sz_iw or got[3] > info.sz_w:
            raise RuntimeError(f"{info.name}: generated code needs {got}, more than the Function reports")
    code = ControllerCode(target=target, init=i_info, step=s_info, sz_w=max(i_info.sz_w, s_info.sz_w, 1),
                          sz_iw=max(i_info.sz_iw, s_info.sz_iw, 1))
    P, PU = target.prefix, target.prefix.upper()
    lines = _banner_lines(target, i_info, s_info, digest, source)
    c_banner = banner("/*", " * ", " */", lines)

    bits = status_bits()
    status_defines = "\n".join(f"#define {PU}_{n:<22} UINT32_C({v:#04x}) /* {c} */" for n, v, c in bits)
    kernel_mask = 0
    for _, v, _ in bits:
        kernel_mask |= v
    cp, dom = params.controller, params.domain
    consts = [
        ("TS", cp.Ts, "s", "sample period"),
        ("T_F_NOMINAL", cp.t_F, "s", "predefined convergence time of the nominal design"),
        ("T_F_MIN", cp.t_F_min, "s", "smallest t_F init accepts"),
        ("T_F_MAX", cp.t_F_max, "s", "largest t_F init accepts"),
        ("U_MAX", dom.u_max, "V", "|u| <= U_MAX"),
        ("K_CLAMP", cl.K_CLAMP, "samples", "the sample counter x[K] stops here (exact in float too)"),
    ]
    vw = max(len(_c_double(v)) for _, v, _, _ in consts)
    const_defines = "\n".join(f"#define {PU}_{n:<12} {_c_double(v):<{vw}} /* {u}: {c} */" for n, v, u, c in consts)
    xw = max(len(n) for n in cl.STATE_NAMES)
    x_defines = "\n".join(f"#define {PU}_X_{n.upper():<{xw}} {i}" for i, n in enumerate(cl.STATE_NAMES))
    x_doc = "\n".join(f"                                     [{i}] {n} [{u}]"
                      for i, (n, u) in enumerate(zip(cl.STATE_NAMES, cl.STATE_UNITS, strict=True)))
    diag_names = [n for n in cl.DIAG_NAMES if n != "status"]
    diag_units = [u for n, u in zip(cl.DIAG_NAMES, cl.DIAG_UNITS, strict=True) if n != "status"]
    out_fields = (_field_lines(("u",), ("V, saturated to [-U_MAX, U_MAX]",)) + "\n"
                  + _field_lines(tuple(diag_names), tuple(diag_units))
                  + f"\n    {'uint32_t status;':<24} /* {PU}_STATUS_* bits, as returned */")
    if cl.DIAG_NAMES[-1] != "status":
        raise ValueError(f"control_law.DIAG_NAMES = {cl.DIAG_NAMES!r}: expected 'status' last")
    subs = {
        "BANNER": c_banner.rstrip("\n"),
        "TITLE": target.title,
        "P": P,
        "PU": PU,
        "K": k,
        "STATE_BYTES": str(code.state_bytes),
        "TS_TEXT": f"{cp.Ts:g} s",
        "STATUS_DEFINES": status_defines,
        "KERNEL_MASK": f"UINT32_C({kernel_mask:#04x})",
        "KERNEL_TOP_BIT": str(kernel_mask.bit_length() - 1),
        "PARAMS_SOURCE": source,
        "CONST_DEFINES": const_defines,
        "NX": str(len(cl.STATE_NAMES)),
        "SZ_W": str(code.sz_w),
        "SZ_IW": str(code.sz_iw),
        "SZ_IW_NOTE": "unused, C99 has no empty arrays" if max(i_info.sz_iw, s_info.sz_iw) == 0 else "scratch",
        "X_DEFINES": x_defines,
        "X_DOC": x_doc,
        "MEAS_FIELDS": _field_lines(cl.MEAS_NAMES, tuple(
            u if i in cl.measured_fields(params) else f"{u}; not read: the {params.estimator.kind} estimator gives it"
            for i, u in enumerate(cl.MEAS_UNITS))),
        "REF_FIELDS": _field_lines(cl.REF_NAMES, cl.REF_UNITS),
        "OUT_FIELDS": out_fields,
        "NMEAS": str(len(cl.MEAS_NAMES)),
        "NREF": str(len(cl.REF_NAMES)),
        "NDIAG": str(len(cl.DIAG_NAMES)),
        "PACK": "\n".join([f"    meas[{i}] = m->{n};" for i, n in enumerate(cl.MEAS_NAMES)]
                          + [f"    ref[{i}] = r->{n};" for i, n in enumerate(cl.REF_NAMES)]),
        "UNPACK": "\n".join(f"    out->{n} = diag[{i}];" for i, n in enumerate(diag_names)),
        "STATUS_INDEX": str(len(cl.DIAG_NAMES) - 1),
        "INIT_SZ_ARG": str(i_info.sz_arg),
        "INIT_SZ_RES": str(i_info.sz_res),
        "STEP_SZ_ARG": str(s_info.sz_arg),
        "STEP_SZ_RES": str(s_info.sz_res),
    }
    files = {
        f"{P}.h": Template((TEMPLATES / "api.h.in").read_text()).substitute(subs),
        f"{P}.c": Template((TEMPLATES / "api.c.in").read_text()).substitute(subs),
        f"{P}_kernel.inc": c_banner + "/* Included by " + f"{P}.c; not a translation unit of its own. */\n" + kernel,
    }
    return code, files


def summary_text(g: Generated) -> str:
    """The human summary: files, op counts, sizes, baked parameters."""
    out = [f"CasADi {g.casadi_version}; parameters {g.params_source} (digest {g.params_digest})", "", "files:"]
    for name, data in sorted(g.files.items()):
        if name != "SUMMARY.txt":
            n_lines = data.count(b"\n")
            out.append(f"  {name:<20} {len(data):>7} bytes {n_lines:>6} lines")
    for c in g.controllers:
        out += ["", f"{c.target.prefix}: {c.target.title}",
                f"  kind {c.target.kind!r}; API {c.target.prefix}_init, {c.target.prefix}_step"]
        for k in (c.init, c.step):
            out.append(f"  {k.name:<14} ops {k.n_instructions:>5} instructions {k.n_nodes:>5} nodes; "
                       f"sz_arg {k.sz_arg} sz_res {k.sz_res} sz_iw {k.sz_iw} sz_w {k.sz_w}")
        out.append(f"  state: x {c.x_bytes} B + work w {8 * c.sz_w} B + iw {8 * c.sz_iw} B "
                   f"= sizeof({c.target.prefix}_state) {c.state_bytes} B")
    out += ["", "parameters baked in:"]
    width = max(len(n) for n, _, _ in g.baked)
    out += [f"  {n:<{width}} = {v}  [{u}]" for n, v, u in g.baked]
    return "\n".join(out) + "\n"


def render(params: Params) -> Generated:
    """Render the whole generated/ tree in memory."""
    digest, source = params_digest(params), _source_name(params)
    files: dict[str, bytes] = {}
    codes = []
    for t in TARGETS:
        code, fs = _render_controller(params, t, digest, source)
        codes.append(code)
        files.update({n: s.encode() for n, s in fs.items()})
    g = Generated(files=files, controllers=tuple(codes), params_digest=digest, params_source=source,
                  baked=baked_parameters(params), casadi_version=ca.__version__)
    lines = ["Do NOT modify by hand: generated by `python -m codegen` (codegen/generate.py).",
             f"Source: {SOURCE_MODULE}.build(params, kind) for kinds "
             + ", ".join(f"{c.target.kind!r} ({c.target.prefix})" for c in codes) + f", CasADi {ca.__version__}.",
             "Ops: " + "; ".join(f"{c.target.prefix} step {c.step.n_instructions}, init {c.init.n_instructions}"
                                  for c in codes) + " instructions.", ""]
    files["SUMMARY.txt"] = ("\n".join(lines) + "\n" + summary_text(g)).encode()
    return g


def write_tree(files: dict[str, bytes], target: Path) -> None:
    """Replace directory ``target`` by exactly ``files``: build a sibling, then swap by rename."""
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
    """Render and write the tree to ``out_dir``."""
    g = render(params)
    write_tree(g.files, out_dir)
    return g
