/* Timing harness of benchmarks/bench_structured.py: a mode's closed-form right-hand side
 * (generated per mode) against the structured form (the model's kernel + the runtime's
 * wm_mode_eval; the kernel in two stages and the mode prepared once for the parameters
 * (kernel_prepare, wm_mode_prepare), as a structured core does; the closed forms from the
 * generated C of bench_structured's --baseline commit), on the same states.  Compiled by the script with
 *   -DPREFIX=wmrgen_<model> -DHEADER="wmrgen_<model>.h" -DMODE=<mode> -DHAS_CASTOR=0|1
 *   -DNK_*=sizes, -DN_HELD, -DHELD=..., -DN_SLIDING, -DSLIDING=..., -DN_CASTORS, -DCASTORS=...,
 *   -DKC_OUTS=... (the outputs of kernel_constants, named as the arrays below), -D'K_OUTS(xd)=...'
 *   (those of the kernel, xdot_free written into xd), -DB_FREE_CONST=0|1, -DA_FREE_CONST=0|1
 *   (whether b_free, a_free are among the constants: the model's derivation decides)
 * Prints "closed <ns per call>", "structured <ns per call>" and "kernel <ns per call>" (the kernel
 * alone; best of REPEATS).  With arguments "closed|structured|kernel|all N" it runs that loop (or
 * the three) once, N calls, and prints nothing (for callgrind). */

#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include HEADER
#include "wm_structured.h"

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define RHS CAT(CAT(CAT(PREFIX, _), MODE), _rhs)
#define KERNEL CAT(PREFIX, _kernel_eval)
#define KERNEL_PREPARE CAT(PREFIX, _kernel_prepare)
#define KERNEL_CONSTANTS CAT(PREFIX, _kernel_constants)

#define NPOINTS 64
#define CALLS 20000
#define REPEATS 7

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    static double x[NPOINTS][NK_NX], u[NPOINTS][NK_NU], p[NK_NP], xdot[NK_NX];
    static const double p_default[NK_NP] = {P_DEFAULT};
    static double w[NK_NR], dir2[2 * NK_NW], dir1[NK_NW], dir_castor[2 * NK_NCASTOR + 1], b_free[NK_NEQ],
        a_free[NK_NR], xdot_free[NK_NX], delassus[NK_NR * NK_NR], R_eff[NK_NEQ * NK_NR], X_A[NK_NF * NK_NR],
        W[NK_NC * NK_NEQ], power_torque[1];
    static double work[WM_WORK_SIZE(NK_NEQ, NK_NR, NK_NC)], data[WM_MODE_DATA_SIZE(NK_NEQ, NK_NR, NK_NC)];
    static double kc[NK_KC];
    static int iwork[WM_IWORK_SIZE(NK_NEQ, NK_NR)], idata[WM_MODE_IDATA_SIZE(NK_NEQ, NK_NR, NK_NC)];
    static const int held[] = {HELD}, sliding[] = {SLIDING}, castors[] = {CASTORS};
    static const int force_states[] = {FORCE_STATES};
    const wm_sizes sz = {NK_NEQ, NK_NR, NK_NC, NK_NX, NK_NF, force_states};
    const wm_mode_rows mode = {N_HELD, held, N_SLIDING, sliding, N_CASTORS, castors};
    /* the kernel writes xdot_free into xdot, which wm_mode_eval completes in place */
    const wm_kernel_constants kcon = {delassus, R_eff, W, B_FREE_CONST ? b_free : 0, A_FREE_CONST ? a_free : 0};
    const wm_kernel_out k = {w, dir2, dir1, HAS_CASTOR ? dir_castor : 0, B_FREE_CONST ? 0 : b_free,
                             A_FREE_CONST ? 0 : a_free, xdot, X_A};
    double best_closed = 1e30, best_structured = 1e30, best_kernel = 1e30, sink = 0;
    unsigned seed = 12345u;
    int i, j, r, c, only = -1, calls = CALLS, repeats = REPEATS;

    if (argc == 3) {
        only = strcmp(argv[1], "closed") == 0 ? 0 : strcmp(argv[1], "structured") == 0 ? 1 :
               strcmp(argv[1], "kernel") == 0 ? 2 : 3; /* 3: all three */
        calls = atoi(argv[2]);
        repeats = 1;
    }
    for (i = 0; i < NK_NP; ++i)
        p[i] = p_default[i];
    KERNEL_PREPARE(p, kc); /* once per parameter set */
    KERNEL_CONSTANTS(p, KC_OUTS);
    if (wm_mode_prepare(&sz, &kcon, &mode, data, idata, work, iwork) != 0) /* once per mode and parameter set */
        return 1;
    for (i = 0; i < NPOINTS; ++i) {
        for (j = 0; j < NK_NX; ++j) {
            seed = seed * 1103515245u + 12345u;
            x[i][j] = (double)((seed >> 8) % 2001u) / 1000.0 - 1.0;
        }
        for (j = 0; j < NK_NU; ++j)
            u[i][j] = 2.0 + 0.5 * (double)j;
    }
    for (r = 0; r < repeats; ++r) {
        double t0 = now();
        for (c = 0; c < (only < 0 || only == 0 || only == 3 ? calls : 0); ++c) {
            RHS(x[c % NPOINTS], u[c % NPOINTS], p, xdot);
            sink += xdot[NK_NX - 1];
        }
        double t1 = now();
        for (c = 0; c < (only < 0 || only == 1 || only == 3 ? calls : 0); ++c) {
            KERNEL(x[c % NPOINTS], u[c % NPOINTS], kc, K_OUTS(xdot));
            wm_mode_eval(&sz, &k, data, idata, xdot, 0, 0, 0, work, iwork);
            sink += xdot[NK_NX - 1];
        }
        double t2 = now();
        for (c = 0; c < (only < 0 || only == 2 || only == 3 ? calls : 0); ++c) {
            KERNEL(x[c % NPOINTS], u[c % NPOINTS], kc, K_OUTS(xdot_free));
            sink += xdot_free[NK_NX - 1];
        }
        double t3 = now();
        if ((t3 - t2) < best_kernel)
            best_kernel = t3 - t2;
        if ((t1 - t0) < best_closed)
            best_closed = t1 - t0;
        if ((t2 - t1) < best_structured)
            best_structured = t2 - t1;
    }
    if (only >= 0)
        return sink == 12345.678 ? 2 : 0; /* (the sink keeps the loops) */
    printf("closed %.2f\nstructured %.2f\nkernel %.2f\nsink %g\n", 1e9 * best_closed / CALLS,
           1e9 * best_structured / CALLS, 1e9 * best_kernel / CALLS, sink);
    return 0;
}
