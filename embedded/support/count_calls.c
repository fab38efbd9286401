/* See count_calls.h.  Each __wrap_f counts and calls the real f (GNU ld --wrap). */
#include "count_calls.h"

#ifdef WMRGEN_DOUBLE
#include "wmrgen_paper.h"
typedef double real;
#define W(name) __wrap_wmrgen_paper_##name
#define R(name) __real_wmrgen_paper_##name
#else
#include "wmrgen_paper_f.h"
typedef float real;
#define W(name) __wrap_wmrgen_paper_##name##_f
#define R(name) __real_wmrgen_paper_##name##_f
#endif

unsigned long wm_calls[CNT_N];
const char *const wm_call_names[CNT_N] = {"rhs", "crossing", "first_crossing", "velocity_reset", "slip_velocities",
                                          "select"};

#define RHS(mode)                                                                                    \
    int R(mode##_rhs)(const real x[13], const real u[2], const real p[12], real xdot[13]);          \
    int W(mode##_rhs)(const real x[13], const real u[2], const real p[12], real xdot[13]);          \
    int W(mode##_rhs)(const real x[13], const real u[2], const real p[12], real xdot[13])           \
    {                                                                                                \
        ++wm_calls[CNT_RHS];                                                                         \
        return R(mode##_rhs)(x, u, p, xdot);                                                         \
    }
#define CROSSING(mode, nc)                                                                           \
    int R(mode##_crossing)(const real x[13], const real u[2], const real p[12], const real h[6],     \
                           real c[nc], real f[4]);                                                   \
    int W(mode##_crossing)(const real x[13], const real u[2], const real p[12], const real h[6],     \
                           real c[nc], real f[4]);                                                   \
    int W(mode##_crossing)(const real x[13], const real u[2], const real p[12], const real h[6],     \
                           real c[nc], real f[4])                                                    \
    {                                                                                                \
        ++wm_calls[CNT_CROSSING];                                                                    \
        return R(mode##_crossing)(x, u, p, h, c, f);                                                 \
    }

RHS(slip)
RHS(noslip)
RHS(slip_r)
RHS(slip_l)
CROSSING(slip, 4)
CROSSING(noslip, 5)
CROSSING(slip_r, 4)
CROSSING(slip_l, 4)

int R(first_crossing)(const real c[5], const real armed[5], const real passage[5], const real h[6], real value[1],
                      real index[1]);
int W(first_crossing)(const real c[5], const real armed[5], const real passage[5], const real h[6], real value[1],
                      real index[1]);
int W(first_crossing)(const real c[5], const real armed[5], const real passage[5], const real h[6], real value[1],
                      real index[1])
{
    ++wm_calls[CNT_FIRST_CROSSING];
    return R(first_crossing)(c, armed, passage, h, value, index);
}

int R(velocity_reset)(const real x[13], const real sel[3], const real target[3], const real p[12], real x_new[13],
                      real impulse[3]);
int W(velocity_reset)(const real x[13], const real sel[3], const real target[3], const real p[12], real x_new[13],
                      real impulse[3]);
int W(velocity_reset)(const real x[13], const real sel[3], const real target[3], const real p[12], real x_new[13],
                      real impulse[3])
{
    ++wm_calls[CNT_RESET];
    return R(velocity_reset)(x, sel, target, p, x_new, impulse);
}

int R(slip_velocities)(const real x[13], const real p[12], real sv[3]);
int W(slip_velocities)(const real x[13], const real p[12], real sv[3]);
int W(slip_velocities)(const real x[13], const real p[12], real sv[3])
{
    ++wm_calls[CNT_SLIP_VELOCITIES];
    return R(slip_velocities)(x, p, sv);
}

int R(select)(const real x[13], const real u[2], const real p[12], const real h[6], const real f_prev[4],
              const real prev_mode[1], real mode[1], real x_new[13], real score[1]);
int W(select)(const real x[13], const real u[2], const real p[12], const real h[6], const real f_prev[4],
              const real prev_mode[1], real mode[1], real x_new[13], real score[1]);
int W(select)(const real x[13], const real u[2], const real p[12], const real h[6], const real f_prev[4],
              const real prev_mode[1], real mode[1], real x_new[13], real score[1])
{
    ++wm_calls[CNT_SELECT];
    return R(select)(x, u, p, h, f_prev, prev_mode, mode, x_new, score);
}
