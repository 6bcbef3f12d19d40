/* Fuzz driver: replays records from stdin through the C controllers.
 * Record in (11 doubles): op, t_F_or_t, meas[5], ref[4]; op = 0 init (default parameters),
 * 1 step, 2 set the sample counter x.k = t_F_or_t (a whole number in uint32_t), 3 step with a
 * NULL meas, 4 step with a NULL ref; +10 selects the reference [18] controller.
 * Record out (2 + NX doubles): u, status, the state x (P_x_reals: NX doubles, STATE_NAMES order). */
#include <stdio.h>
#include <string.h>
#include "pt3sm.h"
#include "ism3.h"

#define NREC 11
#define NX ((int)PT3SM_NX)

/* The counter value of op 2: the record's whole number, or 0 outside uint32_t (NaN too). */
static uint32_t counter(double v) { return (v >= 0.0 && v < 4294967296.0) ? (uint32_t)v : 0u; }

int main(void) {
    double in[NREC];
    pt3sm_state sp;
    ism3_state si;
    pt3sm_output op;
    ism3_output oi;
    if (PT3SM_NX != ISM3_NX) return 2;
    memset(&sp, 0, sizeof sp);
    memset(&si, 0, sizeof si);
    while (fread(in, sizeof(double), NREC, stdin) == NREC) {
        int code = (int)in[0];
        int ism = code >= 10;
        int cmd = code % 10;
        double out[2 + NX];
        uint32_t st = 0;
        if (!ism) {
            pt3sm_meas m = {in[2], in[3], in[4], in[5], in[6]};
            pt3sm_ref r = {in[7], in[8], in[9], in[10]};
            if (cmd == 0) { st = pt3sm_init(&sp, &pt3sm_params_default, in[1], &m, &r); op.u = 0.0; }
            else if (cmd == 1) { st = pt3sm_step(&sp, &m, &r, &op); }
            else if (cmd == 3) { st = pt3sm_step(&sp, NULL, &r, &op); }
            else if (cmd == 4) { st = pt3sm_step(&sp, &m, NULL, &op); }
            else { sp.x.k = counter(in[1]); op.u = 0.0; }
            out[0] = op.u;
            (void)pt3sm_x_reals(&sp.x, &out[2]);
        } else {
            ism3_meas m = {in[2], in[3], in[4], in[5], in[6]};
            ism3_ref r = {in[7], in[8], in[9], in[10]};
            if (cmd == 0) { st = ism3_init(&si, &ism3_params_default, in[1], &m, &r); oi.u = 0.0; }
            else if (cmd == 1) { st = ism3_step(&si, &m, &r, &oi); }
            else if (cmd == 3) { st = ism3_step(&si, NULL, &r, &oi); }
            else if (cmd == 4) { st = ism3_step(&si, &m, NULL, &oi); }
            else { si.x.k = counter(in[1]); oi.u = 0.0; }
            out[0] = oi.u;
            (void)ism3_x_reals(&si.x, &out[2]);
        }
        out[1] = (double)st;
        if (fwrite(out, sizeof(double), 2 + NX, stdout) != (size_t)(2 + NX)) return 1;
    }
    return 0;
}
