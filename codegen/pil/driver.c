/*
 * Processor-in-the-loop driver (codegen/pil/): the same source runs on the emulated
 * Cortex-M4F (QEMU mps2-an386, newlib semihosting) and on the x86-64 host, so both
 * sides feed the shipped <prefix>_init / <prefix>_step exactly the same bits.
 *
 * Compile with
 *   -DPIL_PREFIX=pt3sm -DPIL_HEADER='"pt3sm.h"' -DPIL_REAL=double -DPIL_NX=16 -DPIL_HEADER_NX=PT3SM_NX
 * (or ism3 / float; PIL_NX = len(design.control_law.STATE_NAMES), checked against the
 * header's <PREFIX>_NX), together with the controller's translation unit. The float
 * header maps pt3sm_init, ... onto the exported pt3sm_f32_init, ... by macros, so
 * this source is the same for both precisions. Init uses the library's default
 * parameters, <prefix>_params_default.
 *
 * Protocol. The driver reads fixed-length records from the file "pil.in" and writes
 * one line per record to "pil.out", both relative to the working directory (on the
 * target, QEMU's working directory: semihosting opens host files). pil.in may be a
 * regular file (lockstep: the whole table at once) or a FIFO (closed loop: one
 * exchange per sample). Every real travels as the hexadecimal IEEE-754 bit pattern of
 * PIL_REAL (16 digits for double, 8 for float): exact, including NaN payloads, which
 * printf's %a would not keep (and newlib's printf has no %a).
 *
 *   input  "<T> <n:8 hex> <v0> ... <v9>\n"   (fixed length, 10 reals)
 *     T = I: v = t_F, meas[5], ref[4]          -> "I <ticks> <status> <x[NX]>" (x: <prefix>_x_reals of the state)
 *     T = S: v = meas[5], ref[4], (unused); n = repetitions
 *                                              -> "S <ticks> <base> <status> <u> <diag[11]> <x[NX]>"
 *     T = C: n = loop count (calibration)      -> "C <ticks>"
 *     T = Q: end                               -> "Q"
 *
 * Timing (target only; 0 on the host): SysTick on the processor clock, read around the
 * calls. A step record with n > 1 runs the step n times from the same state (the
 * controller state x is restored before each call; the parameter pointer and the ready
 * word do not change) and, for
 * the baseline, n calls of an empty function with the same signature through the same
 * kind of call; (ticks - base) / n is then the step's cost at a resolution n times
 * finer than one tick. The last repetition leaves the state advanced by one sample.
 */
#define _POSIX_C_SOURCE 200112L /* open/read/write under -std=c99 on the host */

#include <fcntl.h>
#include <stdint.h>
#include <string.h>
#include <unistd.h>

#include PIL_HEADER

#define PIL_CAT2(a, b) a##b
#define PIL_CAT(a, b) PIL_CAT2(a, b)
#define P(name) PIL_CAT(PIL_PREFIX, name)  /* P(_step) -> pt3sm_step */

typedef PIL_REAL real;
typedef P(_x) pil_x;
typedef P(_state) pil_state;
typedef P(_meas) pil_meas;
typedef P(_ref) pil_ref;
typedef P(_output) pil_output;

/* PIL_REAL must be the header's real type (C99 has no _Static_assert: a negative array size fails). */
typedef char pil_real_matches_header[(sizeof(real) == sizeof(P(_real))) ? 1 : -1];

/* The state as P(_x_reals) gives it: NX reals in design.control_law.STATE_NAMES order. */
#define NX PIL_NX
typedef char pil_nx_matches_header[(PIL_HEADER_NX == (unsigned)PIL_NX) ? 1 : -1]; /* PIL_NX: the host's count */
#define NDIAG 11
#define NIN 10
#define W ((int)(2 * sizeof(real)))               /* hex digits per real */
#define IN_LEN (1 + 1 + 8 + NIN * (1 + W) + 1)     /* bytes per input record */
#define OUT_MAX (4 + 3 * 9 + (1 + NDIAG + NX) * 17 + 2)

#if defined(__ARM_ARCH)
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static void timer_start(void)
{
    SYST_RVR = 0x00FFFFFFu; /* the full 24-bit range */
    SYST_CVR = 0u;
    SYST_CSR = 5u;          /* ENABLE | CLKSOURCE = processor clock, no interrupt */
}

static uint32_t timer_now(void)
{
    return SYST_CVR;
}

/* Ticks between two readings of the down-counter (valid below 2^24 ticks). */
static uint32_t ticks(uint32_t before, uint32_t after)
{
    return (before - after) & 0x00FFFFFFu;
}

/* n iterations of a two-instruction loop: 2n instructions, to calibrate ticks per instruction. */
static uint32_t calibrate(uint32_t n)
{
    uint32_t t0;
    n = n == 0u ? 1u : n; /* 0 would run 2^32 iterations */
    t0 = timer_now();
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    return ticks(t0, timer_now());
}
#else
static void timer_start(void) {}
static uint32_t timer_now(void) { return 0u; }
static uint32_t ticks(uint32_t before, uint32_t after) { return before - after; }
static uint32_t calibrate(uint32_t n) { (void)n; return 0u; }
#endif

typedef uint32_t (*step_fn)(pil_state *, const pil_meas *, const pil_ref *, pil_output *);

static uint32_t empty_step(pil_state *s, const pil_meas *m, const pil_ref *r, pil_output *o)
{
    (void)s;
    (void)m;
    (void)r;
    (void)o;
    return 0u;
}

/* Volatile pointers: the compiler can neither inline the empty baseline away nor call the
 * two differently, so the baseline costs exactly what the call around the step costs. */
static step_fn volatile pil_step = P(_step);
static step_fn volatile pil_empty = empty_step;

static pil_state state; /* in .bss: the caller-owned state of the API */

static int hexval(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* n hex digits -> value; -1 in *ok on a bad digit. */
static uint64_t parse_hex(const char *s, int n, int *ok)
{
    uint64_t v = 0u;
    int i;
    for (i = 0; i < n; ++i) {
        int d = hexval(s[i]);
        if (d < 0) {
            *ok = 0;
        }
        v = (v << 4) | (uint64_t)(d < 0 ? 0 : d);
    }
    return v;
}

static char *put_hex(char *p, uint64_t v, int n)
{
    static const char digits[] = "0123456789abcdef";
    int i;
    *p++ = ' ';
    for (i = n - 1; i >= 0; --i) {
        p[i] = digits[v & 0xFu];
        v >>= 4;
    }
    return p + n;
}

static real real_from_bits(uint64_t b)
{
    real x;
    if (sizeof(real) == 8) {
        memcpy(&x, &b, sizeof x);
    } else {
        uint32_t b32 = (uint32_t)b;
        memcpy(&x, &b32, sizeof x);
    }
    return x;
}

static uint64_t bits_from_real(real x)
{
    if (sizeof(real) == 8) {
        uint64_t b;
        memcpy(&b, &x, sizeof b);
        return b;
    } else {
        uint32_t b32;
        memcpy(&b32, &x, sizeof b32);
        return b32;
    }
}

static char *put_real(char *p, real x)
{
    return put_hex(p, bits_from_real(x), W);
}

static char *put_state(char *p)
{
    real x[NX];
    int i;
    (void)P(_x_reals)(&state.x, x);
    for (i = 0; i < NX; ++i) {
        p = put_real(p, x[i]);
    }
    return p;
}

enum direction { FROM_FILE, TO_FILE };

/* Reads or writes all n bytes of buf, resuming short transfers: 0, or -1 at end of file or on an error. */
static int transfer(int fd, char *buf, int n, enum direction dir)
{
    int done = 0;
    while (done < n) {
        size_t left = (size_t)(n - done);
        int k = dir == FROM_FILE ? (int)read(fd, buf + done, left) : (int)write(fd, buf + done, left);
        if (k <= 0) {
            return -1;
        }
        done += k;
    }
    return 0;
}

static void unpack(const real *v, pil_meas *m, pil_ref *r) /* 9 reals: meas[5], ref[4] */
{
    m->p_N = v[0];
    m->p_P = v[1];
    m->v = v[2];
    m->y = v[3];
    m->a = v[4];
    r->y_ref = v[5];
    r->dy_ref = v[6];
    r->ddy_ref = v[7];
    r->dddy_ref = v[8];
}

int main(void)
{
    char in[IN_LEN];
    char out[OUT_MAX];
    int fin, fout;

    /* Input first: a FIFO's writer (the host) opens in the same order. */
    fin = open("pil.in", O_RDONLY);
    if (fin < 0) {
        return 3;
    }
    fout = open("pil.out", O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fout < 0) {
        return 4;
    }
    timer_start();
    for (;;) {
        real v[NIN];
        pil_meas m;
        pil_ref r;
        char *p = out;
        uint32_t n;
        int ok = 1;
        int i;

        if (transfer(fin, in, IN_LEN, FROM_FILE) != 0) {
            return 5; /* end of input without a Q record */
        }
        n = (uint32_t)parse_hex(in + 2, 8, &ok);
        for (i = 0; i < NIN; ++i) {
            v[i] = real_from_bits(parse_hex(in + 11 + i * (1 + W), W, &ok));
        }
        if (!ok || in[IN_LEN - 1] != '\n') {
            return 6; /* malformed record: the host and the driver disagree on the format */
        }
        *p++ = in[0];
        if (in[0] == 'I') {
            uint32_t t0, t1, status;
            unpack(v + 1, &m, &r);
            t0 = timer_now();
            status = P(_init)(&state, &P(_params_default), v[0], &m, &r);
            t1 = timer_now();
            p = put_hex(p, ticks(t0, t1), 8);
            p = put_hex(p, status, 8);
            p = put_state(p);
        } else if (in[0] == 'S') {
            pil_x saved;
            pil_output o;
            uint32_t t0, t1, t2, k, status = 0u;
            unpack(v, &m, &r);
            n = n == 0u ? 1u : n;
            saved = state.x;
            t0 = timer_now();
            for (k = 0; k < n; ++k) {
                state.x = saved;
                (void)pil_empty(&state, &m, &r, &o);
            }
            t1 = timer_now();
            for (k = 0; k < n; ++k) {
                state.x = saved;
                status = pil_step(&state, &m, &r, &o);
            }
            t2 = timer_now();
            p = put_hex(p, ticks(t1, t2), 8);
            p = put_hex(p, ticks(t0, t1), 8);
            p = put_hex(p, status, 8);
            {   /* u and the diagnostics, in the output struct's order */
                const real fields[12] = {o.u, o.sigma, o.dsigma, o.ddsigma, o.e, o.z, o.u_n, o.u_d,
                                         o.Phi, o.Psi, o.u_tilde, o.u_raw};
                int j;
                for (j = 0; j < 12; ++j) {
                    p = put_real(p, fields[j]);
                }
            }
            p = put_state(p);
        } else if (in[0] == 'C') {
            p = put_hex(p, calibrate(n), 8);
        } else if (in[0] == 'Q') {
            *p++ = '\n';
            (void)transfer(fout, out, (int)(p - out), TO_FILE);
            (void)close(fout);
            (void)close(fin);
            return 0;
        } else {
            return 7;
        }
        *p++ = '\n';
        if (transfer(fout, out, (int)(p - out), TO_FILE) != 0) {
            return 8;
        }
    }
}
