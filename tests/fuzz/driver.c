/* Fuzz driver: replays records from stdin through the C controllers.
 * Record in (11 doubles): op, t_F_or_t, meas[5], ref[4]; op = 0 init (default parameters),
 * 1 step, 2 set the sample counter x.k = t_F_or_t, 3 step with a NULL meas, 4 step with a
 * NULL ref; +10 selects the reference [18] controller.
 * Record out (2 + NX doubles): u, status, the state x (NX doubles, STATE_NAMES order). */
#include <stdio.h>
#include <string.h>
#include "pt3sm.h"
#include "ism3.h"

#define NREC 11
#define NX ((int)(sizeof(pt3sm_x) / sizeof(double)))

int main(void) {
    double in[NREC];
    pt3sm_state sp;
    ism3_state si;
    pt3sm_output op;
    ism3_output oi;
    if (sizeof(pt3sm_x) != sizeof(ism3_x)) return 2;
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
            else { sp.x.k = in[1]; op.u = 0.0; }
            out[0] = op.u;
            memcpy(&out[2], &sp.x, sizeof sp.x);
        } else {
            ism3_meas m = {in[2], in[3], in[4], in[5], in[6]};
            ism3_ref r = {in[7], in[8], in[9], in[10]};
            if (cmd == 0) { st = ism3_init(&si, &ism3_params_default, in[1], &m, &r); oi.u = 0.0; }
            else if (cmd == 1) { st = ism3_step(&si, &m, &r, &oi); }
            else if (cmd == 3) { st = ism3_step(&si, NULL, &r, &oi); }
            else if (cmd == 4) { st = ism3_step(&si, &m, NULL, &oi); }
            else { si.x.k = in[1]; oi.u = 0.0; }
            out[0] = oi.u;
            memcpy(&out[2], &si.x, sizeof si.x);
        }
        out[1] = (double)st;
        if (fwrite(out, sizeof(double), 2 + NX, stdout) != (size_t)(2 + NX)) return 1;
    }
    return 0;
}
