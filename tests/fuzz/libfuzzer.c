/* libFuzzer harness for the generated controllers (generated/pt3sm.h, generated/ism3.h).
 *
 * The fuzz bytes are a short program for one controller (first byte: bit 0 selects ism3):
 * an init (default parameters, or some fields overwritten with any bit pattern), then ops:
 * bursts of steps around a nominal operating point (so the law runs on its normal path),
 * single steps with fuzzed samples, NULL arguments, set_params with mutated parameters,
 * re-inits and uninitialised states. After every call the header's contract is checked; a
 * violation prints its rule and traps, which libFuzzer reports as a crash.
 *
 * -DCHECK_STATE_FINITE=0 switches off the rule "no FAULT bit => the state is finite"
 * (params_check does not bound gains that make the estimator unstable).
 * -DFUZZ_SELFTEST=1 breaks the output rule on purpose: the harness must report a finding.
 * -DFUZZ_STANDALONE=1 adds a main() that runs the files named on the command line (no libFuzzer).
 *
 * At exit the harness prints "fuzz-steps: pt3sm=N ism3=M" and per-controller counters on stderr. */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pt3sm.h"
#include "ism3.h"

#ifndef CHECK_STATE_FINITE
#define CHECK_STATE_FINITE 1
#endif
#ifndef FUZZ_SELFTEST
#define FUZZ_SELFTEST 0
#endif

#define MAX_STEPS 4096u /* per input: enough for an unstable estimator to overflow, short enough for exec/s */

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerInitialize(int *argc, char ***argv);

/* Counters of one controller, printed at exit. */
typedef struct {
    unsigned long long steps;     /* every *_step call */
    unsigned long long law;       /* steps on a ready state with no FAULT bit: the law ran */
    unsigned long long fault;     /* steps with a FAULT bit */
    unsigned long long inits;
    unsigned long long inits_ok;
    unsigned long long sets;
    unsigned long long sets_ok;
} counters;

static counters g_count[2];
static const char *const g_name[2] = {"pt3sm", "ism3"};

static void print_totals(void)
{
    int c;
    fprintf(stderr, "fuzz-steps: pt3sm=%llu ism3=%llu\n", g_count[0].steps, g_count[1].steps);
    for (c = 0; c < 2; ++c) {
        const counters *k = &g_count[c];
        fprintf(stderr, "fuzz-counts %s: steps=%llu law=%llu fault=%llu inits=%llu inits_ok=%llu sets=%llu sets_ok=%llu\n",
                g_name[c], k->steps, k->law, k->fault, k->inits, k->inits_ok, k->sets, k->sets_ok);
    }
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    (void)atexit(print_totals);
    return 0;
}

#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static void violation(int ctl, const char *rule, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "CONTRACT VIOLATION %s rule=%s: ", g_name[ctl], rule);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    print_totals();
    fflush(stderr);
    __builtin_trap();
}

/* The fuzz bytes, read front to back; past the end every read is 0. */
typedef struct {
    const uint8_t *p;
    size_t n;
} reader;

static unsigned take_u8(reader *r)
{
    if (r->n == 0u) {
        return 0u;
    }
    r->n--;
    return *r->p++;
}

static double bits_to_double(uint64_t b)
{
    double d;
    memcpy(&d, &b, sizeof d);
    return d;
}

static double take_f64(reader *r)
{
    uint64_t b = 0u;
    int i;
    for (i = 0; i < 8; ++i) {
        b = (b << 8) | (uint64_t)take_u8(r);
    }
    return bits_to_double(b);
}

static const double g_special[16] = {
    NAN, INFINITY, -INFINITY, 0.0, -0.0, 4.9406564584124654e-324, -4.9406564584124654e-324,
    2.2250738585072014e-308, DBL_MAX, -DBL_MAX, 1e300, -1e300, 1e-300, 8388608.0, -1.0, 1.0};

/* 2^((b - 128) / 8): factors 2^-16 .. 2^16, 1 at b = 128. */
static double scale_of(unsigned b)
{
    return pow(2.0, ((double)b - 128.0) / 8.0);
}

/* A value from the bytes, mostly near `nominal` so that a mutated field stays plausible often. */
static double mutate(reader *r, double nominal)
{
    const unsigned c = take_u8(r);
    switch (c >> 5) {
    case 0:
    case 1:
        return nominal * scale_of(take_u8(r));
    case 2:
        return nominal * (1.0 + ((double)take_u8(r) - 128.0) / 1024.0);
    case 3:
        return -nominal * scale_of(take_u8(r));
    case 4:
        return g_special[c & 15u];
    case 5:
        return take_f64(r);
    case 6:
        return nominal + ((double)take_u8(r) - 128.0) * pow(10.0, (double)(c & 15u) - 8.0);
    default:
        return nominal;
    }
}

/* xorshift32: bursts draw their noise from a seed in the bytes. */
static uint32_t rng_next(uint32_t *s)
{
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return x;
}

static double rng_unit(uint32_t *s) /* [-1, 1) */
{
    return (double)rng_next(s) / 2147483648.0 - 1.0;
}

static uint64_t rng_bits(uint32_t *s)
{
    const uint64_t hi = rng_next(s);
    return (hi << 32) | (uint64_t)rng_next(s);
}

/* A glitch in a burst: a special value, a huge factor or a raw bit pattern. */
static double glitch(uint32_t *s, double nominal)
{
    switch (rng_next(s) & 3u) {
    case 0:
        return g_special[rng_next(s) & 15u];
    case 1:
        return nominal * scale_of(rng_next(s) & 255u);
    case 2:
        return bits_to_double(rng_bits(s));
    default:
        return nominal + rng_unit(s) * 1e6;
    }
}

/* The nominal trajectory: a sine reference around y = 0 and chambers near their leak equilibrium. */
typedef struct {
    double amp;   /* m */
    double omega; /* rad/s */
    double err;   /* m: tracking error of y around y_ref */
    double dp;    /* Pa: pressure noise */
    double p0;    /* Pa: mean chamber pressure */
    double t;     /* s */
} trajectory;

#define P_NOMINAL 4.2e5

static void trajectory_default(trajectory *tr)
{
    tr->amp = 0.04;
    tr->omega = 1.0;
    tr->err = 1e-4;
    tr->dp = 2e3;
    tr->p0 = P_NOMINAL;
    tr->t = 0.0;
}

/* meas = p_N, p_P, v, y, a; ref = y_ref, dy_ref, ddy_ref, dddy_ref (the headers' field order). */
static void nominal_sample(const trajectory *tr, uint32_t *s, double meas[5], double ref[4])
{
    const double w = tr->omega;
    const double sn = sin(w * tr->t);
    const double cs = cos(w * tr->t);
    ref[0] = tr->amp * sn;
    ref[1] = tr->amp * w * cs;
    ref[2] = -tr->amp * w * w * sn;
    ref[3] = -tr->amp * w * w * w * cs;
    meas[0] = tr->p0 + tr->dp * rng_unit(s);
    meas[1] = tr->p0 + tr->dp * rng_unit(s);
    meas[2] = ref[1];
    meas[3] = ref[0] + tr->err * rng_unit(s);
    meas[4] = ref[2];
}

/* One program per controller: the same source twice, with C(x) = pt3sm_x / ism3_x and K(x) = PT3SM_x / ISM3_x. */
#define CTL 0
#define C(x) pt3sm_##x
#define K(x) PT3SM_##x
#include "libfuzzer_ctl.inc"
#undef CTL
#undef C
#undef K

#define CTL 1
#define C(x) ism3_##x
#define K(x) ISM3_##x
#include "libfuzzer_ctl.inc"
#undef CTL
#undef C
#undef K

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    reader r;
    if (size == 0u) {
        return 0;
    }
    r.p = data + 1;
    r.n = size - 1u;
    if ((data[0] & 1u) == 0u) {
        pt3sm_program(&r);
    } else {
        ism3_program(&r);
    }
    return 0;
}

#if defined(FUZZ_STANDALONE) && FUZZ_STANDALONE
/* Replays the named files (a crash input, a corpus) without libFuzzer, e.g. built with gcc. */
int main(int argc, char **argv)
{
    static uint8_t buf[1u << 20];
    int i;
    (void)LLVMFuzzerInitialize(&argc, &argv);
    for (i = 1; i < argc; ++i) {
        FILE *f = fopen(argv[i], "rb");
        size_t n;
        if (f == NULL) {
            perror(argv[i]);
            return 2;
        }
        n = fread(buf, 1u, sizeof buf, f);
        (void)fclose(f);
        (void)LLVMFuzzerTestOneInput(buf, n);
    }
    return 0;
}
#endif
