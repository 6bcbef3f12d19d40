/* One controller's fuzz program and its contract checks. Included by libfuzzer.c once per controller with
 * CTL (0 pt3sm, 1 ism3), C(x) (the API's lower-case prefix) and K(x) (its macro prefix) defined. */

/* Parameters are read and written as an array of doubles: every field is a real of 64 bits. */
typedef char C(fuzz_params_are_doubles)[((sizeof(C(params)) % sizeof(double)) == 0u)
                                        && (sizeof(C(real)) == sizeof(double)) ? 1 : -1];

#define C_NPAR (sizeof(C(params)) / sizeof(double))
#define C_NX ((size_t)K(NX))
#define C_WRAPPER_FAULT (K(STATUS_FAULT_MASK) & ~K(STATUS_KERNEL_MASK)) /* NULL_ARG, PARAM_INVALID, NOT_READY */

typedef struct {
    C(state) st;
    C(params) buf[2];         /* candidates are built in the one the state does not point at */
    const C(params) *cur;     /* the parameters last accepted */
    int ready;                /* the contract's view: init has accepted the state */
    trajectory tr;
    uint32_t rng;
    unsigned steps;
} C(prog);

static double C(field)(const C(params) *p, size_t i)
{
    double v;
    memcpy(&v, (const unsigned char *)p + i * sizeof v, sizeof v);
    return v;
}

static void C(set_field)(C(params) *p, size_t i, double v)
{
    memcpy((unsigned char *)p + i * sizeof v, &v, sizeof v);
}

/* The in-use parameters (or the defaults) with n fields mutated, in the buffer the state does not use. */
static C(params) *C(candidate)(C(prog) *g, reader *r, unsigned n, int from_default)
{
    C(params) *p = (g->st.par == &g->buf[0]) ? &g->buf[1] : &g->buf[0];
    unsigned k;
    *p = from_default ? C(params_default) : *g->cur;
    for (k = 0u; k < n; ++k) {
        const size_t i = take_u8(r) % C_NPAR;
        C(set_field)(p, i, mutate(r, C(field)(p, i)));
    }
    return p;
}

static void C(check_masks)(uint32_t st, const char *call)
{
    if ((st & ~(K(STATUS_FAULT_MASK) | K(STATUS_INFO_MASK))) != 0u) {
        violation(CTL, "status-masks", "%s returned 0x%05lx, bits outside FAULT|INFO", call, (unsigned long)st);
    }
}

static void C(check_state_finite)(const C(prog) *g, uint32_t st, const char *call)
{
#if CHECK_STATE_FINITE
    double x[C_NX];
    size_t i;
    if ((st & K(STATUS_FAULT_MASK)) != 0u) {
        return;
    }
    (void)C(x_reals)(&g->st.x, x);
    for (i = 0u; i < C_NX; ++i) {
        if (!isfinite(x[i])) {
            violation(CTL, "state-finite", "%s set no FAULT bit (status 0x%05lx) but state field %u is %g",
                      call, (unsigned long)st, (unsigned)i, x[i]);
        }
    }
#else
    (void)g;
    (void)st;
    (void)call;
#endif
}

/* The x, par and ready words did not change. */
static int C(same)(const C(state) *a, const C(state) *b)
{
    return (memcmp(&a->x, &b->x, sizeof a->x) == 0) && (a->par == b->par) && (a->ready == b->ready);
}

static void C(op_init)(C(prog) *g, reader *r)
{
    const unsigned f = take_u8(r);
    const unsigned nulls = f & 7u; /* 4: NULL state, 5: NULL par, 6: NULL meas, 7: NULL ref */
    C(params) *p = C(candidate)(g, r, (f >> 3) & 3u, 1);
    const double t_F = (((f >> 5) & 3u) != 0u) ? mutate(r, K(T_F_NOMINAL)) : K(T_F_NOMINAL);
    double mv[5];
    double rv[4];
    int i;
    C(state) before;
    uint32_t pv;
    uint32_t st;
    nominal_sample(&g->tr, &g->rng, mv, rv);
    if ((f & 0x80u) != 0u) {
        for (i = 0; i < 5; ++i) {
            mv[i] = mutate(r, mv[i]);
        }
        for (i = 0; i < 4; ++i) {
            rv[i] = mutate(r, rv[i]);
        }
    }
    {
        const C(meas) m = {mv[0], mv[1], mv[2], mv[3], mv[4]};
        const C(ref) rf = {rv[0], rv[1], rv[2], rv[3]};
        pv = C(params_check)(p);
        before = g->st;
        st = C(init)((nulls == 4u) ? NULL : &g->st, (nulls == 5u) ? NULL : p, t_F, (nulls == 6u) ? NULL : &m,
                     (nulls == 7u) ? NULL : &rf);
    }
    g_count[CTL].inits++;
    C(check_masks)(st, "init");
    if (nulls >= 4u) {
        if (st != K(STATUS_NULL_ARG)) {
            violation(CTL, "null-arg", "init with NULL argument %u returned 0x%05lx", nulls, (unsigned long)st);
        }
        if (memcmp(&before.x, &g->st.x, sizeof before.x) != 0) {
            violation(CTL, "null-arg", "init with NULL argument %u changed the state", nulls);
        }
        if (nulls != 4u) {
            g->ready = 0; /* init's header: a wrapper fault leaves the state not ready */
        }
        return;
    }
    if ((pv != 0u) != ((st & K(STATUS_PARAM_INVALID)) != 0u)) {
        violation(CTL, "params-verdict", "init returned 0x%05lx, params_check 0x%05lx", (unsigned long)st,
                  (unsigned long)pv);
    }
    if ((st & C_WRAPPER_FAULT) != 0u) {
        if (memcmp(&before.x, &g->st.x, sizeof before.x) != 0) {
            violation(CTL, "init-rejected", "a rejected init (0x%05lx) changed the state", (unsigned long)st);
        }
        g->ready = 0;
        return;
    }
    g_count[CTL].inits_ok++;
    g->ready = 1;
    g->cur = p;
    C(check_state_finite)(g, st, "init");
}

/* One step; nulls: bit 0 NULL meas, 1 NULL ref, 2 NULL out, 3 NULL state. */
static void C(do_step)(C(prog) *g, const double mv[5], const double rv[4], unsigned nulls)
{
    const C(meas) m = {mv[0], mv[1], mv[2], mv[3], mv[4]};
    const C(ref) rf = {rv[0], rv[1], rv[2], rv[3]};
    C(output) o;
    C(state) before = g->st;
    uint32_t st;
    memset(&o, 0xff, sizeof o); /* NaN everywhere: a field the step should write and did not shows */
    st = C(step)(((nulls & 8u) != 0u) ? NULL : &g->st, ((nulls & 1u) != 0u) ? NULL : &m,
                 ((nulls & 2u) != 0u) ? NULL : &rf, ((nulls & 4u) != 0u) ? NULL : &o);
    g->steps++;
    g->tr.t += K(TS);
    g_count[CTL].steps++;
    C(check_masks)(st, "step");
    if ((st & K(STATUS_FAULT_MASK)) != 0u) {
        g_count[CTL].fault++;
    }
    if ((nulls & 4u) != 0u) {
        if ((st != K(STATUS_NULL_ARG)) || !C(same)(&before, &g->st)) {
            violation(CTL, "null-arg", "step with NULL out returned 0x%05lx or changed the state", (unsigned long)st);
        }
        return;
    }
    if (o.status != st) {
        violation(CTL, "status-masks", "out.status 0x%05lx != returned 0x%05lx", (unsigned long)o.status,
                  (unsigned long)st);
    }
#if FUZZ_SELFTEST
    if (!(o.u <= -K(U_MAX) - 1.0)) { /* deliberately impossible: the harness must report it */
        violation(CTL, "selftest", "u = %g is not <= -U_MAX - 1", o.u);
    }
#else
    if (!(isfinite(o.u) && (fabs(o.u) <= K(U_MAX)))) {
        violation(CTL, "u-bounded", "u = %g (status 0x%05lx)", o.u, (unsigned long)st);
    }
#endif
    if (((st & K(STATUS_FAULT_MASK)) != 0u) && (o.u != 0.0)) {
        violation(CTL, "fault-zero", "status 0x%05lx has a FAULT bit but u = %g", (unsigned long)st, o.u);
    }
    if ((nulls & 8u) != 0u) {
        if ((st != K(STATUS_NULL_ARG)) || !C(same)(&before, &g->st)) {
            violation(CTL, "null-arg", "step with NULL state returned 0x%05lx", (unsigned long)st);
        }
        return;
    }
    if (!g->ready) {
        if ((st != K(STATUS_NOT_READY)) || (o.u != 0.0) || !C(same)(&before, &g->st)) {
            violation(CTL, "not-ready", "step on a state init has not accepted: 0x%05lx, u = %g", (unsigned long)st,
                      o.u);
        }
        return;
    }
    if ((st & K(STATUS_NOT_READY)) != 0u) {
        violation(CTL, "not-ready", "step on an accepted state returned NOT_READY (0x%05lx)", (unsigned long)st);
    }
    if ((g->st.par != before.par) || (g->st.ready != before.ready)) {
        violation(CTL, "step-only-x", "step changed the parameter pointer or the ready word");
    }
    /* A missing sample is served by the fallback; or, when the fallback's own update overflows (a state that was
     * already diverging: ism3 advances delta in the fallback), by the finite-state guard: 0 V, state kept. */
    if (((nulls & 3u) != 0u) && (((st & K(STATUS_NULL_ARG)) == 0u)
                                 || ((st & (K(STATUS_FALLBACK) | K(STATUS_NONFINITE))) == 0u))) {
        violation(CTL, "null-arg", "step with a NULL meas/ref returned 0x%05lx: not a missing sample",
                  (unsigned long)st);
    }
    if ((st & K(STATUS_FAULT_MASK)) == 0u) {
        g_count[CTL].law++;
    }
    C(check_state_finite)(g, st, "step");
}

/* A burst of steps along the nominal trajectory, with rare glitches drawn from a seed. */
static void C(op_burst)(C(prog) *g, reader *r, int long_burst)
{
    unsigned n = 1u + take_u8(r);
    const unsigned gl = take_u8(r);
    unsigned hi;
    unsigned k;
    if (long_burst) {
        n *= 16u;
    }
    g->tr.amp = 0.072 * (double)take_u8(r) / 255.0;
    g->tr.omega = 0.1 * pow(2.0, (double)take_u8(r) / 32.0);     /* 0.1 .. 25 rad/s */
    g->tr.err = 1e-6 * pow(2.0, (double)take_u8(r) / 16.0);      /* 1 um .. 65 mm */
    g->tr.dp = 10.0 * pow(2.0, (double)take_u8(r) / 16.0);       /* 10 Pa .. 650 kPa */
    g->tr.p0 = 1.5e5 + 5e5 * (double)take_u8(r) / 255.0;
    hi = take_u8(r); /* two statements: the order of two reads in one expression is unspecified */
    g->rng ^= (uint32_t)((hi << 8) | take_u8(r)) * 2654435761u;
    if (g->rng == 0u) {
        g->rng = 1u;
    }
    for (k = 0u; (k < n) && (g->steps < MAX_STEPS); ++k) {
        double mv[5];
        double rv[4];
        nominal_sample(&g->tr, &g->rng, mv, rv);
        if ((rng_next(&g->rng) & 1023u) < gl) {
            const unsigned i = rng_next(&g->rng) % 9u;
            if (i < 5u) {
                mv[i] = glitch(&g->rng, mv[i]);
            } else {
                rv[i - 5u] = glitch(&g->rng, rv[i - 5u]);
            }
        }
        C(do_step)(g, mv, rv, 0u);
    }
}

/* One step with the sample's fields chosen by a mask mutated from the bytes. */
static void C(op_fuzzed_step)(C(prog) *g, reader *r)
{
    const unsigned lo = take_u8(r);
    const unsigned mask = lo | (take_u8(r) << 8);
    double mv[5];
    double rv[4];
    unsigned i;
    nominal_sample(&g->tr, &g->rng, mv, rv);
    for (i = 0u; i < 9u; ++i) {
        if ((mask & (1u << i)) != 0u) {
            if (i < 5u) {
                mv[i] = mutate(r, mv[i]);
            } else {
                rv[i - 5u] = mutate(r, rv[i - 5u]);
            }
        }
    }
    C(do_step)(g, mv, rv, 0u);
}

static void C(op_null_step)(C(prog) *g, reader *r)
{
    const unsigned nulls = 1u + take_u8(r) % 15u;
    double mv[5];
    double rv[4];
    nominal_sample(&g->tr, &g->rng, mv, rv);
    C(do_step)(g, mv, rv, nulls);
}

static void C(op_set_params)(C(prog) *g, reader *r, int to_default)
{
    const unsigned f = take_u8(r);
    const unsigned nulls = (f >> 3) & 7u; /* 6: NULL state, 7: NULL par */
    const C(params) *p = to_default ? &C(params_default) : C(candidate)(g, r, 1u + (f & 3u), (f & 4u) != 0u);
    const uint32_t pv = C(params_check)(p);
    C(state) before = g->st;
    uint32_t st = C(set_params)((nulls == 6u) ? NULL : &g->st, (nulls == 7u) ? NULL : p);
    g_count[CTL].sets++;
    C(check_masks)(st, "set_params");
    if (nulls >= 6u) {
        if ((st != K(STATUS_NULL_ARG)) || !C(same)(&before, &g->st)) {
            violation(CTL, "null-arg", "set_params with a NULL argument returned 0x%05lx or changed the state",
                      (unsigned long)st);
        }
        return;
    }
    if (st != pv) {
        violation(CTL, "params-verdict", "set_params returned 0x%05lx, params_check 0x%05lx", (unsigned long)st,
                  (unsigned long)pv);
    }
    if (st != 0u) {
        if (!C(same)(&before, &g->st)) {
            violation(CTL, "set-params-rejected", "a rejected set_params (0x%05lx) changed the state",
                      (unsigned long)st);
        }
        return;
    }
    if ((g->st.par != p) || (memcmp(&before.x, &g->st.x, sizeof before.x) != 0) || (g->st.ready != before.ready)) {
        violation(CTL, "set-params-accepted", "an accepted set_params did not just switch the parameters");
    }
    g_count[CTL].sets_ok++;
    g->cur = p;
}

/* A state init has not seen: memory filled with a pattern (never the ready word). */
static void C(op_uninit)(C(prog) *g, reader *r)
{
    memset(&g->st, (int)take_u8(r), sizeof g->st);
    if (g->st.ready == K(READY)) {
        g->st.ready = 0u;
    }
    g->ready = 0;
}

static void C(program)(reader *r)
{
    C(prog) g;
    memset(&g, 0, sizeof g); /* a zeroed state (static storage) is not ready */
    g.cur = &C(params_default);
    trajectory_default(&g.tr);
    g.rng = 0x9e3779b9u;
    C(op_init)(&g, r);
    while ((r->n > 0u) && (g.steps < MAX_STEPS)) {
        const unsigned op = take_u8(r) & 15u;
        if (op < 6u) {
            C(op_burst)(&g, r, 0);
        } else if (op < 8u) {
            C(op_burst)(&g, r, 1);
        } else if (op < 10u) {
            C(op_fuzzed_step)(&g, r);
        } else if (op == 10u) {
            C(op_null_step)(&g, r);
        } else if (op < 13u) {
            C(op_set_params)(&g, r, 0);
        } else if (op == 13u) {
            C(op_init)(&g, r);
        } else if (op == 14u) {
            C(op_uninit)(&g, r);
        } else {
            C(op_set_params)(&g, r, 1);
        }
    }
}

#undef C_NPAR
#undef C_NX
#undef C_WRAPPER_FAULT
