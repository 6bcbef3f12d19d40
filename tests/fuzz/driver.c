/* Fuzz driver: replays records from stdin through the C controllers.
 * Record in (11 doubles): op, t_F_or_t, meas[5], ref[4]; op = 0 init, 1 step,
 * 2 set the time counter x[T] = t_F_or_t; +10 selects the reference [18] controller.
 * Record out (2 + NX doubles): u, status, x[0..NX-1]. */
#include <stdio.h>
#include "pt3sm.h"
#include "ism3.h"

#define NREC 11

int main(void) {
    double in[NREC];
    pt3sm_state sp;
    ism3_state si;
    pt3sm_output op;
    ism3_output oi;
    while (fread(in, sizeof(double), NREC, stdin) == NREC) {
        int code = (int)in[0];
        int ism = code >= 10;
        int cmd = code % 10;
        double out[2 + PT3SM_NX];
        int i;
        uint32_t st = 0;
        if (!ism) {
            pt3sm_meas m = {in[2], in[3], in[4], in[5], in[6]};
            pt3sm_ref r = {in[7], in[8], in[9], in[10]};
            if (cmd == 0) { st = pt3sm_init(&sp, in[1], &m, &r); op.u = 0.0; }
            else if (cmd == 1) { st = pt3sm_step(&sp, &m, &r, &op); }
            else { sp.x[PT3SM_X_K] = in[1]; op.u = 0.0; }
            out[0] = op.u;
            for (i = 0; i < PT3SM_NX; i++) out[2 + i] = sp.x[i];
        } else {
            ism3_meas m = {in[2], in[3], in[4], in[5], in[6]};
            ism3_ref r = {in[7], in[8], in[9], in[10]};
            if (cmd == 0) { st = ism3_init(&si, in[1], &m, &r); oi.u = 0.0; }
            else if (cmd == 1) { st = ism3_step(&si, &m, &r, &oi); }
            else { si.x[ISM3_X_K] = in[1]; oi.u = 0.0; }
            out[0] = oi.u;
            for (i = 0; i < ISM3_NX; i++) out[2 + i] = si.x[i];
        }
        out[1] = (double)st;
        if (fwrite(out, sizeof(double), 2 + PT3SM_NX, stdout) != 2 + PT3SM_NX) return 1;
    }
    return 0;
}
