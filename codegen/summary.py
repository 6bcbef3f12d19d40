"""generated/SUMMARY.txt: files, op counts, sizes and the parameter values behind the generated code."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from design.params import Params

if TYPE_CHECKING:
    from codegen.generate import Generated


def baked_parameters(params: Params) -> tuple[tuple[str, str, str], ...]:
    """The parameter values the controllers depend on, as (name, repr, unit).

    Parameters
    ----------
    params : Params
        Loaded parameters: the plant, domain, valve and controller sections and the flow fits.

    Returns
    -------
    tuple of (str, str, str)
        ("section.field", the value's repr, its unit from the schema, e.g. "s" or "kg/s per bar^i").
    """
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


def summary_text(g: Generated) -> str:
    """The human summary: files, op counts, sizes, baked parameters.

    Parameters
    ----------
    g : Generated
        The rendered tree and its figures (:func:`codegen.generate.render`).

    Returns
    -------
    str
        The text of generated/SUMMARY.txt after its banner, newline-terminated.
    """
    out = [f"CasADi {g.casadi_version}; parameters {g.params_source} (digest {g.params_digest})", "", "files:"]
    for name, data in sorted(g.files.items()):
        if name != "SUMMARY.txt":
            n_lines = data.count(b"\n")
            out.append(f"  {name:<20} {len(data):>7} bytes {n_lines:>6} lines")
    for c in g.controllers:
        P = c.target.prefix
        out += ["", f"{P}: {c.target.title}",
                f"  kind {c.target.kind!r}; API {P}_init, {P}_set_params, {P}_step, {P}_params_check, {P}_identify"]
        for k in (c.init, c.verdict, c.plan, c.step):
            out.append(f"  {k.name:<16} ops {k.n_instructions:>5} instructions {k.n_nodes:>5} nodes; "
                       f"{k.sz_arg} arguments, {k.sz_res} results")
        out.append(f"  step: {c.ops_normal} ops on the normal path (verdict + plan), {c.ops_full} on a rare "
                   f"path (verdict + full)")
        out.append(f"  persistent: {P}_x {c.x_bytes} B (+ a parameter pointer and a ready word in "
                   f"{P}_state); scratch on the stack")
    out += ["", "parameters baked in:"]
    width = max(len(n) for n, _, _ in g.baked)
    out += [f"  {n:<{width}} = {v}  [{u}]" for n, v, u in g.baked]
    return "\n".join(out) + "\n"
