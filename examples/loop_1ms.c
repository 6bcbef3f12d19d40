/*
 * A 1 ms control loop around both generated controllers, fed canned measurements.
 *
 *     cc -std=c99 -Ibuild/gcc/include examples/loop_1ms.c build/gcc/libpneu3smc.a -lm -o loop_1ms
 *     ./loop_1ms [steps [every]]     (default 1000 steps, print every 100th)
 *
 * On a target the loop body runs from the 1 ms timer interrupt: read the sensors,
 * step, write out.u to the valve. Here the "sensors" are a table of snapshots,
 * linearly interpolated, so the run is deterministic; the reference is
 * y_ref = 0.04 sin(t) m. Each printed row holds the inputs at full precision so
 * a test can replay them through the symbolic controller.
 *
 * The parameters are the generated defaults (pt3sm_params_default, from the TOML); a
 * retuned copy would go through pt3sm_set_params. init refuses bad arguments with a
 * fault bit, which a real loop must check before it drives the valve.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "ism3.h"
#include "pt3sm.h"

/* Canned snapshots 100 ms apart: p_N [Pa], p_P [Pa], v [m/s], y [m], a [m/s^2]. With an estimator
 * in the step (the default, [estimator] kind = "eso"), only p_N, p_P and y are read: the bench has
 * no velocity or acceleration sensor, and the header's meas struct marks the unread fields. */
static const double CANNED[][5] = {
    {4.0e5, 4.0e5, 0.00, 0.000, 0.0},
    {4.6e5, 3.4e5, 0.05, 0.002, 2.0},
    {5.2e5, 2.9e5, 0.12, 0.010, 1.0},
    {4.9e5, 3.3e5, 0.08, 0.022, -3.0},
    {3.6e5, 4.8e5, -0.10, 0.030, -8.0},
    {2.5e5, 6.2e5, -0.30, 0.015, 5.0},
    {3.9e5, 4.1e5, 0.02, -0.010, 12.0},
};
#define N_CANNED ((int)(sizeof CANNED / sizeof CANNED[0]))
#define CANNED_PERIOD 0.1 /* s between snapshots */

static void sensors(double t, pt3sm_meas *m)
{
    double s = fmod(t / CANNED_PERIOD, (double)N_CANNED);
    int i = (int)s;
    int j = (i + 1) % N_CANNED;
    double f = s - (double)i;
    double v[5];
    int k;
    for (k = 0; k < 5; ++k) {
        v[k] = (1.0 - f) * CANNED[i][k] + f * CANNED[j][k];
    }
    m->p_N = v[0];
    m->p_P = v[1];
    m->v = v[2];
    m->y = v[3];
    m->a = v[4];
}

static void reference(double t, pt3sm_ref *r)
{
    r->y_ref = 0.04 * sin(t);
    r->dy_ref = 0.04 * cos(t);
    r->ddy_ref = -0.04 * sin(t);
    r->dddy_ref = -0.04 * cos(t);
}

int main(int argc, char **argv)
{
    long steps = argc > 1 ? strtol(argv[1], NULL, 10) : 1000;
    long every = argc > 2 ? strtol(argv[2], NULL, 10) : 100;
    pt3sm_state pt;  /* caller-owned state: one per controller instance */
    ism3_state ism;
    pt3sm_output pt_out;
    ism3_output ism_out;
    pt3sm_meas m;
    pt3sm_ref r;
    ism3_meas mi;
    ism3_ref ri;
    const pt3sm_identity *id = pt3sm_identify();
    long k;

    if (steps < 1 || every < 1) {
        fprintf(stderr, "usage: %s [steps >= 1 [every >= 1]]\n", argv[0]);
        return 2;
    }
    printf("# pt3sm: generator %s, CasADi %s, parameters %s, %u-bit reals, state %u B\n", id->generator_version,
           id->casadi_version, id->params_digest, (unsigned)id->real_bits, (unsigned)id->state_bytes);
    printf("# k t p_N p_P v y a y_ref dy_ref ddy_ref dddy_ref u_pt3sm status_pt3sm u_ism3 status_ism3\n");
    for (k = 0; k < steps; ++k) {
        double t = (double)k * PT3SM_TS;
        uint32_t st_pt, st_ism;
        sensors(t, &m);
        reference(t, &r);
        /* The two APIs have identical layouts but distinct types. */
        mi.p_N = m.p_N; mi.p_P = m.p_P; mi.v = m.v; mi.y = m.y; mi.a = m.a;
        ri.y_ref = r.y_ref; ri.dy_ref = r.dy_ref; ri.ddy_ref = r.ddy_ref; ri.dddy_ref = r.dddy_ref;
        if (k == 0) {
            uint32_t s0 = pt3sm_init(&pt, &pt3sm_params_default, PT3SM_T_F_NOMINAL, &m, &r);
            uint32_t s1 = ism3_init(&ism, &ism3_params_default, ISM3_T_F_NOMINAL, &mi, &ri);
            if ((s0 & PT3SM_STATUS_FAULT_MASK) != 0u || (s1 & ISM3_STATUS_FAULT_MASK) != 0u) {
                fprintf(stderr, "init refused: status %#lx, %#lx\n", (unsigned long)s0, (unsigned long)s1);
                return 1;
            }
        }
        st_pt = pt3sm_step(&pt, &m, &r, &pt_out);
        st_ism = ism3_step(&ism, &mi, &ri, &ism_out);
        if (k % every == 0 || k == steps - 1) {
            printf("%ld %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %lu %.17g %lu\n",
                   k, t, m.p_N, m.p_P, m.v, m.y, m.a, r.y_ref, r.dy_ref, r.ddy_ref, r.dddy_ref,
                   pt_out.u, (unsigned long)st_pt, ism_out.u, (unsigned long)st_ism);
        }
    }
    return 0;
}
