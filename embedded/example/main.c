/* Example firmware: the generated hybrid core of the paper's robot in a 1 kHz loop, on a
 * Cortex-M4F without any HAL (see ../README.md).
 *
 * What a firmware engineer needs from it:
 *   - the loop body in run_case(): read the torques, step, use the pose and the mode;
 *   - slip detection in report_switches() and slip_name(): from the status of a step and
 *     the contact mode st.mode;
 *   - what one step costs (board_ticks() around wmrgen_paper_step_f) and how much stack it used.
 *
 * Everything comes from the generated headers (generated/paper/c/):
 *   wmrgen_paper_hybrid_f.h  the stepper: config, state, _init, _step, status codes, modes
 *   wmrgen_paper_f.h         the dynamics it calls
 * Units are SI.  State x (WMRGEN_PAPER_NX = 13; the layout is in wmrgen_paper_hybrid_f.h):
 *   x[0] x_c [m], x[1] y_c [m], x[2] phi [rad]   the pose of the platform
 *   x[3] theta_r, x[4] theta_l [rad]            wheel angles
 *   x[5] rho_r, x[6] rho_l, x[7] zeta [m]       slip displacements (longitudinal r, l; lateral)
 *   x[8..12]                                     their rates: xdot_c, ydot_c [m/s], phidot [rad/s],
 *                                                thetadot_r, thetadot_l [rad/s]
 * Input u (WMRGEN_PAPER_NU = 2): u[0] = T_r, u[1] = T_l, wheel torques [N m].
 *
 * The firmware runs two scenarios, 10 s each at h = 1 ms, from rest at the origin:
 *   case_III  T_r = 3, T_l = 5 N m, mu = 0.7 (the paper's Case III: the robot turns, no slip)
 *   case_II   T_r = T_l = 4 sin(t) N m, mu = 0.1 (stick-slip cycles: both wheels slide)
 * and prints, without printf (support/report.c), one line per event, in the form
 * "kind key=value ...": the pose every second ("pose"), every mode switch ("switch"),
 * and at the end the work, cost and stack figures ("end", "cost", "stack").  Numbers
 * are printed rounded for reading and, after "bits=", as the exact IEEE 754 bits for
 * machines (tests/test_embedded.py compares them with the host's stepper).
 *
 * On QEMU (make -C embedded run) the command line selects: "case=III" or "case=II"
 * (default: both), "bound=N" (cfg.max_substeps, the work bound of one step; default 64).
 *
 * Single precision (the _f API) unless built with -DWMRGEN_DOUBLE (PRECISION=double). */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "board.h"
#include "report.h"
#ifdef WMRGEN_COUNT_CALLS
#include "count_calls.h"
#endif

#ifdef WMRGEN_DOUBLE
#include "wmrgen_paper_hybrid.h"
typedef double real;
#define API(name) name
#define SIN(v) sin(v)
#else
#include "wmrgen_paper_hybrid_f.h"
typedef float real;
#define API(name) name##_f
#define SIN(v) sinf(v)
#endif

typedef API(wmrgen_paper_config) config_t;
typedef API(wmrgen_paper_state) state_t;

#define H ((real)0.001)   /* the control period: 1 kHz [s] */
#define N_STEPS 10000L     /* 10 s */
#define REPORT_EVERY 1000L /* the pose once a second */

/* ---- the robot's inputs (a stub) ------------------------------------------------------ */

enum { CASE_III = 0, CASE_II = 1, N_CASES = 2 };
static const char *const CASE_NAMES[N_CASES] = {"case_III", "case_II"};
static const real CASE_MU[N_CASES] = {(real)0.7, (real)0.1};

/* The wheel torques [N m] at time t [s].  On a robot: the motor controller's torque
 * commands (or the currents times the torque constant).  The stepper holds u constant
 * over the step, so the loop passes the torque at the step's midpoint. */
static void read_torques(int which, real t, real u[WMRGEN_PAPER_NU])
{
    if (which == CASE_III) {
        u[0] = (real)3.0; /* T_r */
        u[1] = (real)5.0; /* T_l */
    } else {
        u[0] = (real)4.0 * SIN(t);
        u[1] = u[0];
    }
}

/* ---- slip detection ---------------------------------------------------------------------- */

/* Which wheels slide: the contact mode names them.  MODE_NOSLIP: every wheel rolls
 * (the odometry of the wheel encoders is right); any other mode: at least one wheel
 * slides (SLIP: both, SLIP_R: the right one, SLIP_L: the left one), and the encoders
 * over-read the motion. */
static const char *slip_name(int mode)
{
    return mode == WMRGEN_PAPER_MODE_NOSLIP ? "none" : API(wmrgen_paper_mode_name)(mode);
}

static void put_real(real v, int decimals)
{
    rep_fixed((float)v, decimals);
}

static void put_bits(real v)
{
#ifdef WMRGEN_DOUBLE
    uint32_t w[2];
    memcpy(w, &v, sizeof w);
    rep_hex(w[1]);
    rep_hex(w[0]);
#else
    rep_bits(v);
#endif
}

/* A step that returned SWITCHED changed the contact mode (possibly more than once): its
 * switches are in st.switch_log[0 .. st.step_switches - 1] (time, from, to, and the
 * crossing value that ended the old mode, e.g. "margin_lon_r": the right wheel's
 * longitudinal friction margin reached zero).  A switch from NOSLIP is a slip onset, a
 * switch to NOSLIP is grip regained. */
static void report_switches(const state_t *st)
{
    int j;
    for (j = 0; j < st->step_switches && j < WMRGEN_PAPER_SWITCH_LOG; ++j) {
        const API(wmrgen_paper_switch) *s = &st->switch_log[j];
        rep_str("switch t=");
        put_real(s->t, 6);
        rep_str(" from=");
        rep_str(API(wmrgen_paper_mode_name)(s->from));
        rep_str(" to=");
        rep_str(API(wmrgen_paper_mode_name)(s->to));
        rep_str(" crossing=");
        rep_str(API(wmrgen_paper_crossing_label)(s->from, s->crossing));
        rep_str(s->from == WMRGEN_PAPER_MODE_NOSLIP ? " event=slip_onset"
                : s->to == WMRGEN_PAPER_MODE_NOSLIP ? " event=grip" : " event=slip_change");
        rep_str(" bits=");
        put_bits(s->t);
        rep_end();
    }
    if (st->step_switches > WMRGEN_PAPER_SWITCH_LOG) {
        rep_str("switch_log_overflow n=");
        rep_int(st->step_switches);
        rep_end();
    }
}

static void report_pose(const state_t *st, int status)
{
    rep_str("pose t=");
    put_real(st->t, 3);
    rep_str(" x=");
    put_real(st->x[0], 6);
    rep_str(" y=");
    put_real(st->x[1], 6);
    rep_str(" phi=");
    put_real(st->x[2], 6);
    rep_str(" mode=");
    rep_str(API(wmrgen_paper_mode_name)(st->mode));
    rep_str(" slip=");
    rep_str(slip_name(st->mode));
    rep_str(" status=");
    rep_str(API(wmrgen_paper_status_name)(status));
    rep_str(" bits=");
    put_bits(st->t);
    rep_str(",");
    put_bits(st->x[0]);
    rep_str(",");
    put_bits(st->x[1]);
    rep_str(",");
    put_bits(st->x[2]);
    rep_end();
}

/* ---- measurement: cost per step and stack --------------------------------------------- */

/* The cost of every step in counter ticks (saturated at 65535), for the median. */
static uint16_t cost[N_STEPS];

/* The k-th smallest of a[0..n-1] (reorders a; Hoare's selection). */
static uint16_t kth(uint16_t *a, long n, long k)
{
    long lo = 0, hi = n - 1;
    while (lo < hi) {
        const uint16_t pivot = a[(lo + hi) / 2];
        long i = lo, j = hi;
        while (i <= j) {
            while (a[i] < pivot) {
                ++i;
            }
            while (a[j] > pivot) {
                --j;
            }
            if (i <= j) {
                const uint16_t tmp = a[i];
                a[i] = a[j];
                a[j] = tmp;
                ++i;
                --j;
            }
        }
        if (k <= j) {
            hi = j;
        } else if (k >= i) {
            lo = i;
        } else {
            break;
        }
    }
    return a[k];
}

/* Stack high-water mark: the free stack below the loop is filled with a pattern before a
 * case and searched for the deepest overwritten word after it.  Everything the loop
 * calls (the step, the torque stub, the reports) is included: an upper bound on the
 * step's own stack. */
#define PAINT 0xA5C3E1F7u
extern uint32_t __stack_limit[];

static uintptr_t stack_pointer(void)
{
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

__attribute__((noinline)) static void paint_stack(uintptr_t below)
{
    uint32_t *w;
    for (w = __stack_limit; (uintptr_t)w < below; ++w) {
        *w = PAINT;
    }
}

static uint32_t stack_used(uintptr_t top)
{
    const uint32_t *w = __stack_limit;
    while ((uintptr_t)w < top && *w == PAINT) {
        ++w;
    }
    return (uint32_t)(top - (uintptr_t)w);
}

/* ---- measurement of each step (not needed on a robot) --------------------------------------- */

typedef struct {
    uint32_t ticks0;         /* counter before the step */
    long rhs0, substeps0;    /* st's work counters before the step */
#ifdef WMRGEN_COUNT_CALLS
    unsigned long calls0[CNT_N];
#endif
} before_t;

typedef struct {
    uint32_t worst;
    long worst_k, approx, rhs_max, n;
    uint64_t total;
#ifdef WMRGEN_COUNT_CALLS
    unsigned long calls_max[CNT_N];
#endif
} stats_t;

static void measure_start(before_t *b, const state_t *st)
{
    b->rhs0 = st->rhs_evaluations;
    b->substeps0 = st->substeps;
#ifdef WMRGEN_COUNT_CALLS
    memcpy(b->calls0, wm_calls, sizeof b->calls0);
#endif
    b->ticks0 = board_ticks(); /* last: as little as possible between the reading and the step */
}

/* The cost of step k, its work, and a "work" line for a step that needed more than one
 * RK4 sub-step or switched. */
static void measure_end(stats_t *s, const before_t *b, long k, const state_t *st, int status)
{
    const uint32_t c = board_elapsed(b->ticks0, board_ticks());
    const long rhs = st->rhs_evaluations - b->rhs0, substeps = st->substeps - b->substeps0;
    cost[k] = (uint16_t)(c > 65535u ? 65535u : c);
    s->total += c;
    s->n = k + 1;
    if (c > s->worst) {
        s->worst = c;
        s->worst_k = k;
    }
    if (rhs > s->rhs_max) {
        s->rhs_max = rhs;
    }
    if (status & WMRGEN_PAPER_APPROXIMATE) {
        ++s->approx;
    }
#ifdef WMRGEN_COUNT_CALLS
    for (int i = 0; i < CNT_N; ++i) {
        if (wm_calls[i] - b->calls0[i] > s->calls_max[i]) {
            s->calls_max[i] = wm_calls[i] - b->calls0[i];
        }
    }
#endif
    if (substeps > 1 || st->step_switches > 0) {
        rep_str("work k=");
        rep_int(k);
        rep_str(" substeps=");
        rep_int(substeps);
        rep_str(" rhs=");
        rep_int(rhs);
        rep_str(" switches=");
        rep_int(st->step_switches);
        rep_str(" approx=");
        rep_int((status & WMRGEN_PAPER_APPROXIMATE) ? 1 : 0);
        rep_str(" ticks=");
        rep_uint(c);
        rep_end();
    }
}

static void report_end(const state_t *st, int status, stats_t *s, uint32_t init_cost, uint32_t stack)
{
    rep_str("end status=");
    rep_str(API(wmrgen_paper_status_name)(status));
    rep_str(" t=");
    put_real(st->t, 6);
    rep_str(" steps=");
    rep_int(st->steps);
    rep_str(" switches=");
    rep_int(st->switches);
    rep_str(" rhs=");
    rep_int(st->rhs_evaluations);
    rep_str(" substeps=");
    rep_int(st->substeps);
    rep_str(" work_max=");
    rep_int(st->work_max);
    rep_str(" rhs_max=");
    rep_int(s->rhs_max);
    rep_str(" approx=");
    rep_int(s->approx);
    rep_end();

    rep_str("cost unit=ticks steps=");
    rep_int(s->n);
    rep_str(" worst=");
    rep_uint(s->worst);
    rep_str(" worst_k=");
    rep_int(s->worst_k);
    rep_str(" mean=");
    rep_uint(s->n > 0 ? (uint32_t)(s->total / (uint64_t)s->n) : 0u);
    rep_str(" median=");
    rep_uint(s->n > 0 ? kth(cost, s->n, s->n / 2) : 0u);
    rep_str(" p99=");
    rep_uint(s->n > 0 ? kth(cost, s->n, (s->n * 99) / 100) : 0u);
    rep_str(" init=");
    rep_uint(init_cost);
    rep_end();
#ifdef WMRGEN_COUNT_CALLS
    rep_str("calls per_step_max");
    for (int i = 0; i < CNT_N; ++i) {
        rep_str(" ");
        rep_str(wm_call_names[i]);
        rep_str("=");
        rep_uint((uint32_t)s->calls_max[i]);
    }
    rep_end();
#endif
    rep_str("stack used=");
    rep_uint(stack);
    rep_str(" state=");
    rep_uint((uint32_t)sizeof *st);
    rep_str(" config=");
    rep_uint((uint32_t)sizeof(config_t));
    rep_end();
}

/* ---- the loop ----------------------------------------------------------------------------- */

static int run_case(int which, int bound)
{
    config_t cfg;
    state_t st;
    real x0[WMRGEN_PAPER_NX], u[WMRGEN_PAPER_NU];
    stats_t stats;
    before_t before;
    uint32_t init_cost, t0;
    long k;
    int status, i;
    const uintptr_t top = stack_pointer() - 64u; /* what the loop's callees may use starts here */

    paint_stack(top);
    memset(&stats, 0, sizeof stats);
    stats.worst_k = -1;

    /* The model file's parameters and the stepper's defaults, then what this robot differs in. */
    API(wmrgen_paper_config_default)(&cfg);
    cfg.p[WMRGEN_PAPER_P_MU] = CASE_MU[which]; /* friction coefficient [1] */
    if (bound > 0) {
        cfg.max_substeps = bound; /* the work bound of one step (RK4 sub-steps) */
    }
    for (i = 0; i < WMRGEN_PAPER_NX; ++i) {
        x0[i] = (real)0; /* at rest at the origin */
    }
    read_torques(which, (real)0, u);
    rep_str("case name=");
    rep_str(CASE_NAMES[which]);
    rep_str(" mu=");
    put_real(cfg.p[WMRGEN_PAPER_P_MU], 3);
    rep_str(" bound=");
    rep_int(cfg.max_substeps);
    rep_str(" switches_per_step=");
    rep_int(cfg.max_switches_per_step);
    rep_str(" h=0.001 steps=");
    rep_int(N_STEPS);
    rep_end();

    t0 = board_ticks();
    status = API(wmrgen_paper_init)(&cfg, &st, x0, u); /* chooses the initial contact mode */
    init_cost = board_elapsed(t0, board_ticks());
    if (status != WMRGEN_PAPER_OK) {
        rep_str("end status=");
        rep_str(API(wmrgen_paper_status_name)(status));
        rep_str(" at=init");
        rep_end();
        return 1;
    }
    report_pose(&st, status);

    for (k = 0; k < N_STEPS; ++k) {
        /* On a robot this body runs once per 1 ms timer tick (wait for the tick, then
         * step); here the steps run back to back. */

        /* 1. the torques, at the middle of the coming step (held over the step) */
        read_torques(which, ((real)k + (real)0.5) * H, u);

        /* 2. one step of the model: at most cfg.max_substeps RK4 sub-steps (see the header) */
        measure_start(&before, &st);
        status = API(wmrgen_paper_step)(&cfg, &st, u, H);
        measure_end(&stats, &before, k, &st, status);

        /* 3. the result.  The status: OK or SWITCHED, possibly with the APPROXIMATE bit
         * (the step hit its work bound and finished with what it had: usable, a little
         * less accurate); TIPPED, NO_MODE, BAD_INPUT, SWITCH_LIMIT: the model cannot go on. */
        if ((status & WMRGEN_PAPER_STATUS_MASK) == WMRGEN_PAPER_SWITCHED) {
            report_switches(&st); /* slip onset or grip regained */
        }
        if ((status & WMRGEN_PAPER_STATUS_MASK) >= WMRGEN_PAPER_TIPPED) {
            break; /* st holds the state where it stopped */
        }
        if ((k + 1) % REPORT_EVERY == 0) {
            report_pose(&st, status); /* st.x[0..2]: the pose; st.mode: which wheels slide */
        }
    }

    report_end(&st, status, &stats, init_cost, stack_used(top));
    return (status & WMRGEN_PAPER_STATUS_MASK) <= WMRGEN_PAPER_SWITCHED ? 0 : 2;
}

/* ---- start-up: the command line (QEMU) and a counter calibration -------------------------- */

/* The value after "key=" in the command line (NULL: not given). */
static const char *value(const char *cmdline, const char *key)
{
    const size_t n = strlen(key);
    const char *p = cmdline;
    while ((p = strstr(p, key)) != NULL) {
        if ((p == cmdline || p[-1] == ' ') && p[n] == '=') {
            return p + n + 1;
        }
        p += n;
    }
    return NULL;
}

static int is_word(const char *v, const char *w)
{
    const size_t n = strlen(w);
    return v != NULL && strncmp(v, w, n) == 0 && (v[n] == ' ' || v[n] == '\0');
}

static long number(const char *v)
{
    long n = 0;
    while (v != NULL && *v >= '0' && *v <= '9') {
        n = 10 * n + (*v++ - '0');
    }
    return n;
}

int main(void)
{
    const char *cmdline, *which;
    uint32_t a, b;
    long bound;
    int rc = 0;
    board_init();
    cmdline = board_cmdline();
    which = value(cmdline, "case");
    bound = number(value(cmdline, "bound")); /* 0: the default */

    /* The counter's unit: a loop of exactly 2 * 100000 instructions (subs, bne). */
    a = board_ticks();
    __asm__ volatile("ldr r0, =100000\n1:\n\tsubs r0, #1\n\tbne 1b" ::: "r0", "cc");
    b = board_ticks();
    rep_str("calib insns=200000 ticks=");
    rep_uint(board_elapsed(a, b));
    rep_end();

    if (which == NULL || is_word(which, "all") || is_word(which, "III")) {
        rc |= run_case(CASE_III, (int)bound);
    }
    if (which == NULL || is_word(which, "all") || is_word(which, "II")) {
        rc |= run_case(CASE_II, (int)bound);
    }
    rep_str("done rc=");
    rep_int(rc);
    rep_end();
    return rc;
}
