"""codegen.emit: the project's own MISRA C kernels against CasADi's generated C of the same Functions.

- bit for bit: one C program per controller, real type and compiler runs CasADi's four kernels and the
  emitted ones on the same inputs (random and edge points, NULL arguments, chained trajectories including
  a closed-loop replay) and compares every output byte for byte, the sign of zero included; two NaNs
  count as equal whatever their payload (the compiler's choice, for CasADi's own C too);
- strict warnings: the emitted kernels with gcc and clang and ``-Wconversion -Wdouble-promotion
  -Wshadow`` (the wrapper with them is generated/, built by tests/test_codegen.py and test_single.py);
- MISRA: cppcheck's addon on the wrapper's translation unit with a small kernel set that uses every op
  the emitter writes (seconds; the full kernels: ``make misra``), and with CasADi's C of the same;
- ops: one statement per instruction, the same floating-point operations as CasADi's text.

CasADi's CodeGenerator output of the same Functions is the cross-check build throughout. The speed of
both is a benchmark, not a test: ``python -m harness.bench_kernels`` (also in ``make bench``), whose
helpers (the Functions, both kernels' text, the wrapper's sources, the trajectory) these tests share.
"""

from __future__ import annotations

import functools
import re
import shutil
import subprocess
from collections import Counter
from pathlib import Path
from string import Template

import casadi as ca
import numpy as np
import pytest

from codegen import build, emit, kernels
from codegen.layout import layout
from codegen.misra.parse import Finding
from design import control_law as cl
from harness.bench_kernels import (
    CASADI_KERNEL_FLAGS,
    DBL_MAX,
    EDGES,
    KERNELS,
    KIND,
    PREFIXES,
    P,
    adapter_source,
    bindings,
    casadi_kernel,
    casadi_renamed,
    emitted,
    emitted_bound,
    functions,
    nnz_in,
    nnz_out,
    par_vector,
    perturbed,
    sizes,
    synthetic_trajectory,
    with_casadi_kernel,
    with_emitted_kernel,
    wrapper_sources,
)

CP, DOM = P.controller, P.domain
REALS = ("double", "float")
EXTRA_WARNINGS = ("-Wconversion", "-Wdouble-promotion", "-Wshadow")


# --- both kernels' text ------------------------------------------------------------------------------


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


def test_generator_emits_these_kernels() -> None:
    # what codegen.kernels.generate returns is the emitter's text of these Functions with the wrapper's
    # interface, with their figures; and it is what the rendered tree holds
    for p in PREFIXES:
        ctrl = cl.build(P, KIND[p])
        for real in REALS:
            text, infos = kernels.generate(ctrl, layout(P, KIND[p]), f"{p}_cs", real, p)
            assert text == emitted_bound(p, real)
            assert {n: (i.name, i.n_instructions, i.n_nodes) for n, i in infos.items()} == {
                n: (f.name(), f.n_instructions(), f.n_nodes()) for n, f in functions(p).items()}
            files = wrapper_sources(p, real)
            assert with_emitted_kernel(files, p, real) == files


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
            # the inline fmin/fmax of codegen.emit (a NaN test and one comparison) counts as the call it replaces
            rhs = re.sub(r"\(isnan\((a\d+)\) != 0\) \? (a\d+) : \(\(\2 ([<>]) \1\) \? \2 : \1\)",
                         lambda m: f"{'fmin' if m.group(3) == '<' else 'fmax'}({m.group(2)}, {m.group(1)})", rhs)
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


def masks(rng: np.random.Generator, n_arg: int, n_res: int) -> tuple[int, int]:
    """NULL masks for the arguments and results: none mostly, a random few in 3 % of the cases."""
    if rng.random() >= 0.03:
        return 0, 0
    return (int(sum(1 << int(i) for i in rng.choice(n_arg, int(rng.integers(1, 4)), replace=False))),
            int(sum(1 << int(i) for i in rng.choice(n_res, int(rng.integers(1, 4)), replace=False))))


@functools.cache
def closed_loop_replay(kind: str) -> np.ndarray:
    """meas + ref of a closed loop of the symbolic controller on the bench sensors (0.6 s), to replay."""
    from harness import simulate as sim
    from harness.symbolic import SymbolicController

    run = sim.simulate(P, SymbolicController(kind, params=P), t_F=1.0, duration=0.6, force=sim.PAPER_FORCE,
                       sensors=sim.Sensors.bench(P, seed=1))
    return np.concatenate([run.meas, run.ref], axis=1)


@functools.cache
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
        P=prefix, N_X=n["x"], N_MR=n["m"] + n["r"], N_P=n["p"], N_INIT_IN=sum(nnz_in(fns["init"])),
        N_STEP_IN=sum(nnz_in(fns["plan"])), INIT_ARG=lst(nnz_in(fns["init"])), INIT_RES=lst(nnz_out(fns["init"])),
        STEP_ARG=lst(nnz_in(fns["plan"])), VERDICT_RES=lst(nnz_out(fns["verdict"])),
        PLAN_RES=lst(nnz_out(fns["plan"])), N_INIT_ARG=fns["init"].n_in(), N_INIT_RES=fns["init"].n_out(),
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


@pytest.mark.slow
def test_wrapper_compiles_with_casadis_kernel_behind_the_adapter(tmp_path: Path) -> None:
    # harness.bench_kernels' other build: CasADi's kernel in the wrapper, behind arg/res adapters. Its
    # entry points leave iw, w and mem unused, hence CASADI_KERNEL_FLAGS there (and only there).
    cc = build.default_compiler()
    for p in PREFIXES:
        files = with_casadi_kernel(wrapper_sources(p, "double"), p, "double")
        for name, text in files.items():
            (tmp_path / name).write_text(text)
        cmd = [cc, *build.STRICT_FLAGS, f"-I{tmp_path}", "-fsyntax-only", tmp_path / f"{p}.c"]
        build.run([*cmd[:-1], *CASADI_KERNEL_FLAGS, cmd[-1]])
        with pytest.raises(RuntimeError, match="unused-parameter"):
            build.run(cmd)


# --- MISRA -------------------------------------------------------------------------------------------
# cppcheck's MISRA addon takes 5-13 minutes per translation unit on the full kernels (init has ~6000
# instructions): too slow for the tests. The full kernels are checked by `make misra` (codegen.misra ->
# docs/misra_report.md, which tests/test_misra.py reads). Here the check is on a small kernel set whose
# text has every statement form the emitter writes: one compact Function with every op of
# emit.supported_ops() in every operand role, dropped into the rendered wrapper's unit in place of the
# real kernel (seconds).


def small_functions(prefix: str) -> dict[str, ca.Function]:
    """Four small kernels "init", "verdict", "plan", "full" (named ``P_cs_<kernel>``): 4 scalar inputs, 1 output.

    One compact Function of every op codegen.emit writes, with selects on comparison results and on
    plain reals, logic on both, and comparison results read as reals; the same for "init", "verdict"
    and "full". "plan" pads it with a chain of multiply-adds up to the select density under which
    the emitter reads a select's condition from the bool's real copy (emit.SELECTS_ON_REAL_UP_TO), so
    that both ways of writing a select appear, as in the real kernels.
    """
    a, b, c, d = (ca.SX.sym(n) for n in "abcd")
    s = a + b
    w = -((s - c) * d / a)
    tw = 2 * w  # OP_TWICE
    mx = ca.fmax(ca.fmin(ca.floor(ca.sqrt(ca.fabs(tw * tw - b))), c), d)  # OP_SQ, ...
    lt, le = a < b, c <= d
    cond = ca.logic_or(ca.logic_and(le, ca.logic_not(lt)), d)  # logic on bools, and on a real (d)
    y = (ca.if_else(cond, ca.sign(mx), 0) + ca.if_else(c, mx, 0) + ca.if_else(lt, w, 0)  # selects: bool, real
         + lt * s + ca.logic_not(c) + ca.logic_and(a, b) + (d > a) + 0.25 * w - 1e-3)
    pad = y
    while True:
        g = ca.Function("pad", [a, b, c, d], [pad])
        n_sel = sum(g.instruction_id(k) == ca.OP_IF_ELSE_ZERO for k in range(g.n_instructions()))
        if n_sel <= emit.SELECTS_ON_REAL_UP_TO * g.n_instructions():
            break
        pad = pad * c + b
    return {k: ca.Function(f"{prefix}_cs_{k}", [a, b, c, d], [pad if k == "plan" else y], ["a", "b", "c", "d"],
                           ["y"]) for k in KERNELS}


def small_bindings(prefix: str) -> dict[str, emit.Binding]:
    """The wrapper's interface (codegen.kernels.bindings) for :func:`small_functions`: each kernel's
    parameters, its 4 inputs read from fields spread over them (the rest cast to void), its output
    written to the first of its outputs (``full``: the status, the last)."""
    out = {}
    for name, b in bindings(prefix).items():
        flat = [e for v in b.inputs for e in v]
        picks = tuple((flat[round(i * (len(flat) - 1) / 3)],) for i in range(4))
        lvalue = b.outputs[-1][0] if name == "full" else b.outputs[0][0]
        out[name] = emit.Binding(b.params, b.names, picks, ((lvalue,),))
    return out


def operand_kinds(f: ca.Function) -> set[tuple[str, str]]:
    """(operand role of emit._OPS, "bool" or "real": what wrote the operand) over ``f``'s algorithm."""
    bool_made: dict[int, bool] = {}  # slot -> whether a comparison or logic op wrote it last
    seen = set()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in emit._OPS:
            roles = emit._OPS[op][0]
            seen |= {(r, "bool" if bool_made.get(i) else "real")
                     for i, r in zip(f.instruction_input(k), roles, strict=False)}
        if op != ca.OP_OUTPUT:
            (o,) = f.instruction_output(k)
            bool_made[o] = op in emit._OPS and emit._OPS[op][1] == "b"
    return seen


def misra_kernel_findings(prefix: str, kernel: str, extra: dict[str, str] | None = None,
                          counted: str | None = None) -> list[Finding]:
    """cppcheck + MISRA addon on the rendered wrapper's unit with ``kernel`` as ``P_kernel.inc``: its findings.

    ``extra``: more files beside it (name -> text), which ``kernel`` includes; ``counted``: the file whose
    findings are returned (default ``P_kernel.inc``).
    """
    import tempfile

    from codegen.misra import run

    files = {**wrapper_sources(prefix, "double"), f"{prefix}_kernel.inc": kernel, **(extra or {})}
    with tempfile.TemporaryDirectory(prefix="misra-emit-") as tmp_s:  # why: the addon writes dumps beside the sources
        tmp = Path(tmp_s)
        for name, text in files.items():
            (tmp / name).write_text(text)
        found = run.run_cppcheck(tmp / f"{prefix}.c", tmp, cache=None)
    return [f for f in found if f.file == (counted or f"{prefix}_kernel.inc")]


def test_small_kernels_cover_every_op_and_role(tmp_path: Path) -> None:
    # what the MISRA test below relies on: every op the emitter writes (so an op added to it without
    # coverage here fails), every operand role on both kinds of operand, both ways of writing a select;
    # and the text compiles in the wrapper with the library's flags
    prefix = PREFIXES[0]
    fns = small_functions(prefix)
    roles = {(r, kind) for roles_, _, _ in emit._OPS.values() for r in roles_ for kind in ("real", "bool")}
    for f in fns.values():
        ops = {f.instruction_id(k) for k in range(f.n_instructions())}
        assert ops - {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT} == emit.supported_ops()
        assert operand_kinds(f) == roles
    text = emit.kernel_source(fns, f"{prefix}_cs", "double", small_bindings(prefix))
    assert re.search(r"= b\d+ \? a\d+ : 0\.0;", text) and re.search(r"= \(a\d+ != 0\.0\) \? a\d+ : 0\.0;", text)
    assert re.search(r"^    bool b(\d+) = .*\n    casadi_real a\1 = b\1 \? 1\.0 : 0\.0;", text, flags=re.M)
    for name, t in {**wrapper_sources(prefix, "double"), f"{prefix}_kernel.inc": text}.items():
        (tmp_path / name).write_text(t)
    unit = tmp_path / f"{prefix}.c"
    build.run([build.default_compiler(), *build.STRICT_FLAGS, f"-I{tmp_path}", "-fsyntax-only", unit])


def test_misra_no_required_findings_in_an_emitted_kernel_of_every_op() -> None:
    # The same cppcheck run on the same wrapper unit, once with the emitted small kernels and once with
    # CasADi's C of the same Functions (in a file of its own, behind arg/res adapters, which are not counted).
    from codegen import misra
    from codegen.misra.report import RULES

    if not misra.available():
        pytest.skip("cppcheck with the MISRA addon not installed (apt-get install cppcheck)")
    prefix = PREFIXES[0]
    fns, binds = small_functions(prefix), small_bindings(prefix)
    found = misra_kernel_findings(prefix, emit.kernel_source(fns, f"{prefix}_cs", "double", binds))
    gen_ = ca.CodeGenerator(f"{prefix}_kernel.inc", {**kernels.CASADI_OPTIONS, "prefix": f"{prefix}_cs_"})
    for f in fns.values():
        gen_.add(f)
    cs_found = misra_kernel_findings(prefix, f'#include "{prefix}_casadi.inc"\n' + adapter_source(prefix, binds),
                                     {f"{prefix}_casadi.inc": casadi_renamed(gen_.dump(), prefix)},
                                     f"{prefix}_casadi.inc")
    before, after = Counter(f.rule for f in cs_found), Counter(f.rule for f in found)

    def category(rule: str) -> str:
        return RULES.get(rule, ("?",))[0]

    lines = [f"{r:>6} {category(r):<9} CasADi {before[r]:>4}  emitted {after[r]:>3}"
             for r in sorted(set(before) | set(after), key=lambda r: [int(x) for x in r.split(".") if x.isdigit()])]
    print(f"{prefix}: small kernels' findings by rule\n" + "\n".join(lines))
    for f in found:
        print(f"  {f.file}:{f.line}:{f.column} {f.id}: {f.message}")
    not_advisory = {r: n for r, n in after.items() if category(r) != "advisory"}
    assert not not_advisory, f"required, mandatory or unknown findings in the emitted kernel: {not_advisory}"
    # the check can fail: on CasADi's C of the same Functions it finds required ones
    assert sum(n for r, n in before.items() if category(r) in ("required", "mandatory")) > 0, before
