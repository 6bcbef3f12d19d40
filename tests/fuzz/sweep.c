/* Parameter sweep: every real of the parameter struct alone at extreme values, through init and
 * set_params, then good samples; counts what the header promises never happens.
 * Output, one line per controller:
 *   <prefix> sets <n> accepted <n> steps <n> nonfinite_state_unflagged <n> nonfinite_output <n>
 *   u_beyond_max <n> nonfinite_flagged <n> init_rejected_nonfinite <n>
 * A state or output is checked after every call; "unflagged": a non-finite state after a step
 * that set no FAULT bit. */
#include <math.h>
#include <float.h>
#include <stdio.h>
#include <string.h>
#include "pt3sm.h"
#include "ism3.h"

#define GOOD_STEPS 3000
#define WARM_STEPS 500

static const double FACTORS[] = {-1.0, 1e-6, 1e3, 1e6, 1e12};
static const double ABSOLUTE[] = {1e300, -1e300, DBL_MAX, 5e-324, 0.0};
#define N_FACTORS (sizeof FACTORS / sizeof FACTORS[0])
#define N_ABSOLUTE (sizeof ABSOLUTE / sizeof ABSOLUTE[0])

static int all_finite(const double *v, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (!(fabs(v[i]) <= DBL_MAX)) {
            return 0;
        }
    }
    return 1;
}

/* A good sample at step k: rest pressures, the paper's sine tracked to within a few microns. */
static void sample(unsigned k, double *meas, double *ref)
{
    const double t = 0.001 * (double)k;
    const double wob = 1e-6 * sin(7.3 * t) + 2e-6 * cos(131.0 * t);
    ref[0] = 0.04 * sin(t);
    ref[1] = 0.04 * cos(t);
    ref[2] = -0.04 * sin(t);
    ref[3] = -0.04 * cos(t);
    meas[0] = 5.3e5 + 500.0 * sin(53.0 * t);   /* p_N */
    meas[1] = 5.3e5 + 500.0 * cos(47.0 * t);   /* p_P */
    meas[2] = ref[1];                          /* v (not read with the estimator) */
    meas[3] = ref[0] + wob;                    /* y */
    meas[4] = ref[2];                          /* a */
}

typedef struct {
    unsigned long sets, accepted, steps, unflagged, out_nonfinite, u_beyond, flagged, init_nonfinite;
} tally;

#define DEFINE_SWEEP(P, PU)                                                                              \
    /* Field by field: the structs are not arrays. */                                                   \
    static void P##_fill(unsigned k, P##_meas *m, P##_ref *r)                                           \
    {                                                                                                   \
        double mv[5], rv[4];                                                                            \
        sample(k, mv, rv);                                                                              \
        m->p_N = mv[0]; m->p_P = mv[1]; m->v = mv[2]; m->y = mv[3]; m->a = mv[4];                     \
        r->y_ref = rv[0]; r->dy_ref = rv[1]; r->ddy_ref = rv[2]; r->dddy_ref = rv[3];                   \
    }                                                                                                   \
                                                                                                        \
    static void P##_run(P##_state *st, tally *c, unsigned k0)                                           \
    {                                                                                                   \
        unsigned k;                                                                                     \
        for (k = k0; k < k0 + GOOD_STEPS; ++k) {                                                        \
            P##_meas m;                                                                                 \
            P##_ref r;                                                                                  \
            P##_output out;                                                                             \
            uint32_t s;                                                                                 \
            double xr[PU##_NX];                                                                         \
            P##_fill(k, &m, &r);                                                                        \
            s = P##_step(st, &m, &r, &out);                                                             \
            c->steps++;                                                                                 \
            (void)P##_x_reals(&st->x, xr);                                                              \
            if (!all_finite(xr, PU##_NX)) {                                                             \
                if ((s & PU##_STATUS_FAULT_MASK) == 0u) {                                               \
                    c->unflagged++;                                                                     \
                }                                                                                       \
            }                                                                                           \
            if (!all_finite(&out.u, 1) || !all_finite(&out.sigma, 1)) {                                 \
                c->out_nonfinite++;                                                                     \
            }                                                                                           \
            if (fabs(out.u) > PU##_U_MAX) {                                                             \
                c->u_beyond++;                                                                          \
            }                                                                                           \
            if ((s & PU##_STATUS_NONFINITE) != 0u) {                                                    \
                c->flagged++;                                                                           \
            }                                                                                           \
        }                                                                                               \
    }                                                                                                   \
                                                                                                        \
    static void P##_sweep(void)                                                                         \
    {                                                                                                   \
        const size_t n = sizeof(P##_params) / sizeof(double);                                           \
        tally c;                                                                                        \
        size_t j, v;                                                                                    \
        memset(&c, 0, sizeof c);                                                                        \
        for (j = 0; j < n; ++j) {                                                                       \
            for (v = 0; v < N_FACTORS + N_ABSOLUTE; ++v) {                                              \
                int path;                                                                               \
                for (path = 0; path < 2; ++path) {                                                      \
                    P##_params par = P##_params_default;                                                \
                    double *f = (double *)&par;                                                         \
                    P##_state st;                                                                       \
                    P##_meas m;                                                                         \
                    P##_ref r;                                                                          \
                    uint32_t s;                                                                         \
                    f[j] = v < N_FACTORS ? FACTORS[v] * f[j] : ABSOLUTE[v - N_FACTORS];                 \
                    memset(&st, 0, sizeof st);                                                          \
                    P##_fill(0u, &m, &r);                                                               \
                    c.sets++;                                                                           \
                    if (path == 0) { /* init with the set */                                            \
                        s = P##_init(&st, &par, PU##_T_F_NOMINAL, &m, &r);                              \
                        if ((s & PU##_STATUS_NONFINITE) != 0u) {                                        \
                            c.init_nonfinite++;                                                         \
                        }                                                                               \
                        if ((s & PU##_STATUS_FAULT_MASK) != 0u) {                                       \
                            continue;                                                                   \
                        }                                                                               \
                        c.accepted++;                                                                   \
                        P##_run(&st, &c, 1u);                                                           \
                    } else { /* init with the defaults, run, then switch to the set */                  \
                        P##_state keep;                                                                 \
                        (void)P##_init(&st, &P##_params_default, PU##_T_F_NOMINAL, &m, &r);             \
                        P##_run(&st, &c, 1u);                                                           \
                        keep = st;                                                                      \
                        s = P##_set_params(&st, &par);                                                  \
                        if (s != 0u) {                                                                  \
                            if (memcmp(&keep, &st, sizeof st) != 0) {                                   \
                                c.unflagged++; /* a rejected set must change nothing */                 \
                            }                                                                           \
                            continue;                                                                   \
                        }                                                                               \
                        c.accepted++;                                                                   \
                        P##_run(&st, &c, 1u + GOOD_STEPS);                                              \
                    }                                                                                   \
                }                                                                                       \
            }                                                                                           \
        }                                                                                               \
        printf(#P " sets %lu accepted %lu steps %lu nonfinite_state_unflagged %lu nonfinite_output %lu "  \
               "u_beyond_max %lu nonfinite_flagged %lu init_rejected_nonfinite %lu\n",                    \
               c.sets, c.accepted, c.steps, c.unflagged, c.out_nonfinite, c.u_beyond, c.flagged,          \
               c.init_nonfinite);                                                                       \
    }

DEFINE_SWEEP(pt3sm, PT3SM)
DEFINE_SWEEP(ism3, ISM3)

int main(void)
{
    pt3sm_sweep();
    ism3_sweep();
    return 0;
}
