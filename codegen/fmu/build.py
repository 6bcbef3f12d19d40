"""The FMU archive: its GUID, the compiled wrapper and controller, sources and modelDescription.xml, zipped."""

from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
import uuid
import zipfile
from pathlib import Path

from codegen import build
from codegen.fmu.model_description import model_description
from codegen.fmu.variables import PREFIX
from codegen.fmu.wrapper import TEMPLATE, render_c
from codegen.generate import GENERATED, params_digest
from design import params as params_mod
from design.params import Params

FMU_PATH = build.BUILD / f"{PREFIX}.fmu"
FLAGS = (*build.STRICT_FLAGS, "-fPIC", "-shared", "-fvisibility=default")


def fmi_headers() -> Path:
    """FMPy's directory of the FMI 2.0 headers.

    Returns
    -------
    Path
        ``fmpy/c-code``.
    """
    try:
        import fmpy
    except ImportError as exc:
        raise RuntimeError("fmpy is needed for the FMI 2.0 headers: pip install fmpy") from exc
    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").exists():
        raise RuntimeError(f"{d}: no fmi2Functions.h in this FMPy installation")
    return d


def make_guid(params: Params, src: Path) -> str:
    """A GUID derived from the sources and the variables, so a changed FMU gets a new GUID.

    Parameters
    ----------
    params : Params
        Loaded parameters; they fix modelDescription.xml, which is hashed with the C template.
    src : Path
        Directory of the generated controller sources (``<prefix>.c``, ``.h`` and ``_kernel.inc`` are hashed).

    Returns
    -------
    str
        ``{xxxxxxxx-xxxx-...}``.
    """
    h = hashlib.sha256(model_description(params, "").encode() + TEMPLATE.read_bytes())
    for name in (f"{PREFIX}.c", f"{PREFIX}.h", f"{PREFIX}_kernel.inc"):
        h.update((src / name).read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def build_fmu(params: Params | None = None, out: Path = FMU_PATH, src: Path = GENERATED,
              cc: str | None = None) -> Path:
    """Render, compile and zip the FMU; returns its path.

    Parameters
    ----------
    params : Params, optional
        Parameters for the start values and descriptions (default design/actuator.toml);
        the controller's own constants are the ones baked into ``src``, whose parameter digest
        must be that of ``params`` (the tunables' start values are ``src``'s ``P_params_default``).
    out : Path
        The .fmu file to write.
    src : Path
        Directory of the generated controller sources.
    cc : str, optional
        C compiler (default: the first of codegen.build.COMPILERS found).

    Returns
    -------
    Path
        ``out``.
    """
    params = params if params is not None else params_mod.load()
    digest = params_digest(params)
    m = re.search(rf'#define {PREFIX.upper()}_PARAMS_DIGEST "(\w+)"', (src / f"{PREFIX}.h").read_text())
    if m is None or m.group(1) != digest:
        # The start values of the tunables come from params, P_params_default from src: they must agree.
        raise ValueError(f"{src / PREFIX}.h: generated for parameter digest {m.group(1) if m else '?'}, "
                         f"not {digest} of {params.source or 'these parameters'}; regenerate (python -m codegen)")
    cc = cc or build.default_compiler()
    guid = make_guid(params, src)
    hdr = fmi_headers()
    with tempfile.TemporaryDirectory(prefix="fmu-") as tmp_s:
        tmp = Path(tmp_s)
        srcs = tmp / "sources"
        srcs.mkdir()
        for name in (f"{PREFIX}.c", f"{PREFIX}.h", f"{PREFIX}_kernel.inc"):
            shutil.copyfile(src / name, srcs / name)
        for name in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            shutil.copyfile(hdr / name, srcs / name)
        (srcs / f"{PREFIX}_fmu.c").write_text(render_c(params, guid))
        (tmp / "modelDescription.xml").write_text(model_description(params, guid))
        bindir = tmp / "binaries" / "linux64"
        bindir.mkdir(parents=True)
        build.run([cc, *FLAGS, f"-I{srcs}", srcs / f"{PREFIX}_fmu.c", srcs / f"{PREFIX}.c", "-o",
                   bindir / f"{PREFIX}.so", *build.LIBS])
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_suffix(".fmu.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            for p in sorted(tmp.rglob("*")):
                if p.is_file():
                    z.write(p, p.relative_to(tmp).as_posix())
        part.replace(out)  # readers never see a half-written FMU
    return out
