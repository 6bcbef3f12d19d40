"""The report writer: docs/misra_report.md from the findings (counts per rule, each wrapper finding,
the proposed patch, the kernel's findings by function), and its reader (:func:`parse_report`)."""

from __future__ import annotations

import hashlib
import re
from collections import Counter
from pathlib import Path

from codegen.generate import GENERATED, ROOT, TARGETS
from codegen.misra.parse import Finding, counts
from codegen.misra.run import BASE_ARGS, cppcheck_version

REPORT = ROOT / "docs" / "misra_report.md"

# (category, paraphrased headline) of the MISRA C:2012 rules likely to appear.
RULES: dict[str, tuple[str, str]] = {
    "2.2": ("required", "no dead code"),
    "2.5": ("advisory", "unused macro definition"),
    "2.7": ("advisory", "unused function parameter"),
    "5.9": ("advisory", "identifier with internal linkage should be unique"),
    "7.2": ("required", "unsigned constant needs a 'u' suffix"),
    "8.2": ("required", "function types in prototype form with named parameters"),
    "8.4": ("required", "external definition without a visible compatible declaration"),
    "8.7": ("advisory", "external linkage for a symbol used in one translation unit only"),
    "8.9": ("advisory", "object used in one function only should be at block scope"),
    "8.13": ("advisory", "pointer should point to a const-qualified type when possible"),
    "9.2": ("required", "initializer of an aggregate shall be enclosed in braces"),
    "10.1": ("required", "operand of inappropriate essential type"),
    "10.3": ("required", "assignment to a narrower or different essential type category"),
    "10.4": ("required", "operands of different essential type categories"),
    "10.5": ("advisory", "cast to an inappropriate essential type"),
    "10.6": ("required", "composite expression assigned to a wider essential type"),
    "10.8": ("required", "composite expression cast to a different or wider essential type"),
    "11.5": ("advisory", "conversion from pointer to void into pointer to object"),
    "11.9": ("required", "NULL shall be the only null pointer constant"),
    "12.1": ("advisory", "operator precedence should be explicit"),
    "12.3": ("advisory", "comma operator should not be used"),
    "13.4": ("advisory", "result of an assignment should not be used"),
    "14.4": ("required", "controlling expression is not essentially Boolean"),
    "15.5": ("advisory", "function should have a single point of exit at the end"),
    "15.6": ("required", "body of an iteration/selection statement shall be a compound statement"),
    "15.7": ("required", "if ... else if shall end with an else"),
    "16.6": ("required", "every switch shall have at least two clauses"),
    "17.7": ("required", "value returned by a non-void function shall be used"),
    "17.8": ("advisory", "function parameter should not be modified"),
    "18.4": ("advisory", "pointer arithmetic with +, -, +=, -="),
    "20.1": ("advisory", "#include should be preceded only by preprocessor directives or comments"),
    "20.5": ("advisory", "#undef should not be used"),
    "20.7": ("required", "macro parameter expansion shall be parenthesised"),
    "20.9": ("required", "identifier in #if shall be #define'd"),
    "20.10": ("advisory", "# and ## operators should not be used"),
    "21.1": ("required", "#define of a reserved identifier"),
    "21.2": ("required", "declaration of a reserved identifier"),
}


# Why each rule remains in the wrapper, and the fix (a diff of codegen/templates/, which renders P.c/P.h).
WRAPPER_NOTES: dict[str, str] = {
    "2.5": "Deviation (advisory rule), no fix proposed: the macros are the public API of `P.h` (status bits, "
           "constants, state indices) and are used by the caller (e.g. examples/loop_1ms.c), not by the "
           "translation unit that is checked here. A project-wide run with the application shows them used.",
    "15.5": "Deviation (advisory rule): the argument checks return early (NULL pointers, a state init has not "
            "accepted, rejected parameters), each next to its check, so no path reaches the kernels with a bad "
            "argument; one exit would nest the whole step inside them.",
}


# Why a finding remains in the emitted kernel (codegen/emit.py), by rule. None does: the emitter writes to the
# rules (tests/test_emit.py checks a kernel of every op), and tests/test_misra.py fails on a required or
# mandatory finding in the published report of the full kernels.
GENERATED_NOTES: dict[str, str] = {}


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split(".")) if re.fullmatch(r"\d+(\.\d+)*", rule) else (999,)


_FUNC_DEF = re.compile(r"^(?:static |CASADI_SYMBOL_EXPORT )[^;=]*?\b(\w+)\s*\([^;]*\)\s*\{")


def enclosing(f: Finding, src: Path) -> str:
    """Name of the function a finding is in ("file scope" outside functions), by the last definition above it.

    Parameters
    ----------
    f : Finding
        The finding (its file and line are read).
    src : Path
        Directory of the sources it points into.

    Returns
    -------
    str
        The function's name, "file scope", or "?" if the file is not in ``src``.
    """
    p = src / f.file
    if not p.exists():
        return "?"
    name = "file scope"
    depth = 0
    for line in p.read_text().splitlines()[:f.line]:
        m = _FUNC_DEF.match(line)
        if m and depth == 0:
            name = m.group(1)
        depth += line.count("{") - line.count("}")
        if depth == 0 and not m:
            name = "file scope"
    return name


def _count_table(c: Counter[str], notes: dict[str, str], where: dict[str, set[str]] | None = None) -> list[str]:
    if where is not None:
        rows = ["| rule | category | headline | count | where | why it remains |", "|---|---|---|---:|---|---|"]
    else:
        rows = ["| rule | category | headline | count | why it remains |", "|---|---|---|---:|---|"]
    for rule in sorted(c, key=lambda r: (_rule_key(r), r)):
        cat, head = RULES.get(rule, ("core" if not re.match(r"\d", rule) else "?", ""))
        if not re.match(r"\d", rule):
            cat, head = "cppcheck", "not a MISRA rule"
        note = notes.get(rule, "").replace("|", "\\|").replace("\n", " ")
        loc = ""
        if where is not None:
            fns = sorted(where.get(rule, set()))
            loc = " " + (", ".join(f"`{x}`" for x in fns[:4]) + (f" +{len(fns) - 4}" if len(fns) > 4 else "")) + " |"
        rows.append(f"| {rule} | {cat} | {head} | {c[rule]} |{loc} {note} |")
    rows.append(f"| **total** | | | {sum(c.values())} |{' |' if where is not None else ''} |")
    return rows


def _digest(src: Path) -> str:
    h = hashlib.sha256()
    for t in TARGETS:
        for suffix in (".c", ".h", "_kernel.inc"):
            p = src / f"{t.prefix}{suffix}"
            h.update(p.read_bytes() if p.exists() else b"")
    return h.hexdigest()[:16]


def _source_line(f: Finding, src: Path) -> str:
    p = src / f.file
    if not p.exists():
        return ""
    text = p.read_text().splitlines()
    line = text[f.line - 1].strip() if 0 < f.line <= len(text) else ""
    return (line[:90] + " ...") if len(line) > 90 else line


def report(wrapper: dict[str, list[Finding]], generated: dict[str, list[Finding]] | None,
           src: Path = GENERATED) -> str:
    """The docs/misra_report.md text.

    Parameters
    ----------
    wrapper : dict of str to list of Finding
        Prefix -> findings of the wrapper check (:func:`codegen.misra.run.check_wrapper`).
    generated : dict of str to list of Finding or None
        Prefix -> findings in the kernel (:func:`codegen.misra.run.check_generated`); None when
        not run (``--wrapper-only``).
    src : Path, optional
        Directory of the checked sources (default generated/), for the digest and the quoted lines.

    Returns
    -------
    str
        The Markdown report, with a ``<!-- counts <part> <prefix> -->`` marker before each count table.

    References
    ----------
    .. [1] MISRA C:2012, *Guidelines for the use of the C language in critical systems*, MISRA, 2013.
    """
    lines = ["# MISRA C:2012 check (cppcheck MISRA addon)", "",
             "Generated by `python -m codegen.misra` (codegen/misra/); do not edit by hand.", "",
             f"Tool: {cppcheck_version()}, `cppcheck {' '.join(BASE_ARGS)}`. No rule-text file: rule numbers "
             "only; the headlines are paraphrases.", "",
             f"Sources: `{src.resolve().relative_to(ROOT).as_posix() if src.resolve().is_relative_to(ROOT) else src}`"
             f", sha256 of the .c, .h, _kernel.inc `{_digest(src)}`.", "",
             "Scope: the addon checks what cppcheck can check statically (a subset of the guidelines; directives "
             "and undecidable rules need review). Counts are per controller prefix.", ""]
    lines += ["## Hand-written wrapper (`P.c`, `P.h` from codegen/templates/)", "",
              "Checked with the kernel replaced by its entry points' prototypes, so only wrapper code is judged.", ""]
    for prefix, found in wrapper.items():
        lines += [f"### {prefix}", "", f"<!-- counts wrapper {prefix} -->", *_count_table(counts(found),
                                                                                      WRAPPER_NOTES), "",
                  "Each finding:", ""]
        for f in sorted(found, key=lambda f: (f.file, f.line, f.column)):
            lines.append(f"- `{f.file}:{f.line}:{f.column}` {f.id} ({f.severity}): `{_source_line(f, src)}`")
        lines.append("")
    lines += ["## Generated kernel (`P_kernel.inc`, codegen/emit.py)", ""]
    if generated is None:
        lines += ["Not run (`--wrapper-only`).", ""]
    else:
        lines += ["Findings located in the kernel when the real translation unit is checked. The kernel is the "
                  "project's own C, written by codegen/emit.py from the SX algorithm of each CasADi Function (one "
                  "statement per instruction): comparisons and logic in `bool` locals, reals tested with `!= 0.0`, "
                  "pointers against `NULL`, braces on every `if`, one declaration per local, one exit. CasADi's "
                  "CodeGenerator output of the same Functions is the tests' cross-check build (tests/test_emit.py: "
                  "the same results to the last bit).", ""]
        for prefix, found in generated.items():
            where: dict[str, set[str]] = {}
            for f in found:
                where.setdefault(f.rule, set()).add(enclosing(f, src))
            lines += [f"### {prefix}", "", f"{len(found)} findings in the kernels `{prefix}_cs_init`, `_verdict`, "
                      "`_plan` (the normal path's step) and `_full` (every path).", "",
                      f"<!-- counts generated {prefix} -->", *_count_table(counts(found), GENERATED_NOTES, where), ""]
    return "\n".join(lines)


def parse_report(text: str) -> dict[tuple[str, str], dict[str, int]]:
    """{(part, prefix): {rule: count}} from a report's count tables (the totals row excluded).

    Parameters
    ----------
    text : str
        A report as :func:`report` writes it.

    Returns
    -------
    dict of (str, str) to dict of str to int
        ("wrapper" or "generated", prefix) -> rule -> count.
    """
    out: dict[tuple[str, str], dict[str, int]] = {}
    blocks = re.split(r"<!-- counts (\w+) (\w+) -->", text)
    for i in range(1, len(blocks) - 1, 3):
        part, prefix, body = blocks[i], blocks[i + 1], blocks[i + 2]
        table: dict[str, int] = {}
        for row in body.strip().split("\n\n")[0].splitlines():  # the table: the lines up to the blank one
            cells = [c.strip() for c in row.strip().strip("|").split("|")]
            if len(cells) >= 4 and cells[3].isdigit() and not cells[0].startswith("**"):
                table[cells[0]] = int(cells[3])
        out[(part, prefix)] = table
    return out
