"""MISRA C:2012 check with cppcheck's MISRA addon: ``python -m codegen.misra`` -> docs/misra_report.md.

Two analyses per controller prefix P, so the two parts are judged separately:

* wrapper: ``P.c`` + ``P.h`` (rendered from codegen/templates/) with the CasADi kernel
  replaced by a stub holding only the two kernel prototypes. Fast (~1 s).
* generated: the real translation unit ``generated/P.c`` (wrapper + ``P_kernel.inc``);
  findings located in ``P_kernel.inc`` are the generated part. Slow: cppcheck's value
  flow over the 4000-line kernel takes minutes, so results are cached in build/misra/
  by a digest of the sources and the command.

``--wrapper-only`` skips the slow part (the tests use it). Without a MISRA rule-text
file (licensed, not shipped) the addon reports only rule numbers; the short rule
headlines in :data:`RULES` are paraphrases.
"""

from __future__ import annotations

import difflib
import hashlib
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from codegen.build import BUILD
from codegen.generate import GENERATED, ROOT, TARGETS
from design.cli import Parser

CPPCHECK = "cppcheck"
CACHE = BUILD / "misra"
REPORT = ROOT / "docs" / "misra_report.md"
TEMPLATE = "{file}:{line}:{column}:{severity}:{id}:{message}"
# --max-configs=1: the kernel's #ifdef blocks are portability shims (Windows DLL export,
# pre-C99 fmin); only the configuration actually compiled (C99, GCC) matters.
BASE_ARGS = ("--addon=misra", "--std=c99", "--language=c", "--max-configs=1", f"--template={TEMPLATE}")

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
    "12.3": "Fix: several declarators in one declaration (`double m[..], r[..], kernel_status = 0.0;`), which the "
            "addon reports as a comma. Fix A of the patch below declares one object per line.",
    "uninitvar": "Not MISRA (cppcheck core), false positive: `x_next` and `diag` are written by the kernel through "
                 "`res[1]`, `res[2]`; cppcheck does not follow the writes through the pointer array. Fix B "
                 "zero-initialises them (22 stores per step, `{0}` form) if a clean cppcheck run is wanted.",
}

TEMPLATE_C = Path(__file__).with_name("templates") / "api.c.in"


def wrapper_diff(template: Path = TEMPLATE_C) -> str:
    """Diffs A and B as one unified diff of the wrapper template (``git apply``-able from the repository root).

    A (rule 12.3): one declarator per declaration. B (cppcheck uninitvar, optional):
    ``x_next`` and ``diag`` zero-initialised with ``{0}``, the form rule 9.3 exempts.
    """
    old = template.read_text()
    new = apply_wrapper_fixes(old)
    rel = template.resolve().relative_to(ROOT).as_posix()
    return "".join(difflib.unified_diff(old.splitlines(keepends=True), new.splitlines(keepends=True),
                                        f"a/{rel}", f"b/{rel}"))



GENERATED_NOTES: dict[str, str] = {
    "2.2": "Dead code: `*sz_iw = 0*sizeof(casadi_int)` in the `_work` query (a zero-sized integer work area).",
    "2.5": "`CASADI_NAMESPACE_CONCAT`, used only when `CASADI_CODEGEN_PREFIX` is defined.",
    "2.7": "CasADi's fixed kernel signature: `iw` and `mem` are unused by an SX kernel; `mem` of `_release`.",
    "8.9": "A file-scope sparsity array (`casadi_s4`) used by one sparsity query function.",
    "10.4": "`3*sizeof(const casadi_real*)` in the `_work` query (signed constant times size_t); in ism3 also "
            "`casadi_sign`: `x<0 ? -1 : x>0 ? 1 : x` mixes int constants with a real.",
    "11.9": "`0` as the null pointer constant where the kernel tests its argument/result pointers: "
            "`w[0]=arg[1]? arg[1][0] : 0;`, `if (res[0]!=0) res[0][0]=w[1];` (CasADi allows NULL to skip an "
            "input or output; the wrapper always passes all of them).",
    "14.4": "Pointers as conditions in the `_work` query: `if (sz_arg) *sz_arg = ...`.",
    "15.5": "`return` inside the `switch` cases of the name/sparsity/default query functions.",
    "16.6": "`switch (i) { default: return 0; }` in the `_default_in` queries (fewer than two clauses).",
    "20.10": "`##` in the `CASADI_PREFIX` symbol-prefix macro.",
}


@dataclass(frozen=True)
class Finding:
    """One cppcheck message."""

    file: str
    line: int
    column: int
    severity: str
    id: str
    message: str

    @property
    def rule(self) -> str:
        """``12.3`` for ``misra-c2012-12.3``; the cppcheck id otherwise."""
        return self.id.removeprefix("misra-c2012-")

    @property
    def is_misra(self) -> bool:
        return self.id.startswith("misra-c2012-")


def available() -> bool:
    """True when cppcheck and its MISRA addon are installed."""
    if not shutil.which(CPPCHECK):
        return False
    proc = subprocess.run([CPPCHECK, "--addon=misra", "--version"], capture_output=True, text=True)
    return proc.returncode == 0


def cppcheck_version() -> str:
    return subprocess.run([CPPCHECK, "--version"], capture_output=True, text=True, check=True).stdout.strip()


_LINE = re.compile(r"^(?P<file>[^:]+):(?P<line>\d+):(?P<col>\d+):(?P<sev>\w+):(?P<id>[\w.-]+):(?P<msg>.*)$")


def parse_output(text: str) -> list[Finding]:
    """Findings from cppcheck output in :data:`TEMPLATE` format (other lines ignored)."""
    out = []
    for line in text.splitlines():
        m = _LINE.match(line)
        if m and m.group("id") not in ("toomanyconfigs", "missingIncludeSystem", "checkersReport"):
            out.append(Finding(Path(m.group("file")).name, int(m.group("line")), int(m.group("col")),
                               m.group("sev"), m.group("id"), m.group("msg").strip()))
    return out


def run_cppcheck(unit: Path, include: Path, cache: Path | None = CACHE) -> list[Finding]:
    """cppcheck + MISRA addon on one translation unit; cached by sources and command."""
    cmd = [CPPCHECK, *BASE_ARGS, f"-I{include}", str(unit)]
    key = hashlib.sha256(cppcheck_version().encode() + " ".join(BASE_ARGS).encode())
    for p in sorted(include.iterdir()):
        if p.is_file() and p.suffix in (".c", ".h", ".inc"):
            key.update(p.name.encode() + p.read_bytes())
    key.update(unit.name.encode())
    cached = cache / f"{unit.stem}.{key.hexdigest()[:16]}.txt" if cache is not None else None
    if cached is not None and cached.exists():
        return parse_output(cached.read_text())
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"`{' '.join(cmd)}` failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        cached.write_text(proc.stderr)
    return parse_output(proc.stderr)


def kernel_stub(kernel: str, k: str) -> str:
    """The two kernel prototypes (and the type macros) of a CasADi kernel, without the body."""
    protos = re.findall(rf"^CASADI_SYMBOL_EXPORT int {k}_(?:init|step)\([^)]*\)", kernel, flags=re.M)
    if len(protos) != 2:
        raise RuntimeError(f"{k}: kernel entry points not found; has the CasADi output changed?")
    real = re.search(r"#define casadi_real (\w+)", kernel)
    integer = re.search(r"#define casadi_int ([\w ]+)", kernel)
    return ("/* Stub of the CasADi kernel for the wrapper-only MISRA check (codegen/misra.py). */\n"
            f"#define casadi_real {real.group(1) if real else 'double'}\n"
            f"#define casadi_int {integer.group(1).strip() if integer else 'long long int'}\n"
            + "".join(f"{p};\n" for p in protos))


def check_wrapper(prefix: str, src: Path = GENERATED) -> list[Finding]:
    """Findings in ``P.c``/``P.h`` with the kernel replaced by its prototypes."""
    with tempfile.TemporaryDirectory(prefix="misra-wrapper-") as tmp_s:
        tmp = Path(tmp_s)
        for name in (f"{prefix}.c", f"{prefix}.h"):
            shutil.copyfile(src / name, tmp / name)
        kernel = (src / f"{prefix}_kernel.inc").read_text()
        (tmp / f"{prefix}_kernel.inc").write_text(kernel_stub(kernel, f"{prefix}_cs"))
        found = run_cppcheck(tmp / f"{prefix}.c", tmp, cache=None)
    return [f for f in found if f.file in (f"{prefix}.c", f"{prefix}.h")]


def apply_wrapper_fixes(c_text: str) -> str:
    """Fixes A and B of :func:`wrapper_diff` applied to a rendered wrapper ``P.c`` (to verify they work)."""
    out = []
    for line in c_text.splitlines():
        m = re.fullmatch(r"(\s+)double (.+);", line)
        if m and "," in m.group(2) and "(" not in m.group(2):
            for decl in m.group(2).split(", "):
                if decl.startswith(("x_next[", "diag[")):
                    decl += " = {0}"  # MISRA 9.3 exempts the {0} form
                out.append(f"{m.group(1)}double {decl};")
        else:
            out.append(line)
    return "\n".join(out) + "\n"


def check_wrapper_fixed(prefix: str, src: Path = GENERATED) -> list[Finding]:
    """:func:`check_wrapper` on the wrapper with the proposed fixes applied."""
    with tempfile.TemporaryDirectory(prefix="misra-fixed-") as tmp_s:
        tmp = Path(tmp_s)
        for name in (f"{prefix}.h", f"{prefix}_kernel.inc"):
            shutil.copyfile(src / name, tmp / name)
        (tmp / f"{prefix}.c").write_text(apply_wrapper_fixes((src / f"{prefix}.c").read_text()))
        return check_wrapper(prefix, tmp)


def check_generated(prefix: str, src: Path = GENERATED) -> list[Finding]:
    """Findings located in ``P_kernel.inc`` when the real translation unit is checked (slow, cached).

    Run on a private copy: the addon writes dump files next to the sources, and two runs
    in one directory share them.
    """
    with tempfile.TemporaryDirectory(prefix="misra-generated-") as tmp_s:
        tmp = Path(tmp_s)
        for name in (f"{prefix}.c", f"{prefix}.h", f"{prefix}_kernel.inc"):
            shutil.copyfile(src / name, tmp / name)
        found = run_cppcheck(tmp / f"{prefix}.c", tmp)
    return [f for f in found if f.file == f"{prefix}_kernel.inc"]


def counts(findings: Iterable[Finding]) -> Counter[str]:
    return Counter(f.rule for f in findings)


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split(".")) if re.fullmatch(r"\d+(\.\d+)*", rule) else (999,)


_FUNC_DEF = re.compile(r"^(?:static |CASADI_SYMBOL_EXPORT )[^;=]*?\b(\w+)\s*\([^;]*\)\s*\{")


def enclosing(f: Finding, src: Path) -> str:
    """Name of the function a finding is in ("file scope" outside functions), by the last definition above it."""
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
    """The docs/misra_report.md text."""
    lines = ["# MISRA C:2012 check (cppcheck MISRA addon)", "",
             "Generated by `python -m codegen.misra` (codegen/misra.py); do not edit by hand.", "",
             f"Tool: {cppcheck_version()}, `cppcheck {' '.join(BASE_ARGS)}`. No rule-text file: rule numbers "
             "only; the headlines are paraphrases.", "",
             f"Sources: `{src.resolve().relative_to(ROOT).as_posix() if src.resolve().is_relative_to(ROOT) else src}`"
             f", sha256 of the .c, .h, _kernel.inc `{_digest(src)}`.", "",
             "Scope: the addon checks what cppcheck can check statically (a subset of the guidelines; directives "
             "and undecidable rules need review). Counts are per controller prefix.", ""]
    lines += ["## Hand-written wrapper (`P.c`, `P.h` from codegen/templates/)", "",
              "Checked with the kernel replaced by its two prototypes, so only wrapper code is judged.", ""]
    for prefix, found in wrapper.items():
        lines += [f"### {prefix}", "", f"<!-- counts wrapper {prefix} -->", *_count_table(counts(found),
                                                                                      WRAPPER_NOTES), "",
                  "Each finding:", ""]
        for f in sorted(found, key=lambda f: (f.file, f.line, f.column)):
            lines.append(f"- `{f.file}:{f.line}:{f.column}` {f.id} ({f.severity}): `{_source_line(f, src)}`")
        lines.append("")
    lines += ["### Proposed fixes", "",
              "One patch of codegen/templates/api.c.in (the wrapper `P.c` is rendered from it; `make codegen` "
              "regenerates). A (rule 12.3): one declarator per declaration. B (cppcheck uninitvar, optional): "
              "`x_next` and `diag` zero-initialised with `{0}` (rule 9.3 forbids partial initialisers except "
              "this form; `{0.0}` would raise 9.3). With the patch the wrapper-only run leaves rule 2.5 only "
              "(checked by tests/test_misra.py on the rendered wrapper).", "",
              "```diff", wrapper_diff().rstrip("\n"), "```", ""]
    lines += ["## Generated kernel (`P_kernel.inc`, CasADi CodeGenerator)", ""]
    if generated is None:
        lines += ["Not run (`--wrapper-only`).", ""]
    else:
        lines += ["Findings located in the kernel when the real translation unit is checked. The kernel is "
                  "CasADi's output and is not edited by hand; what remains is CasADi's style, listed with the "
                  "reason. None of it is undefined behaviour: the kernel is straight-line arithmetic on a "
                  "caller-owned work array, no dynamic memory, no recursion, no library calls beyond <math.h>.", ""]
        for prefix, found in generated.items():
            where: dict[str, set[str]] = {}
            for f in found:
                where.setdefault(f.rule, set()).add(enclosing(f, src))
            k = f"{prefix}_cs_"
            in_law = [f for f in found if enclosing(f, src) in ("casadi_f0", "casadi_f1")]
            lines += [f"### {prefix}", "",
                      f"{len(found)} findings; {len(in_law)} of them in the arithmetic of the control law "
                      "(`casadi_f0` = init, `casadi_f1` = step), the rest in helpers, the prefix macros and the "
                      f"metadata queries (`{k}*_name_in`, `{k}*_work`, `{k}*_sparsity_*`, ...) that the wrapper "
                      "never calls.", "",
                      f"<!-- counts generated {prefix} -->", *_count_table(counts(found), GENERATED_NOTES, where), ""]
    return "\n".join(lines)


def parse_report(text: str) -> dict[tuple[str, str], dict[str, int]]:
    """{(part, prefix): {rule: count}} from a report's count tables (the totals row excluded)."""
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


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m codegen.misra", description=__doc__.splitlines()[0])
    ap.add_argument("--wrapper-only", action="store_true", help="skip the slow check of the generated kernel")
    ap.add_argument("--src", type=Path, default=GENERATED, help="directory of the generated sources")
    ap.add_argument("--out", type=Path, default=REPORT, help="report path (default docs/misra_report.md)")
    a = ap.parse_args(argv)
    if not available():
        print("error: cppcheck with the MISRA addon not found (apt-get install cppcheck)", file=sys.stderr)
        return 1
    prefixes = [t.prefix for t in TARGETS]
    wrapper = {p: check_wrapper(p, a.src) for p in prefixes}
    generated = None if a.wrapper_only else {p: check_generated(p, a.src) for p in prefixes}
    for p in prefixes:
        print(f"{p} wrapper:   {dict(sorted(counts(wrapper[p]).items()))}")
        if generated is not None:
            print(f"{p} generated: {dict(sorted(counts(generated[p]).items()))}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(report(wrapper, generated, a.src))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
