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

import argparse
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

CPPCHECK = "cppcheck"
CACHE = BUILD / "misra"
REPORT = ROOT / "docs" / "misra_report.md"
TEMPLATE = "{file}:{line}:{column}:{severity}:{id}:{message}"
# --max-configs=1: the kernel's #ifdef blocks are portability shims (Windows DLL export,
# pre-C99 fmin); only the configuration actually compiled (C99, GCC) matters.
BASE_ARGS = ("--addon=misra", "--std=c99", "--language=c", "--max-configs=1", f"--template={TEMPLATE}")

# (category, paraphrased headline) of the MISRA C:2012 rules likely to appear.
RULES: dict[str, tuple[str, str]] = {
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
    "12.1": ("advisory", "operator precedence should be explicit"),
    "12.3": ("advisory", "comma operator should not be used"),
    "13.4": ("advisory", "result of an assignment should not be used"),
    "14.4": ("required", "controlling expression is not essentially Boolean"),
    "15.5": ("advisory", "function should have a single point of exit at the end"),
    "15.6": ("required", "body of an iteration/selection statement shall be a compound statement"),
    "15.7": ("required", "if ... else if shall end with an else"),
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
            "addon reports as a comma. Diff A below declares one object per line.",
    "uninitvar": "Not MISRA (cppcheck core), false positive: `x_next` and `diag` are written by the kernel through "
                 "`res[1]`, `res[2]`; cppcheck does not follow the writes through the pointer array. Diff B "
                 "zero-initialises them (22 stores per step, `{0}` form) if a clean cppcheck run is wanted.",
}

WRAPPER_DIFFS = """\
Diff A (rule 12.3), codegen/templates/api.c.in:

```diff
@@ uint32_t ${P}_init(${P}_state *state, double t_F, const ${P}_meas *meas, const ${P}_ref *ref)
 {
-    double m[${PU}_NMEAS], r[${PU}_NREF], kernel_status = 0.0;
+    double m[${PU}_NMEAS];
+    double r[${PU}_NREF];
+    double kernel_status = 0.0;
     const double *arg[${INIT_SZ_ARG}];
@@ uint32_t ${P}_step(${P}_state *state, const ${P}_meas *meas, const ${P}_ref *ref, ${P}_output *out)
 {
-    double m[${PU}_NMEAS], r[${PU}_NREF], u = 0.0, x_next[${PU}_NX], diag[${PU}_NDIAG];
+    double m[${PU}_NMEAS];
+    double r[${PU}_NREF];
+    double u = 0.0;
+    double x_next[${PU}_NX];
+    double diag[${PU}_NDIAG];
     const double *arg[${STEP_SZ_ARG}];
```

Diff B (cppcheck uninitvar, optional), on top of diff A:

```diff
-    double x_next[${PU}_NX];
-    double diag[${PU}_NDIAG];
+    double x_next[${PU}_NX] = {0};
+    double diag[${PU}_NDIAG] = {0};
```

(`{0}`, not `{0.0}`: rule 9.3 forbids partial array initialisers except the `{0}` form.)
With A and B applied, the wrapper-only run leaves rule 2.5 only (checked by `tests/test_misra.py`).
"""

GENERATED_NOTES: dict[str, str] = {
    "2.5": "CasADi defines helper macros (`casadi_f0`, `casadi_s0`, ...) for every symbol it may use.",
    "2.7": "CasADi's fixed kernel signature: `iw` and `mem` are unused by an SX kernel.",
    "5.9": "The same static helper names are generated into each kernel.",
    "7.2": "Sparsity patterns and sizes are plain integer literals.",
    "8.4": "The `P_cs__casadi_version`-style query functions are defined without a prior declaration.",
    "8.7": "Kernel entry points are external in CasADi's model; here they are made static by the wrapper "
           "(`#define CASADI_SYMBOL_EXPORT static inline`), which the addon sees as the macro, not the linkage.",
    "8.9": "The sparsity arrays `casadi_s*` are file-scope constants used by one function.",
    "10.1": "Logic results (`&&`, `!`, comparisons) are stored in real-valued work variables and reused as reals.",
    "10.3": "Comparison and logic results (int) assigned to `casadi_real` work slots.",
    "10.4": "Mixed int/real operands where a logic result enters arithmetic (`if_else` lowered to `c ? a : 0`).",
    "10.5": "Casts between `casadi_real` and `int` in the size queries.",
    "10.8": "Cast of composite expressions in the query functions.",
    "12.1": "CasADi emits minimal parentheses (`w[1]*w[2]+w[3]`).",
    "13.4": "Chained assignments in generated copy loops.",
    "14.4": "Real values used as conditions (`w[3] ? a : b`, `if (res[0]!=0)` pointers, `arg[1] ? arg[1][0] : 0`).",
    "15.5": "Early `return` in helper functions (e.g. the work-size queries).",
    "15.6": "Single-statement `if` bodies without braces (`if (res[0]!=0) res[0][0]=w[1];`).",
    "17.7": "Return values of helpers ignored.",
    "17.8": "Helper functions modify their parameters.",
    "18.4": "Pointer arithmetic on the work array.",
    "20.1": "Not in the kernel itself: the wrapper includes the kernel after a `#pragma`.",
    "20.5": "`#undef` in the prefix machinery.",
    "20.7": "The `CASADI_PREFIX(ID)` concatenation macro.",
    "20.9": "`#if __STDC_VERSION__ < 199901L` pre-C99 shims test identifiers that may be undefined.",
    "20.10": "`##` in the `CASADI_PREFIX` symbol-prefix macro.",
    "21.1": "`_CASADI_NAMESPACE_CONCAT` starts with an underscore and a capital: a reserved identifier.",
    "21.2": "Reserved-identifier declarations in the generated prefix machinery.",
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
    """Diffs A and B of :data:`WRAPPER_DIFFS` applied to a rendered wrapper ``P.c`` (to verify they work)."""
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
    """Findings located in ``P_kernel.inc`` when the real translation unit is checked (slow, cached)."""
    found = run_cppcheck(src / f"{prefix}.c", src)
    return [f for f in found if f.file == f"{prefix}_kernel.inc"]


def counts(findings: Iterable[Finding]) -> Counter[str]:
    return Counter(f.rule for f in findings)


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split(".")) if re.fullmatch(r"\d+(\.\d+)*", rule) else (999,)


def _count_table(c: Counter[str], notes: dict[str, str]) -> list[str]:
    rows = ["| rule | category | headline | count | why it remains |", "|---|---|---|---:|---|"]
    for rule in sorted(c, key=lambda r: (_rule_key(r), r)):
        cat, head = RULES.get(rule, ("core" if not re.match(r"\d", rule) else "?", ""))
        if not re.match(r"\d", rule):
            cat, head = "cppcheck", "not a MISRA rule"
        note = notes.get(rule, "").replace("|", "\\|").replace("\n", " ")
        rows.append(f"| {rule} | {cat} | {head} | {c[rule]} | {note} |")
    rows.append(f"| **total** | | | {sum(c.values())} | |")
    return rows


def report(wrapper: dict[str, list[Finding]], generated: dict[str, list[Finding]] | None) -> str:
    """The docs/misra_report.md text."""
    lines = ["# MISRA C:2012 check (cppcheck MISRA addon)", "",
             "Generated by `python -m codegen.misra` (codegen/misra.py); do not edit by hand.", "",
             f"Tool: {cppcheck_version()}, `cppcheck {' '.join(BASE_ARGS)}`. No rule-text file: rule numbers "
             "only; the headlines are paraphrases.", "",
             "Scope: the addon checks what cppcheck can check statically (a subset of the guidelines; directives "
             "and undecidable rules need review). Counts are per controller prefix.", ""]
    lines += ["## Hand-written wrapper (`P.c`, `P.h` from codegen/templates/)", "",
              "Checked with the kernel replaced by its two prototypes, so only wrapper code is judged.", ""]
    for prefix, found in wrapper.items():
        lines += [f"### {prefix}", "", f"<!-- counts wrapper {prefix} -->", *_count_table(counts(found),
                                                                                      WRAPPER_NOTES), "",
                  "Each finding:", ""]
        for f in sorted(found, key=lambda f: (f.file, f.line, f.column)):
            lines.append(f"- `{f.file}:{f.line}:{f.column}` {f.id} ({f.severity})")
        lines.append("")
    lines += ["### Proposed fixes", "", WRAPPER_DIFFS]
    lines += ["## Generated kernel (`P_kernel.inc`, CasADi CodeGenerator)", ""]
    if generated is None:
        lines += ["Not run (`--wrapper-only`).", ""]
    else:
        lines += ["Findings located in the kernel when the real translation unit is checked. The kernel is "
                  "CasADi's output and is not edited by hand; what remains is CasADi's style, listed with the "
                  "reason. None of it is undefined behaviour: the kernel is straight-line arithmetic on a "
                  "caller-owned work array, no dynamic memory, no recursion, no library calls beyond <math.h>.", ""]
        for prefix, found in generated.items():
            lines += [f"### {prefix}", "", f"<!-- counts generated {prefix} -->",
                      *_count_table(counts(found), GENERATED_NOTES), ""]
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
    ap = argparse.ArgumentParser(prog="python -m codegen.misra", description=__doc__.splitlines()[0])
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
    a.out.write_text(report(wrapper, generated))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
