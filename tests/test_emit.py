"""codegen.emit: the project's own MISRA C kernels against CasADi's generated C of the same Functions.

- bit for bit: one C program per controller, real type and compiler runs CasADi's four kernels and the
  emitted ones on the same inputs (random and edge points, NULL arguments, chained trajectories including
  a closed-loop replay) and compares every output byte for byte, the sign of zero included; two NaNs
  count as equal whatever their payload (the compiler's choice, for CasADi's own C too);
- strict warnings: the emitted kernels with gcc and clang and ``-Wconversion -Wdouble-promotion
  -Wshadow``; the wrapper with the emitted kernel in place of CasADi's, with the library's flags;
- MISRA: cppcheck's addon on the wrapper's translation unit, once with each kernel (codegen.misra.run);
- ops: one statement per instruction, the same floating-point operations as CasADi's text;
- speed: both kernels and both wrapped steps in one program, interleaved, medians (:func:`bench`).

CasADi's CodeGenerator output of the same Functions is the cross-check build throughout.
"""

from __future__ import annotations

import functools
import json
import re
import shutil
import struct
import subprocess
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from string import Template

import casadi as ca
import numpy as np
import pytest

from codegen import build, emit, kernels
from codegen import generate as gen
from codegen.layout import Field, layout, per_field
from codegen.misra.parse import Finding
from design import control_law as cl
from design import params, tunable

P = params.load()
CP, DOM = P.controller, P.domain
PREFIXES = tuple(t.prefix for t in gen.TARGETS)
KIND = {t.prefix: t.kind for t in gen.TARGETS}
REALS = ("double", "float")
EXTRA_WARNINGS = ("-Wconversion", "-Wdouble-promotion", "-Wshadow")
KERNELS = ("init", "verdict", "plan", "full")
DBL_MAX = sys.float_info.max
# Edge values injected into random fields: NaN (with a payload too), infinities, zeros of both signs,
# the double and float extremes and subnormals, and the integers the counters meet.
EDGES = (np.nan, struct.unpack("<d", struct.pack("<Q", 0x7FF8000000000123))[0], -np.nan, np.inf, -np.inf, 0.0,
         -0.0, 1e300, -1e300, DBL_MAX, -DBL_MAX, 5e-324, -1e-310, 3.5e38, -3.5e38, 1e-40, 1e-45, 2.0**63, 8388608.0,
         0.5, -1.0)


# --- the Functions and both kernels' text ------------------------------------------------------------


@functools.cache
def functions(prefix: str) -> dict[str, ca.Function]:
    """The four per-field kernels of ``prefix``, built as codegen.kernels.generate builds them."""
    lay = layout(P, KIND[prefix])
    ctrl = cl.build(P, KIND[prefix])
    k = f"{prefix}_cs"
    state_in = [("x", lay.x), ("m", lay.meas), ("r", lay.ref), ("p", lay.par)]
    step_out = [("u", (Field("u", 1, "V"),)), ("xn", lay.x), ("d", (*lay.out[1:], Field("status", 1, "1")))]
    return {
        "init": per_field(ctrl.init_p, f"{k}_init", [("t", (Field("t_F", 1, "s"),)), ("m", lay.meas),
                                                     ("r", lay.ref), ("p", lay.par)],
                          [("x", lay.x), ("status", (Field("status", 1, "1"),))]),
        "verdict": per_field(ctrl.verdict_p, f"{k}_verdict", state_in, [("normal", (Field("normal", 1, "1"),))]),
        "plan": per_field(ctrl.plan_p, f"{k}_plan", state_in, step_out),
        "full": per_field(ctrl.step_p, f"{k}_full", state_in, step_out),
    }


@functools.cache
def casadi_kernel(prefix: str, real: str) -> str:
    """CasADi's own C of the same Functions: the cross-check build (float: rewritten as codegen.single does).

    CasADi's CodeGenerator with codegen.kernels' options, as the generator used it before its own emitter;
    called here directly, so the comparison does not depend on what codegen.kernels.generate emits.
    """
    from codegen import single  # why here: only the float variant needs it

    gen_ = ca.CodeGenerator(f"{prefix}_kernel.inc",
                            {**kernels.CASADI_OPTIONS, "casadi_real": real, "prefix": f"{prefix}_cs_"})
    for f in functions(prefix).values():
        gen_.add(f)
    text = gen_.dump()
    return single.to_float_source(text) if real == "float" else text


@functools.cache
def emitted(prefix: str, real: str, k: str | None = None) -> str:
    """The emitted kernels, entry points ``<k>_<name>`` (default ``<prefix>_em``)."""
    return emit.kernel_source(functions(prefix), k or f"{prefix}_em", real)


def kernel_body(text: str, symbol: str) -> str:
    """The body of the C function ``symbol`` (its text between the outer braces)."""
    head = rf"^(?:static |CASADI_SYMBOL_EXPORT )?int {symbol}\(const casadi_real\*\* arg[^)]*\)\s*"
    m = re.search(head + r"\{\n(.*?)^\}", text, flags=re.M | re.S)
    assert m is not None, f"{symbol}: not found"
    return m.group(1)


def casadi_body(text: str, symbol: str) -> str:
    """The body of CasADi's kernel ``symbol``: the ``casadi_fN`` its entry point calls."""
    m = re.search(rf"int {symbol}\(const casadi_real\*\* arg.*?\{{\s*return (casadi_f\d+)\(", text, flags=re.S)
    assert m is not None, f"{symbol}: entry point not found"
    return kernel_body(text, m.group(1))


def test_functions_are_the_generators() -> None:
    # the Functions emitted here are the ones codegen.kernels.generate compiles
    for p in PREFIXES:
        _, infos = kernels.generate(cl.build(P, KIND[p]), layout(P, KIND[p]), f"{p}_kernel.inc", f"{p}_cs", "double")
        assert {n: (i.name, i.n_instructions, i.n_nodes) for n, i in infos.items()} == {
            n: (f.name(), f.n_instructions(), f.n_nodes()) for n, f in functions(p).items()}


# --- the emitter's own contract --------------------------------------------------------------------


def test_literals_are_casadis_text() -> None:
    assert emit.literal(0.0) == "0.0" and emit.literal(-0.0) == "0.0"  # CasADi prints -0 as "0."
    assert emit.literal(2.0) == "2.0" and emit.literal(-100909.0) == "-100909.0"
    assert emit.literal(0.5) == "5.0000000000000000e-01" and emit.literal(0.05, "float") == "5.0000000000000003e-02f"
    assert emit.literal(DBL_MAX) == "1.7976931348623157e+308"
    assert emit.literal(DBL_MAX, "float") == "3.40282347e+38f" and emit.literal(-DBL_MAX, "float") == "-3.40282347e+38f"
    assert emit.literal(2.0**63) == "9.2233720368547758e+18" and emit.literal(-(2.0**63)) == "-9223372036854775808.0"
    for v in (0.1, 1 / 3, 5e-324, -1.2345678901234567e-300, 8388609.5):
        assert float(emit.literal(v)) == v  # round trip
    for bad, real in ((np.nan, "double"), (np.inf, "double"), (1e-40, "float")):
        with pytest.raises(ValueError):
            emit.literal(bad, real)


def test_unsupported_op_and_function_are_named() -> None:
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="OP_SIN"):
        emit.kernel_source({"k": ca.Function("k", [x], [ca.sin(x)])}, "t")
    mx = ca.MX.sym("x")
    with pytest.raises(ValueError, match="not an SX Function"):
        emit.kernel_source({"k": ca.Function("k", [mx], [2 * mx])}, "t")
    with pytest.raises(ValueError, match="real"):
        emit.kernel_source({"k": ca.Function("k", [x], [x])}, "t", "long double")


def test_supports_exactly_the_controllers_ops() -> None:
    used = {f.instruction_id(k) for p in PREFIXES for f in functions(p).values() for k in range(f.n_instructions())}
    assert used - {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT} == set(emit.supported_ops())


def test_float_text_is_final() -> None:
    from codegen import single

    for p in PREFIXES:
        text = emitted(p, "float", f"{p}_cs")
        assert single.to_float_source(text) == text  # the float build's rewrite has nothing left to do
        assert not re.search(r"\bdouble\b", text) and not re.search(r"\b(fabs|fmin|fmax|sqrt|floor)\(", text)


def test_same_signature_as_casadis_entry_points() -> None:
    for p in PREFIXES:
        cs, em = casadi_kernel(p, "double"), emitted(p, "double", f"{p}_cs")
        sig = r"^CASADI_SYMBOL_EXPORT int ({p}_cs_\w+)(\(const casadi_real\*\* arg, casadi_real\*\* res, [^)]*\))"
        want = {n: s for n, s in re.findall(sig.format(p=p), cs, flags=re.M) if n.rsplit("_", 1)[-1] in KERNELS}
        got = dict(re.findall(sig.format(p=p), em, flags=re.M))
        assert got == want and len(got) == 4


# --- ops: the same instruction list, no extra arithmetic --------------------------------------------

# One floating-point operation per token; CasADi's helpers and implicit truth tests spelled out:
# casadi_sq = 1 mul, casadi_sign = 2 comparisons, !x and c?x:0 = 1 test of a real, x&&y = 2.
_FP_TOKENS = {
    "add": r"(?<=\w) \+ |(?<=\w)\+(?=\w)", "sub": r"(?<=\w) - |(?<=\w)-(?=\w)", "mul": r" \* |(?<=[\w.])\*(?=\w)",
    "div": r" / |(?<=\w)/(?=\w)", "neg": r"^\s*-a\d|\(-a\d", "call": r"\b(?:fabsf?|sqrtf?|floorf?|fminf?|fmaxf?)\(",
    "lt": r"<(?!=)", "le": r"<=", "gt": r">(?!=)",
}
ARITHMETIC = ("add", "sub", "mul", "div", "neg", "call", "lt", "le", "gt")


def fp_ops(body: str, casadi: bool) -> Counter[str]:
    """Floating-point operations of a kernel body, by kind (pointer tests and indices left out).

    Besides the arithmetic and the comparisons: ``test``, a real tested against 0 (CasADi's ``!x``,
    ``x&&y``, ``c?x:0`` on its real locals; the emitted ``!= 0.0``), and ``conv``, a 0/1 result stored
    as a real (every comparison and logic result in CasADi's code, the few the emitted code reads as a
    real).
    """
    c: Counter[str] = Counter()
    for line in body.splitlines():
        line = re.sub(r"arg\[\d+\]\s*(?:!= NULL)?\s*\?\s*arg\[\d+\]\[\d+\]\s*:\s*0(?:\.0f?)?", "IN", line)
        line = re.sub(r"if \(res\[\d+\] ?!= ?(?:0|NULL)\)", "", line)
        if not re.search(r"\b[ab]\d+ ?=", line):
            continue
        rhs = line.split("=", 1)[1]
        if casadi:
            # codegen.single's float rewrite spells the truth tests out: back to CasADi's own forms
            rhs = re.sub(r"\(\((a\d+)!=0\.0f\)\?", r"(\1?", rhs)
            rhs = re.sub(r"\((a\d+)==0\.0f\)", r"(!\1)", rhs)
            rhs = re.sub(r"\(\((a\d+)!=0\.0f\)(&&|\|\|)\((a\d+)!=0\.0f\)\)", r"(\1\2\3)", rhs)
            c["conv"] += bool(re.match(r"\((?:!a\d+|a\d+(?:<=|<|&&|\|\|)a\d+)\);", rhs))
            rhs = re.sub(r"casadi_sq\((a\d+)\)", r"\1 * \1", rhs)
            rhs = re.sub(r"casadi_sign\((a\d+)\)", r"(\1<z?o:\1>z?o:\1)", rhs)
            rhs = re.sub(r"casadi_(fabs|fmin|fmax)\(", r"\1(", rhs)
            c["test"] += len(re.findall(r"\(!a\d+\)", rhs)) + len(re.findall(r"\(a\d+\?", rhs))
            c["test"] += 2 * len(re.findall(r"&&|\|\|", rhs))
        else:
            c["conv"] += bool(re.match(r" b\d+ \? 1\.0f? : 0\.0f?;", rhs))
            c["test"] += len(re.findall(r"!= 0\.0f?", rhs))
            rhs = rhs.replace("!=", "")
        rhs = re.sub(r"(?<![\w.])\d+\.\d*(?:[eE][+-]?\d+)?f?", "L", rhs)  # a literal's sign or exponent: no op
        for kind, pat in _FP_TOKENS.items():
            c[kind] += len(re.findall(pat, rhs))
    return +c


def statements(body: str) -> int:
    """Statements of a kernel body that perform an instruction or store a 0/1 as a real (not casts to void)."""
    pattern = re.compile(r"(casadi_real |bool )?[ab]\d+ ?=|if \(res\[")
    return sum(bool(pattern.match(line.strip())) for line in body.splitlines())


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("prefix", PREFIXES)
def test_no_more_ops_than_casadi(prefix: str, real: str) -> None:
    cs, em = casadi_kernel(prefix, real), emitted(prefix, real, f"{prefix}_cs")
    rows = []
    for name, f in functions(prefix).items():
        sym = f"{prefix}_cs_{name}"
        b_cs, b_em = casadi_body(cs, sym), kernel_body(em, sym)
        ops_cs, ops_em = fp_ops(b_cs, casadi=True), fp_ops(b_em, casadi=False)
        # one statement per instruction, plus a store of a 0/1 as a real where one is read so
        assert statements(b_cs) == f.n_instructions() == statements(b_em) - ops_em["conv"], name
        assert {k: ops_em[k] for k in ARITHMETIC} == {k: ops_cs[k] for k in ARITHMETIC}, (name, ops_em, ops_cs)
        assert ops_em["test"] <= ops_cs["test"] and ops_em["conv"] <= ops_cs["conv"], (name, ops_em, ops_cs)
        by_op = Counter(emit.op_name(f.instruction_id(k)) for k in range(f.n_instructions()))
        arith = by_op["OP_ADD"] + by_op["OP_SUB"] + by_op["OP_MUL"] + by_op["OP_DIV"] + by_op["OP_NEG"]
        assert (ops_em["add"] + ops_em["sub"] + ops_em["mul"] + ops_em["div"] + ops_em["neg"]
                == arith + by_op["OP_SQ"] + by_op["OP_TWICE"]), name
        rows.append(f"{name}: {f.n_instructions()} instructions; arithmetic+calls+comparisons "
                    f"{sum(ops_em[k] for k in ARITHMETIC)} both; tests of a real {ops_cs['test']} -> {ops_em['test']}; "
                    f"0/1 stored as a real {ops_cs['conv']} -> {ops_em['conv']}")
    print(f"{prefix} {real}:\n  " + "\n  ".join(rows))


# --- bit for bit -------------------------------------------------------------------------------------

DRIVER = Template(r"""/* Lockstep: CasADi's kernels ${P}_cs_*, the emitted ones ${P}_em_*, every output compared. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CASADI_SYMBOL_EXPORT static inline
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#include "cs_kernel.inc"
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif
#include "em_kernel.inc"

typedef int (*kernel_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
struct kernel {
    const char *name;
    kernel_fn cs, em;
    int n_arg, n_res;
    const int *arg_nnz, *res_nnz;
    long calls, mismatches, first, nan_payload;
};

#define N_X $N_X
#define N_MR $N_MR
#define N_P $N_P
#define N_INIT_IN $N_INIT_IN
#define N_STEP_IN $N_STEP_IN
#define MAX_OUT 4096
static const int init_arg[] = {$INIT_ARG};
static const int init_res[] = {$INIT_RES};
static const int step_arg[] = {$STEP_ARG};
static const int verdict_res[] = {$VERDICT_RES};
static const int plan_res[] = {$PLAN_RES};
static struct kernel K[4] = {
    {"init", ${P}_cs_init, ${P}_em_init, $N_INIT_ARG, $N_INIT_RES, init_arg, init_res, 0, 0, -1, 0},
    {"verdict", ${P}_cs_verdict, ${P}_em_verdict, $N_STEP_ARG, 1, step_arg, verdict_res, 0, 0, -1, 0},
    {"plan", ${P}_cs_plan, ${P}_em_plan, $N_STEP_ARG, $N_PLAN_RES, step_arg, plan_res, 0, 0, -1, 0},
    {"full", ${P}_cs_full, ${P}_em_full, $N_STEP_ARG, $N_PLAN_RES, step_arg, plan_res, 0, 0, -1, 0},
};
static casadi_real out_cs[MAX_OUT], out_em[MAX_OUT];
static long normal_count, rare_count;

/* Both kernels on `in`, arguments/results whose bit is set in the masks passed as NULL; CasADi's outputs
 * copied to `keep`. */
static void run(struct kernel *k, const casadi_real *in, uint64_t arg_null, uint64_t res_null, long id,
                casadi_real *keep)
{
    const casadi_real *arg[64];
    casadi_real *res_cs[64], *res_em[64];
    int i, off = 0;
    for (i = 0; i < k->n_arg; i++) {
        arg[i] = ((arg_null >> i) & 1u) ? NULL : in + off;
        off += k->arg_nnz[i];
    }
    off = 0;
    for (i = 0; i < k->n_res; i++) {
        int null = (int)((res_null >> i) & 1u);
        res_cs[i] = null ? NULL : out_cs + off;
        res_em[i] = null ? NULL : out_em + off;
        off += k->res_nnz[i];
    }
    memset(out_cs, 0xA5, sizeof out_cs); /* the same filler in both: a result not written is compared too */
    memset(out_em, 0xA5, sizeof out_em);
    (void)k->cs(arg, res_cs, NULL, NULL, 0);
    (void)k->em(arg, res_em, NULL, NULL, 0);
    k->calls++;
    if (memcmp(out_cs, out_em, (size_t)off * sizeof(casadi_real)) != 0) {
        int differ = 0;
        for (i = 0; i < off; i++) {
            if (memcmp(&out_cs[i], &out_em[i], sizeof(casadi_real)) != 0) {
                if (isnan(out_cs[i]) && isnan(out_em[i])) {
                    k->nan_payload++; /* both NaN: which operand's NaN an op returns is the compiler's choice */
                } else {
                    differ = 1;
                    if (k->first < 0) {
                        printf("mismatch %s case %ld entry %d: casadi %a emitted %a\n", k->name, id, i,
                               (double)out_cs[i], (double)out_em[i]);
                    }
                }
            }
        }
        if (differ) {
            k->mismatches++;
            if (k->first < 0) {
                k->first = id;
            }
        }
    }
    if (keep != NULL) {
        memcpy(keep, out_cs, (size_t)off * sizeof(casadi_real));
    }
}

static void read_exact(void *p, size_t size, size_t n, FILE *f)
{
    if (fread(p, size, n, f) != n) {
        fprintf(stderr, "short input file\n");
        exit(2);
    }
}

static void to_real(casadi_real *dst, const double *src, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        dst[i] = (casadi_real)src[i];
    }
}

int main(int argc, char **argv)
{
    static double buf[1 << 16];
    static casadi_real in[1 << 16], x[N_X + 1], ver[MAX_OUT], plan[MAX_OUT], full[MAX_OUT];
    int64_t head[3], n_steps;
    uint64_t masks[2];
    long c, s, id = 0;
    int i;
    FILE *f;
    if (argc != 2 || (f = fopen(argv[1], "rb")) == NULL) {
        return 2;
    }
    read_exact(head, sizeof(int64_t), 3, f);
    for (c = 0; c < head[0]; c++, id++) { /* init cases */
        read_exact(masks, sizeof(uint64_t), 2, f);
        read_exact(buf, sizeof(double), N_INIT_IN, f);
        to_real(in, buf, N_INIT_IN);
        run(&K[0], in, masks[0], masks[1], id, NULL);
    }
    for (c = 0; c < head[1]; c++, id++) { /* step cases: the three step kernels on the same inputs */
        read_exact(masks, sizeof(uint64_t), 2, f);
        read_exact(buf, sizeof(double), N_STEP_IN, f);
        to_real(in, buf, N_STEP_IN);
        for (i = 1; i < 4; i++) {
            run(&K[i], in, masks[0], masks[1], id, NULL);
        }
    }
    for (c = 0; c < head[2]; c++) { /* trajectories: init, then steps on CasADi's state, as the wrapper chains them */
        double tf_p[1 + N_P];
        read_exact(tf_p, sizeof(double), 1 + N_P, f);
        read_exact(&n_steps, sizeof(int64_t), 1, f);
        for (s = 0; s <= n_steps; s++, id++) {
            read_exact(buf, sizeof(double), N_MR, f);
            if (s == 0) {
                in[0] = (casadi_real)tf_p[0];
                to_real(in + 1, buf, N_MR);
                to_real(in + 1 + N_MR, tf_p + 1, N_P);
                run(&K[0], in, 0u, 0u, id, ver);
                memcpy(x, ver, sizeof(casadi_real) * N_X);
                continue;
            }
            memcpy(in, x, sizeof(casadi_real) * N_X);
            to_real(in + N_X, buf, N_MR);
            to_real(in + N_X + N_MR, tf_p + 1, N_P);
            run(&K[1], in, 0u, 0u, id, ver);
            run(&K[2], in, 0u, 0u, id, plan);
            run(&K[3], in, 0u, 0u, id, full);
            if (ver[0] != (casadi_real)0) {
                normal_count++;
            } else {
                rare_count++;
            }
            memcpy(x, (ver[0] != (casadi_real)0) ? plan + 1 : full + 1, sizeof(casadi_real) * N_X);
        }
    }
    fclose(f);
    for (i = 0; i < 4; i++) {
        printf("kernel %s calls %ld mismatches %ld first %ld nan_payload %ld\n", K[i].name, K[i].calls, K[i].mismatches,
               K[i].first, K[i].nan_payload);
    }
    printf("trajectory normal %ld rare %ld\n", normal_count, rare_count);
    return 0;
}
""")


def _nnz_in(f: ca.Function) -> list[int]:
    return [f.nnz_in(i) for i in range(f.n_in())]


def _nnz_out(f: ca.Function) -> list[int]:
    return [f.nnz_out(i) for i in range(f.n_out())]


@functools.cache
def sizes(prefix: str) -> dict[str, int]:
    """The flat sizes the driver uses: state, meas + ref, parameters; and checks the argument orders."""
    fns, lay = functions(prefix), layout(P, KIND[prefix])
    n_x, n_m, n_r, n_p = (sum(fl.size for fl in fs) for fs in (lay.x, lay.meas, lay.ref, lay.par))
    assert n_x == len(cl.STATE_NAMES)
    init, plan = fns["init"], fns["plan"]
    assert sum(_nnz_in(init)) == 1 + n_m + n_r + n_p and sum(_nnz_out(init)[:-1]) == n_x
    for name in ("verdict", "plan", "full"):
        assert _nnz_in(fns[name]) == _nnz_in(fns["verdict"]) and sum(_nnz_in(fns[name])) == n_x + n_m + n_r + n_p
    assert _nnz_out(plan) == _nnz_out(fns["full"]) and sum(_nnz_out(plan)[1:1 + len(lay.x)]) == n_x
    return {"x": n_x, "m": n_m, "r": n_r, "p": n_p}


def par_vector(prefix: str) -> np.ndarray:
    """The default run-time parameters, flat in the kernels' order."""
    lay, values = layout(P, KIND[prefix]), tunable.values(P, KIND[prefix])
    parts = [np.atleast_1d(np.asarray(values[fl.name], dtype=float)) for fl in lay.par]
    assert [len(v) for v in parts] == [fl.size for fl in lay.par]
    return np.concatenate(parts)


def random_meas(rng: np.random.Generator) -> np.ndarray:
    """A point of the operating domain (p_N, p_P, v, y, a); v and a NaN at times (the estimator's bench)."""
    m = np.array([rng.uniform(DOM.p_min, DOM.p_max), rng.uniform(DOM.p_min, DOM.p_max),
                  rng.uniform(-DOM.v_max, DOM.v_max), rng.uniform(-DOM.y_max, DOM.y_max), rng.uniform(-50, 50)])
    if rng.random() < 0.3:
        m[2] = m[4] = np.nan
    return m


def random_ref(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.5, 0.5), rng.uniform(-5, 5), rng.uniform(-50, 50)])


def random_state(rng: np.random.Generator) -> np.ndarray:
    spans = {"k": 3000.0, "delta_1": 2.0, "delta_2": 2.0, "delta_3": 2.0, "s_mem": 50.0, "v1": 2000.0,
             "u_prev": DOM.u_max, "z_prev": 2000.0, "y_ref_prev": 0.06, "y_hat": DOM.y_max, "v_hat": DOM.v_max,
             "a_hat": 50.0}
    x = np.array([rng.uniform(-spans.get(n, 1.0), spans.get(n, 1.0)) for n in cl.STATE_NAMES])
    idx = {n: i for i, n in enumerate(cl.STATE_NAMES)}
    x[idx["k"]] = float(rng.integers(0, 3000)) if rng.random() < 0.9 else cl.K_CLAMP - float(rng.integers(0, 3))
    x[idx["N_F"]] = float(rng.integers(round(CP.t_F_min / CP.Ts), round(CP.t_F_max / CP.Ts)))
    x[idx["mode"]] = float(rng.integers(0, 3))
    return x


def perturbed(rng: np.random.Generator, v: np.ndarray, p_edge: float = 0.5) -> np.ndarray:
    """``v`` with, at times, 1-4 entries replaced by edge values."""
    v = v.copy()
    if rng.random() < p_edge:
        for i in rng.integers(0, len(v), int(rng.integers(1, 5))):
            v[i] = EDGES[int(rng.integers(len(EDGES)))]
    return v


def masks(rng: np.random.Generator, n_arg: int, n_res: int) -> tuple[int, int]:
    """NULL masks for the arguments and results: none mostly, a random few in 3 % of the cases."""
    if rng.random() >= 0.03:
        return 0, 0
    return (int(sum(1 << int(i) for i in rng.choice(n_arg, int(rng.integers(1, 4)), replace=False))),
            int(sum(1 << int(i) for i in rng.choice(n_res, int(rng.integers(1, 4)), replace=False))))


def synthetic_trajectory(rng: np.random.Generator, n: int) -> Iterator[np.ndarray]:
    """meas + ref per sample: a chamber swing and a far start (saturation, both signs), with faults at times."""
    w_p, w_y, amp = rng.uniform(10, 40), rng.uniform(5, 25), rng.uniform(0.01, 0.07)
    for k in range(n):
        t = k * CP.Ts
        y = amp * np.cos(w_y * t)
        m = np.array([4e5 + 2.5e5 * np.sin(w_p * t), 4e5 - 2.5e5 * np.sin(w_p * t), -amp * w_y * np.sin(w_y * t), y,
                      -amp * w_y**2 * np.cos(w_y * t)])
        r = 0.04 * np.array([np.sin(t), np.cos(t), -np.sin(t), -np.cos(t)])
        if rng.random() < 0.02:  # a fault sample: NaN, Inf, out of range, a reference jump
            mr = perturbed(rng, np.concatenate([m, r]), 1.0)
            m, r = mr[:5], mr[5:]
        yield np.concatenate([m, r])


@functools.cache
def closed_loop_replay(kind: str) -> np.ndarray:
    """meas + ref of a closed loop of the symbolic controller on the bench sensors (0.6 s), to replay."""
    from harness import simulate as sim
    from harness.symbolic import SymbolicController

    run = sim.simulate(P, SymbolicController(kind, params=P), t_F=1.0, duration=0.6, force=sim.PAPER_FORCE,
                       sensors=sim.Sensors.bench(P, seed=1))
    return np.concatenate([run.meas, run.ref], axis=1)


def lockstep_inputs(prefix: str, n_init: int, n_step: int, n_traj: int, n_samples: int, seed: int = 0,
                    replay: bool = True) -> bytes:
    """The driver's input file: init cases, step cases, trajectories (see DRIVER)."""
    rng = np.random.default_rng(seed)
    n, fns, par = sizes(prefix), functions(prefix), par_vector(prefix)
    chunks = [np.array([n_init, n_step, n_traj + replay], dtype="<i8").tobytes()]

    def params_sample() -> np.ndarray:
        return par * rng.uniform(0.5, 1.5, len(par)) if rng.random() < 0.3 else par

    for _ in range(n_init):
        t_f = rng.uniform(0.5 * CP.t_F_min, 1.5 * CP.t_F_max) if rng.random() < 0.9 else EDGES[rng.integers(len(EDGES))]
        v = perturbed(rng, np.concatenate([[t_f], random_meas(rng), random_ref(rng), params_sample()]))
        chunks += [np.array(masks(rng, fns["init"].n_in(), fns["init"].n_out()), dtype="<u8").tobytes(),
                   v.astype("<f8").tobytes()]
    for _ in range(n_step):
        v = perturbed(rng, np.concatenate([random_state(rng), random_meas(rng), random_ref(rng), params_sample()]))
        chunks += [np.array(masks(rng, fns["plan"].n_in(), fns["plan"].n_out()), dtype="<u8").tobytes(),
                   v.astype("<f8").tobytes()]
    trajs = [np.array(list(synthetic_trajectory(rng, n_samples + 1))) for _ in range(n_traj)]
    if replay:
        trajs.append(closed_loop_replay(KIND[prefix]))
    for i, mr in enumerate(trajs):
        assert mr.shape[1] == n["m"] + n["r"]
        t_f = 1.0 if replay and i == len(trajs) - 1 else rng.uniform(CP.t_F_min, CP.t_F_max)
        chunks += [np.concatenate([[t_f], par]).astype("<f8").tobytes(), np.array([len(mr) - 1], "<i8").tobytes(),
                   mr.astype("<f8").tobytes()]
    return b"".join(chunks)


def driver_source(prefix: str) -> str:
    fns, n = functions(prefix), sizes(prefix)

    def lst(v: list[int]) -> str:
        return ", ".join(map(str, v))

    assert fns["plan"].n_in() <= 64 and fns["init"].n_in() <= 64 and fns["plan"].n_out() <= 64
    return DRIVER.substitute(
        P=prefix, N_X=n["x"], N_MR=n["m"] + n["r"], N_P=n["p"], N_INIT_IN=sum(_nnz_in(fns["init"])),
        N_STEP_IN=sum(_nnz_in(fns["plan"])), INIT_ARG=lst(_nnz_in(fns["init"])), INIT_RES=lst(_nnz_out(fns["init"])),
        STEP_ARG=lst(_nnz_in(fns["plan"])), VERDICT_RES=lst(_nnz_out(fns["verdict"])),
        PLAN_RES=lst(_nnz_out(fns["plan"])), N_INIT_ARG=fns["init"].n_in(), N_INIT_RES=fns["init"].n_out(),
        N_STEP_ARG=fns["plan"].n_in(), N_PLAN_RES=fns["plan"].n_out())


def compile_driver(prefix: str, real: str, cc: str, d: Path, source: str) -> Path:
    """Both kernels of ``prefix`` in ``real`` beside ``source`` in ``d``, compiled with the library's flags."""
    from codegen import single

    d.mkdir(parents=True, exist_ok=True)
    (d / "cs_kernel.inc").write_text(casadi_kernel(prefix, real))
    (d / "em_kernel.inc").write_text(emitted(prefix, real))
    (d / "main.c").write_text(source)
    flags = build.STRICT_FLAGS if real == "double" else single.FLOAT_FLAGS
    exe = d / "main"
    build.run([cc, *flags, f"-I{d}", d / "main.c", "-o", exe, *build.LIBS])
    return exe


def parse_driver(out: str) -> dict[str, tuple[int, int]]:
    res = {m[0]: (int(m[1]), int(m[2])) for m in re.findall(r"^kernel (\w+) calls (\d+) mismatches (\d+) ", out, re.M)}
    t = re.search(r"^trajectory normal (\d+) rare (\d+)", out, re.M)
    assert t is not None and set(res) == set(KERNELS), out
    res["normal"], res["rare"] = (int(t[1]), 0), (int(t[2]), 0)
    return res


@pytest.mark.slow
@pytest.mark.parametrize("cc", build.COMPILERS)
@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("prefix", PREFIXES)
def test_bit_for_bit_against_casadis_c(prefix: str, real: str, cc: str, tmp_path: Path) -> None:
    # memcmp, not a tolerance: same instructions, same order, same C operations, so the same bits, the sign
    # of zero included (no -ffast-math, no contraction under -std=c99). Two NaNs count as equal whatever
    # their sign and payload: which operand's NaN an x86 op returns follows the operand order the compiler
    # picks for a commutative op, so CasADi's own kernel built with -O1 and -O2, or gcc and clang, differs
    # there too. Where one side is NaN the other must be.
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    exe = compile_driver(prefix, real, cc, tmp_path, driver_source(prefix))
    data = tmp_path / "in.bin"
    data.write_bytes(lockstep_inputs(prefix, n_init=2000, n_step=4000, n_traj=10, n_samples=300, seed=7))
    out = subprocess.run([str(exe), str(data)], check=True, capture_output=True, text=True).stdout
    print(f"{prefix} {real} {cc}: {out}")
    r = parse_driver(out)
    assert all(r[k][1] == 0 for k in KERNELS), out
    assert r["init"][0] == 2000 + 10 + 1 and all(r[k][0] > 4000 + 10 * 300 + 500 for k in ("verdict", "plan", "full"))
    assert r["normal"][0] > 0 and r["rare"][0] > 0, out  # both step paths taken on the trajectories


@pytest.mark.slow
def test_wrapped_step_with_the_emitted_kernel_is_the_casadi_vm(tmp_path: Path) -> None:
    # The library as codegen.build would compile it, with the emitted kernels: the SIL lockstep against
    # CasADi's SX virtual machine (harness.symbolic), exactly (NaN in the same places).
    import ctypes

    from codegen import capi
    from harness.symbolic import SymbolicController

    cc = build.default_compiler()
    objs = []
    for p in PREFIXES:
        for name, text in with_emitted_kernel(wrapper_sources(p, "double"), p, "double").items():
            (tmp_path / name).write_text(text)
        objs.append(tmp_path / f"{p}.o")
        build.run([cc, *build.STRICT_FLAGS, "-fPIC", f"-I{tmp_path}", "-c", tmp_path / f"{p}.c", "-o", objs[-1]])
    lib = tmp_path / "libemitted.so"
    build.run([cc, "-shared", "-o", lib, *objs, *build.LIBS])
    rng = np.random.default_rng(11)
    for p in PREFIXES:
        c, s = capi.CController(ctypes.CDLL(str(lib)), KIND[p], params=P), SymbolicController(KIND[p], params=P)
        for seq in (np.array(list(synthetic_trajectory(rng, 400))), closed_loop_replay(KIND[p])):
            t_f = float(rng.uniform(CP.t_F_min, CP.t_F_max))
            assert c.init(t_f, seq[0, :5], seq[0, 5:]) == s.init(t_f, seq[0, :5], seq[0, 5:])
            for k, mr in enumerate(seq):
                (uc, dc), (us, ds) = c.step(mr[:5], mr[5:]), s.step(mr[:5], mr[5:])
                assert np.array_equal([uc, *dc, *c.x], [us, *ds, *s.x], equal_nan=True), (p, k)


# --- strict warnings -------------------------------------------------------------------------------


@pytest.mark.parametrize("cc", build.COMPILERS)
@pytest.mark.parametrize("real", REALS)
def test_emitted_source_compiles_with_strict_warnings(cc: str, real: str, tmp_path: Path) -> None:
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    for p in PREFIXES:
        (tmp_path / f"{p}_kernel.inc").write_text(emitted(p, real, f"{p}_cs"))
        names = ", ".join(f"{p}_cs_{k}" for k in KERNELS)
        for export in ("", "#define CASADI_SYMBOL_EXPORT static inline\n"):  # the kernel's default, the wrapper's
            unit = tmp_path / f"{p}_unit.c"
            unit.write_text(f'{export}#include "{p}_kernel.inc"\n'
                            "typedef int (*kernel_fn)(const casadi_real **, casadi_real **, casadi_int *,\n"
                            "                         casadi_real *, int);\n"
                            f"const kernel_fn {p}_kernels[4] = {{{names}}};\n")
            # why -fsyntax-only: these are front-end warnings; the -O2 build is the wrapper's test below
            build.run([cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", *EXTRA_WARNINGS,
                       "-Wfloat-conversion", f"-I{tmp_path}", "-fsyntax-only", unit])


def wrapper_sources(prefix: str, real: str) -> dict[str, str]:
    """``P.h``, ``P.c`` and ``P_kernel.inc`` as codegen.generate renders them now (float: as codegen.single)."""
    from codegen import single

    target = next(t for t in gen.TARGETS if t.prefix == prefix)
    _, files = gen.render_controller(P, target, gen.params_digest(P), gen.source_name(P), real=real)
    return {n: single.to_float_source(t) for n, t in files.items()} if real == "float" else files


def with_kernel(files: dict[str, str], prefix: str, kernel: str) -> dict[str, str]:
    """The rendered tree with ``kernel`` in ``P_kernel.inc``, after the banner the generator gives it."""
    old = files[f"{prefix}_kernel.inc"]
    end = old.find("*/\n", old.find("Included by"))
    return {**files, f"{prefix}_kernel.inc": (old[:end + 3] if end >= 0 else "") + kernel}


def with_emitted_kernel(files: dict[str, str], prefix: str, real: str) -> dict[str, str]:
    """The rendered tree with the emitted kernel (entry points ``P_cs_*``, as the wrapper calls them)."""
    return with_kernel(files, prefix, emitted(prefix, real, f"{prefix}_cs"))


def with_casadi_kernel(files: dict[str, str], prefix: str, real: str) -> dict[str, str]:
    """The rendered tree with CasADi's kernel."""
    return with_kernel(files, prefix, casadi_kernel(prefix, real))


@pytest.mark.slow
@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("prefix", PREFIXES)
def test_wrapper_compiles_with_the_emitted_kernel(prefix: str, real: str, tmp_path: Path) -> None:
    from codegen import single

    files = with_emitted_kernel(wrapper_sources(prefix, real), prefix, real)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    flags = build.STRICT_FLAGS if real == "double" else single.FLOAT_FLAGS
    for cc in build.available_compilers():
        build.run([cc, *flags, f"-I{tmp_path}", "-c", tmp_path / f"{prefix}.c", "-o", tmp_path / f"{prefix}.o"])
        syms = build.run(["nm", "-g", "--defined-only", tmp_path / f"{prefix}.o"])
        assert f"{prefix}_cs_" not in syms  # the kernels stay private to the wrapper


# --- MISRA -------------------------------------------------------------------------------------------

def misra_kernel_findings(prefix: str, kernel: str) -> list[Finding]:
    """cppcheck + MISRA addon on the rendered wrapper's unit with ``kernel`` as ``P_kernel.inc``: its findings."""
    import tempfile

    from codegen.misra import run

    files = {**wrapper_sources(prefix, "double"), f"{prefix}_kernel.inc": kernel}
    with tempfile.TemporaryDirectory(prefix="misra-emit-") as tmp_s:  # why: the addon writes dumps beside the sources
        tmp = Path(tmp_s)
        for name, text in files.items():
            (tmp / name).write_text(text)
        found = run.run_cppcheck(tmp / f"{prefix}.c", tmp)
    return [f for f in found if f.file == f"{prefix}_kernel.inc"]


@pytest.mark.slow
@pytest.mark.parametrize("prefix", PREFIXES)
def test_misra_no_required_findings_in_the_emitted_kernel(prefix: str) -> None:
    # The same cppcheck run on the same wrapper, once with CasADi's kernel and once with the emitted one
    # (cached in build/misra/ by the sources' digest: a first run takes minutes per unit, init is large).
    from codegen import misra
    from codegen.misra.report import RULES

    if not misra.available():
        pytest.skip("cppcheck with the MISRA addon not installed (apt-get install cppcheck)")
    files = wrapper_sources(prefix, "double")
    cs_kernel = with_casadi_kernel(files, prefix, "double")[f"{prefix}_kernel.inc"]
    before = Counter(f.rule for f in misra_kernel_findings(prefix, cs_kernel))
    found = misra_kernel_findings(prefix, with_emitted_kernel(files, prefix, "double")[f"{prefix}_kernel.inc"])
    after = Counter(f.rule for f in found)
    lines = [f"{r:>6} {RULES.get(r, ('?', ''))[0]:<9} CasADi {before[r]:>5}  emitted {after[r]:>3}"
             for r in sorted(set(before) | set(after), key=lambda r: [int(x) for x in r.split(".") if x.isdigit()])]
    print(f"{prefix}: kernel findings by rule\n" + "\n".join(lines))
    for f in found:
        print(f"  {f.file}:{f.line}:{f.column} {f.id}: {f.message}")
    not_advisory = {r: n for r, n in after.items() if RULES.get(r, ("?",))[0] != "advisory"}
    assert not not_advisory, f"required, mandatory or unknown findings in the emitted kernel: {not_advisory}"
    assert sum(before.values()) > 0  # the same check does find CasADi's


# --- speed -------------------------------------------------------------------------------------------

BENCH = Template(r"""/* Both kernels (${P}_cs_*: CasADi, ${P}_em_*: emitted) and both wrapped steps, interleaved. */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "${P}.h"

#define CASADI_SYMBOL_EXPORT static inline
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#include "cs_kernel.inc"
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif
#include "em_kernel.inc"

extern const ${P}_params cs_${P}_params_default, em_${P}_params_default;
uint32_t cs_${P}_init(${P}_state *state, const ${P}_params *par, ${P}_real t_F, const ${P}_meas *meas,
                      const ${P}_ref *ref);
uint32_t em_${P}_init(${P}_state *state, const ${P}_params *par, ${P}_real t_F, const ${P}_meas *meas,
                      const ${P}_ref *ref);
uint32_t cs_${P}_step(${P}_state *state, const ${P}_meas *meas, const ${P}_ref *ref, ${P}_output *out);
uint32_t em_${P}_step(${P}_state *state, const ${P}_meas *meas, const ${P}_ref *ref, ${P}_output *out);

#define N_STEP_IN $N_STEP_IN
#define N_ARG $N_STEP_ARG
#define N_RES $N_PLAN_RES
#define N_OUT $N_OUT
#define N_S $N_SAMPLES
#define REPS $REPS
static const int step_arg[] = {$STEP_ARG};
static const int plan_res[] = {$PLAN_RES};
static casadi_real in[N_S][N_STEP_IN];
static ${P}_meas meas[N_S];
static ${P}_ref ref[N_S];
volatile casadi_real sink;

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* ns per sample of: 0 CasADi verdict+plan, 1 emitted verdict+plan, 2 CasADi verdict+full, 3 emitted, over N_S. */
static double kernels(int which)
{
    const casadi_real *arg[N_ARG];
    casadi_real *res[N_RES], out[N_OUT], normal = 0.0, acc = 0.0;
    double t0;
    int s, i, off;
    for (i = 0, off = 0; i < N_RES; i++) {
        res[i] = out + off;
        off += plan_res[i];
    }
    t0 = now();
    for (s = 0; s < N_S; s++) {
        casadi_real *rv[1];
        for (i = 0, off = 0; i < N_ARG; i++) {
            arg[i] = in[s] + off;
            off += step_arg[i];
        }
        rv[0] = &normal;
        switch (which) {
        case 0: (void)${P}_cs_verdict(arg, rv, 0, 0, 0); (void)${P}_cs_plan(arg, res, 0, 0, 0); break;
        case 1: (void)${P}_em_verdict(arg, rv, 0, 0, 0); (void)${P}_em_plan(arg, res, 0, 0, 0); break;
        case 2: (void)${P}_cs_verdict(arg, rv, 0, 0, 0); (void)${P}_cs_full(arg, res, 0, 0, 0); break;
        default: (void)${P}_em_verdict(arg, rv, 0, 0, 0); (void)${P}_em_full(arg, res, 0, 0, 0); break;
        }
        acc += out[0] + normal;
    }
    sink = acc;
    return (now() - t0) / N_S;
}

/* ns per sample of the wrapped step (verdict, then plan or full), 4 CasADi's kernel, 5 the emitted one. */
static double steps(int which)
{
    ${P}_state st;
    ${P}_output out;
    double t0, acc = 0.0;
    int s;
    const ${P}_params *par = (which == 4) ? &cs_${P}_params_default : &em_${P}_params_default;
    (void)((which == 4) ? cs_${P}_init(&st, par, $T_F, &meas[0], &ref[0])
                        : em_${P}_init(&st, par, $T_F, &meas[0], &ref[0]));
    t0 = now();
    for (s = 0; s < N_S; s++) {
        acc += (double)((which == 4) ? cs_${P}_step(&st, &meas[s], &ref[s], &out)
                                     : em_${P}_step(&st, &meas[s], &ref[s], &out));
        acc += out.u;
    }
    sink = (casadi_real)acc;
    return (now() - t0) / N_S;
}

int main(int argc, char **argv)
{
    static double t[6][REPS];
    double buf[N_STEP_IN + 9];
    int s, i, r;
    FILE *f;
    if (argc != 2 || (f = fopen(argv[1], "rb")) == NULL) {
        return 2;
    }
    for (s = 0; s < N_S; s++) {
        if (fread(buf, sizeof(double), N_STEP_IN + 9, f) != N_STEP_IN + 9) {
            return 2;
        }
        for (i = 0; i < N_STEP_IN; i++) {
            in[s][i] = (casadi_real)buf[i];
        }
        memcpy(&meas[s], buf + N_STEP_IN, sizeof(double) * 5); /* double build: the structs are 5 and 4 reals */
        memcpy(&ref[s], buf + N_STEP_IN + 5, sizeof(double) * 4);
    }
    fclose(f);
    for (r = 0; r < REPS; r++) { /* interleaved, the order rotating, so drift and noise hit both alike */
        for (i = 0; i < 6; i++) {
            int w = (i + r) % 6;
            t[w][r] = (w < 4) ? kernels(w) : steps(w);
        }
    }
    for (i = 0; i < 6; i++) {
        qsort(t[i], REPS, sizeof(double), cmp);
    }
    printf("{\"casadi_normal\": %.2f, \"emitted_normal\": %.2f, \"casadi_full\": %.2f, \"emitted_full\": %.2f, "
           "\"casadi_step\": %.2f, \"emitted_step\": %.2f}\n",
           t[0][REPS / 2], t[1][REPS / 2], t[2][REPS / 2], t[3][REPS / 2], t[4][REPS / 2], t[5][REPS / 2]);
    return 0;
}
""")


def bench(prefix: str, d: Path, reps: int = 301, n_samples: int = 500, cc: str | None = None) -> dict[str, float]:
    """Median ns per sample, same program and run: CasADi's and the emitted kernels (verdict + plan, verdict +
    full) on states of a trajectory, and the wrapped step (codegen.generate's ``P.c``) with either kernel.

    Parameters
    ----------
    prefix : str
        The controller's C prefix.
    d : Path
        A scratch directory.
    reps, n_samples : int
        Repetitions (the median is over them) and samples per repetition.
    cc : str, optional
        Compiler (default: codegen.build's first).

    Returns
    -------
    dict of str to float
        ``casadi_normal``, ``emitted_normal``, ``casadi_full``, ``emitted_full``, ``casadi_step``,
        ``emitted_step``: median ns per sample.
    """
    cc = cc or build.default_compiler()
    fns, n = functions(prefix), sizes(prefix)
    rng = np.random.default_rng(3)
    # States along a trajectory: init, then plan or full as the verdict says (CasADi's VM, in Python).
    mr = np.array(list(synthetic_trajectory(rng, n_samples)))
    mr[:, :5] = np.where(np.isfinite(mr[:, :5]), mr[:, :5], 0.0)
    par = par_vector(prefix)
    ev = {k: fns[k] for k in ("init", "verdict", "plan", "full")}

    def flat(res: list) -> np.ndarray:
        return np.concatenate([np.asarray(v.full(), dtype=float).ravel(order="F") for v in res])

    def split(v: np.ndarray, f: ca.Function) -> list[np.ndarray]:
        return np.split(v, np.cumsum(_nnz_in(f))[:-1])

    x = flat(ev["init"].call(split(np.concatenate([[CP.t_F], mr[0], par]), ev["init"])))[:n["x"]]
    rows = []
    for s in range(n_samples):
        v = np.concatenate([x, mr[s], par])
        rows.append(np.concatenate([v, mr[s]]))
        args = split(v, ev["plan"])
        normal = float(flat(ev["verdict"].call(args))[0]) != 0.0
        x = flat(ev["plan" if normal else "full"].call(args))[1:1 + n["x"]]
    # Two wrappers, their API renamed apart, each with its kernel.
    files = wrapper_sources(prefix, "double")
    objs = []
    d.mkdir(parents=True, exist_ok=True)
    trees = {"cs": with_casadi_kernel(files, prefix, "double"), "em": with_emitted_kernel(files, prefix, "double")}
    for tag, tree in trees.items():
        sub = d / tag
        sub.mkdir(exist_ok=True)
        for name, text in tree.items():
            (sub / name).write_text(text)
        renames = [f"-D{prefix}_{a}={tag}_{prefix}_{a}" for a in gen.API_NAMES]
        obj = d / f"{tag}.o"
        build.run([cc, *build.STRICT_FLAGS, *renames, f"-I{sub}", "-c", sub / f"{prefix}.c", "-o", obj])
        objs.append(obj)
    (d / "cs_kernel.inc").write_text(casadi_kernel(prefix, "double"))
    (d / "em_kernel.inc").write_text(emitted(prefix, "double"))
    src = BENCH.substitute(P=prefix, N_STEP_IN=sum(_nnz_in(fns["plan"])), N_STEP_ARG=fns["plan"].n_in(),
                           N_PLAN_RES=fns["plan"].n_out(), N_OUT=sum(_nnz_out(fns["plan"])), N_SAMPLES=n_samples,
                           REPS=reps, STEP_ARG=", ".join(map(str, _nnz_in(fns["plan"]))),
                           PLAN_RES=", ".join(map(str, _nnz_out(fns["plan"]))), T_F=repr(CP.t_F))
    (d / "bench.c").write_text(src)
    exe = d / "bench"
    build.run([cc, *build.STRICT_FLAGS, f"-I{d}", f"-I{d / 'cs'}", d / "bench.c", *objs, "-o", exe, *build.LIBS])
    (d / "in.bin").write_bytes(np.array(rows, dtype="<f8").tobytes())
    out = subprocess.run([str(exe), str(d / "in.bin")], check=True, capture_output=True, text=True).stdout
    return json.loads(out)


@pytest.mark.slow
@pytest.mark.parametrize("prefix", PREFIXES)
def test_emitted_step_is_no_slower(prefix: str, tmp_path: Path) -> None:
    t = bench(prefix, tmp_path)
    print(f"{prefix}: median ns per sample: {t}")
    # why a margin: two shared cores; the medians of interleaved repetitions still wobble by a few percent
    for what in ("normal", "full", "step"):
        assert t[f"emitted_{what}"] <= 1.10 * t[f"casadi_{what}"], (what, t)
