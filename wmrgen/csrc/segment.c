/* segment.c - one hybrid-simulation segment of wmrgen in C (C99, no heap).
 *
 * Integrates one contact mode of a model with the Dormand-Prince 8(5,3) pair
 * (DOP853, Hairer, Norsett & Wanner; coefficients and step-size control as in
 * scipy.integrate.solve_ivp's DOP853) with its 7th-order dense output:
 *
 *   xdot = <mode>_rhs(x, u(t), p) + gamma (P(x) - x)      (13 states)
 *   Wdot = <mode>_outputs(x, u(t), p).power               (2 work integrals)
 *
 * P is the mass-metric projection of velocity_reset onto the mode's rolling rows
 * (slip targets 0); the work integrals take no part in the error norm.  With
 * opts[5] (split) set, the correction is applied after every accepted step as the
 * exact flow of its linear decay, x += (1 - exp(-gamma h)) (P(x) - x), instead of
 * in the right-hand side: in the right-hand side an explicit method needs ~8x more
 * steps (gamma amplifies the O(h^2) excursions of the stages off the constraint
 * manifold into the error estimate), while P(x) - x is rounding-level on the
 * numerical solution, so the two differ by far less than the tolerances.  The torque
 * law is parametric: T_i = offset_i + amplitude_i sin(omega t + phase_i).
 *
 * Samples (state, guards and the recorded fields) are written on a caller-given
 * output grid; the segment stops at the first zero crossing of a checked guard
 * (exit guards with their offsets, tip guards), located on the dense output by
 * the Illinois method to event_tol seconds, as wmrgen/hybrid.py's _locate does.
 *
 * This file is not compiled on its own: wmrgen/cbackend.py writes a glue file
 * that includes the generated header of a model, defines the macros and the
 * mode table below, and then includes this file.  The glue must define:
 *
 *   WM_NX, WM_NP          states, parameters
 *   WM_NR                 length of a record row (the recorded fields, in
 *                         RECORD_FIELDS order, kinetic energy included)
 *   WM_REC_POWER          index in the record of P_torque (P_friction follows)
 *   WM_REC_KE             index in the record of the kinetic energy
 *   WM_MAXG               largest number of guards of a mode
 *   WM_NMODES             number of modes
 *   static const wm_mode wm_modes[WM_NMODES]
 *   static int wm_energy(const double *x, const double *p, double *ke)
 *   static int wm_reset(const double *x, const double *select, const double *target,
 *                       const double *p, double *x_new)
 * with wm_mode and its function types as declared in the glue before this file
 * (see WM_GLUE_TYPES in cbackend.py).
 */
#include <math.h>
#include <string.h>

#define WM_N (WM_NX + 2)     /* states + the two work integrals */
#define WM_MAXCHK 16         /* checked guards per mode, at most */
#define WM_STAGES 12
#define WM_STAGES_EXT 16

/* status codes */
#define WM_DONE 0
#define WM_EVENT 1
#define WM_ERR_SMALL_STEP (-1)
#define WM_ERR_MAX_STEPS (-2)
#define WM_ERR_NONFINITE (-3)
#define WM_ERR_ARGS (-4)
#define WM_ERR_EVAL (-5)

static const double DP_A[16][16] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.05260015195876773, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.0197250569845379, 0.0591751709536137, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.02958758547680685, 0.0, 0.08876275643042054, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328, -0.015319437748624402, 0.008273789163814023, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671, 20.154067550477894, -43.48988418106996, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193, 15.279233632882423, -33.28821096898486, -0.020331201708508627, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927, -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188, 27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303, 0.6433927460157636, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034, 0.04471061572777259, 0.0, 0.0, 0.0, 0.0},
    {0.056167502283047954, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25350021021662483, -0.2462390374708025, -0.12419142326381637, 0.15329179827876568, 0.00820105229563469, 0.007567897660545699, -0.008298, 0.0, 0.0, 0.0},
    {0.03183464816350214, 0.0, 0.0, 0.0, 0.0, 0.028300909672366776, 0.053541988307438566, -0.05492374857139099, 0.0, 0.0, -0.00010834732869724932, 0.0003825710908356584, -0.00034046500868740456, 0.1413124436746325, 0.0, 0.0},
    {-0.42889630158379194, 0.0, 0.0, 0.0, 0.0, -4.697621415361164, 7.683421196062599, 4.06898981839711, 0.3567271874552811, 0.0, 0.0, 0.0, -0.0013990241651590145, 2.9475147891527724, -9.15095847217987, 0.0}
};
static const double DP_B[12] = {0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034, 0.04471061572777259};
static const double DP_C[16] = {0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726, 0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6, 0.8571428571428571, 1.0, 1.0, 0.1, 0.2, 0.7777777777777778};
static const double DP_E3[13] = {-0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034, 0.02265179219836082, 0.0};
static const double DP_E5[13] = {0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502, 1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571, -0.022355307863886294, 0.0};
static const double DP_D[4][16] = {
    {-8.428938276109013, 0.0, 0.0, 0.0, 0.0, 0.5667149535193777, -3.0689499459498917, 2.38466765651207, 2.117034582445028, -0.871391583777973, 2.2404374302607883, 0.6315787787694688, -0.08899033645133331, 18.148505520854727, -9.194632392478356, -4.436036387594894},
    {10.427508642579134, 0.0, 0.0, 0.0, 0.0, 242.28349177525817, 165.20045171727028, -374.5467547226902, -22.113666853125306, 7.733432668472264, -30.674084731089398, -9.332130526430229, 15.697238121770845, -31.139403219565178, -9.35292435884448, 35.81684148639408},
    {19.985053242002433, 0.0, 0.0, 0.0, 0.0, -387.0373087493518, -189.17813819516758, 527.8081592054236, -11.57390253995963, 6.8812326946963, -1.0006050966910838, 0.7777137798053443, -2.778205752353508, -60.19669523126412, 84.32040550667716, 11.99229113618279},
    {-25.69393346270375, 0.0, 0.0, 0.0, 0.0, -154.18974869023643, -231.5293791760455, 357.6391179106141, 93.40532418362432, -37.45832313645163, 104.0996495089623, 29.8402934266605, -43.53345659001114, 96.32455395918828, -39.17726167561544, -149.72683625798564}
};

typedef struct {
    const wm_mode *m;
    const double *p;
    double law[7];          /* offset_r, offset_l, amplitude_r, amplitude_l, omega, phase_r, phase_l */
    double gamma;           /* drift-correction rate; 0 disables it */
    double select[3];       /* rolling rows of the mode (1) */
    int drift;              /* gamma (P(x) - x) in the right-hand side */
    int split;              /* ... or as a relaxation x += (1 - exp(-gamma h)) (P(x) - x) after each step */
    int nchk;
    int chk[WM_MAXCHK];     /* indices of the checked guards: exit guards, then tip guards */
    double off[WM_MAXCHK];  /* offsets subtracted from them */
    int tip[WM_MAXCHK];     /* 1 for a tip guard */
    long nfev;
    int fail;               /* a generated function returned non-zero */
} wm_ctx;

static void wm_torque(const wm_ctx *c, double t, double u[2])
{
    int i;
    for (i = 0; i < 2; ++i) {
        u[i] = c->law[i];
        if (c->law[2 + i] != 0.0)
            u[i] += c->law[2 + i] * sin(c->law[4] * t + c->law[5 + i]);
    }
}

/* dy = f(t, y); also the mode's guards g and record row r (kinetic energy excluded) */
static void wm_rhs(wm_ctx *c, double t, const double *y, double *dy, double *g, double *r)
{
    double u[2], xn[WM_NX];
    static const double zero[3] = {0.0, 0.0, 0.0};
    int i;
    wm_torque(c, t, u);
    if (c->m->rhs(y, u, c->p, dy) != 0 || c->m->outputs(y, u, c->p, g, r) != 0)
        c->fail = 1;
    dy[WM_NX] = r[WM_REC_POWER];
    dy[WM_NX + 1] = r[WM_REC_POWER + 1];
    if (c->drift) {
        if (wm_reset(y, c->select, zero, c->p, xn) != 0)
            c->fail = 1;
        for (i = 0; i < WM_NX; ++i)
            dy[i] = dy[i] + c->gamma * (xn[i] - y[i]);
    }
    c->nfev++;
}

/* guards and the full record row at (t, y): v = [guards (ng), record (WM_NR)] */
static int wm_record_row(wm_ctx *c, double t, const double *y, double *v)
{
    double u[2];
    int ng = c->m->ng;
    wm_torque(c, t, u);
    if (c->m->outputs(y, u, c->p, v, v + ng) != 0)
        return WM_ERR_EVAL;
    if (wm_energy(y, c->p, v + ng + WM_REC_KE) != 0)
        return WM_ERR_EVAL;
    return 0;
}

/* smallest checked guard value (minus its offset) and its position in chk */
static double wm_phi(const wm_ctx *c, const double *g, int *which)
{
    double best = INFINITY;
    int j, w = -1;
    for (j = 0; j < c->nchk; ++j) {
        double v = g[c->chk[j]] - c->off[j];
        if (w < 0 || v < best) {
            best = v;
            w = j;
        }
    }
    if (which)
        *which = w;
    return best;
}

static int wm_finite(const double *y, int n)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(y[i]))
            return 0;
    return 1;
}

/* RMS norm over the 13 states (the work integrals are not error-controlled) */
static double wm_norm(const double *v, const double *scale)
{
    double s = 0.0;
    int i;
    for (i = 0; i < WM_NX; ++i) {
        double q = v[i] / scale[i];
        s += q * q;
    }
    return sqrt(s / WM_NX);
}

/* one step of the integrator state: the stages and the dense-output polynomial */
typedef struct {
    double K[WM_STAGES_EXT][WM_N];
    double F[7][WM_N];
    double t_old, h, y_old[WM_N];
    int dense_ready;
} wm_step;

static void wm_dense_prepare(wm_ctx *c, wm_step *s, const double *y_new)
{
    double ytmp[WM_N], g[WM_MAXG], r[WM_NR];
    int st, j, i;
    const double h = s->h;
    for (st = WM_STAGES + 1; st < WM_STAGES_EXT; ++st) {
        for (i = 0; i < WM_N; ++i) {
            double acc = 0.0;
            for (j = 0; j < st; ++j)
                if (DP_A[st][j] != 0.0)
                    acc += DP_A[st][j] * s->K[j][i];
            ytmp[i] = s->y_old[i] + h * acc;
        }
        wm_rhs(c, s->t_old + DP_C[st] * h, ytmp, s->K[st], g, r);
    }
    for (i = 0; i < WM_N; ++i) {
        double dy = y_new[i] - s->y_old[i];
        s->F[0][i] = dy;
        s->F[1][i] = h * s->K[0][i] - dy;
        s->F[2][i] = 2.0 * dy - h * (s->K[WM_STAGES][i] + s->K[0][i]);
    }
    for (j = 0; j < 4; ++j)
        for (i = 0; i < WM_N; ++i) {
            double acc = 0.0;
            for (st = 0; st < WM_STAGES_EXT; ++st)
                if (DP_D[j][st] != 0.0)
                    acc += DP_D[j][st] * s->K[st][i];
            s->F[3 + j][i] = h * acc;
        }
    s->dense_ready = 1;
}

static void wm_dense_eval(const wm_step *s, double t, double *y)
{
    const double x = (t - s->t_old) / s->h;
    int i, k;
    for (i = 0; i < WM_N; ++i) {
        double v = 0.0;
        for (k = 0; k < 7; ++k) {
            v += s->F[6 - k][i];
            v *= (k % 2 == 0) ? x : 1.0 - x;
        }
        y[i] = v + s->y_old[i];
    }
}

/* guard function on the dense output */
static double wm_phi_at(wm_ctx *c, const wm_step *s, double t, double *y, double *v, int *which, int *err)
{
    wm_dense_eval(s, t, y);
    if (wm_record_row(c, t, y, v) != 0) {
        *err = 1;
        return -INFINITY;
    }
    return wm_phi(c, v, which);
}

/* Illinois (modified regula falsi) on the smallest checked guard in [lo, hi],
 * phi(lo) >= 0 > phi(hi); returns the end of the final bracket (guard <= 0 there)
 * with the state and record row there. */
static int wm_locate(wm_ctx *c, const wm_step *s, double lo, double fa, double hi, double fb,
                     const double *yb, const double *vb, double tol, double *t_ev, double *y_ev, double *v_ev,
                     int *which)
{
    double ym[WM_N], vm[WM_MAXG + WM_NR];
    int side = 0, it, err = 0, wm, wb = -1;
    memcpy(y_ev, yb, sizeof(double) * WM_N);
    memcpy(v_ev, vb, sizeof(double) * (size_t)(c->m->ng + WM_NR));
    for (it = 0; it < 300; ++it) {
        double tm, fm;
        if (hi - lo <= tol)
            break;
        if (fa > 0 && fb < 0 && isfinite(fb)) {
            tm = (lo * fb - hi * fa) / (fb - fa);
            if (tm < lo + 0.01 * (hi - lo))
                tm = lo + 0.01 * (hi - lo);
            if (tm > hi - 0.01 * (hi - lo))
                tm = hi - 0.01 * (hi - lo);
        } else {
            tm = 0.5 * (lo + hi);
        }
        fm = wm_phi_at(c, s, tm, ym, vm, &wm, &err);
        if (err)
            return WM_ERR_EVAL;
        if (fm <= 0) {
            hi = tm;
            fb = fm;
            memcpy(y_ev, ym, sizeof(double) * WM_N);
            memcpy(v_ev, vm, sizeof(double) * (size_t)(c->m->ng + WM_NR));
            if (side == -1)
                fa *= 0.5;
            side = -1;
        } else {
            lo = tm;
            fa = fm;
            if (side == 1)
                fb *= 0.5;
            side = 1;
        }
    }
    *t_ev = hi;
    wm_phi(c, v_ev, &wb);
    *which = wb;
    return 0;
}

/* Initial step as scipy's select_initial_step (error estimator order 7) */
static double wm_initial_step(wm_ctx *c, double t0, const double *y0, const double *f0, double t_bound,
                              double rtol, double atol)
{
    double scale[WM_N], y1[WM_N], f1[WM_N], g[WM_MAXG], r[WM_NR], d0, d1, d2, h0, h1, df[WM_N], h;
    double interval = t_bound - t0;
    int i;
    for (i = 0; i < WM_N; ++i)
        scale[i] = atol + fabs(y0[i]) * rtol;
    d0 = wm_norm(y0, scale);
    d1 = wm_norm(f0, scale);
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > interval)
        h0 = interval;
    for (i = 0; i < WM_N; ++i)
        y1[i] = y0[i] + h0 * f0[i];
    wm_rhs(c, t0 + h0, y1, f1, g, r);
    for (i = 0; i < WM_N; ++i)
        df[i] = f1[i] - f0[i];
    d2 = wm_norm(df, scale) / h0;
    if (d1 <= 1e-15 && d2 <= 1e-15)
        h1 = fmax(1e-6, h0 * 1e-3);
    else
        h1 = pow(0.01 / fmax(d1, d2), 1.0 / 8.0);
    h = fmin(100 * h0, fmin(h1, interval));
    return isfinite(h) && h > 0 ? h : 1e-6;
}

/* ------------------------------------------------------------------------------------
 * Exported interface (called through ctypes)
 * ------------------------------------------------------------------------------------ */
int wm_info(int *nx, int *np, int *nr, int *nmodes, int *maxg)
{
    *nx = WM_NX;
    *np = WM_NP;
    *nr = WM_NR;
    *nmodes = WM_NMODES;
    *maxg = WM_MAXG;
    return 0;
}

int wm_mode_guards(int mode)
{
    return (mode >= 0 && mode < WM_NMODES) ? wm_modes[mode].ng : -1;
}

static int wm_setup(wm_ctx *c, int mode, const double *p, const double *law, const double *select, double gamma,
                    int split, int nchk, const int *chk, const double *off, const int *tip)
{
    int j;
    if (mode < 0 || mode >= WM_NMODES || nchk < 0 || nchk > WM_MAXCHK)
        return WM_ERR_ARGS;
    memset(c, 0, sizeof(*c));
    c->m = &wm_modes[mode];
    c->p = p;
    for (j = 0; j < 7; ++j)
        c->law[j] = law[j];
    c->gamma = gamma;
    for (j = 0; j < 3; ++j) {
        c->select[j] = select[j];
        if (select[j] != 0.0)
            c->drift = gamma > 0;
    }
    if (split && c->drift) {
        c->drift = 0;
        c->split = 1;
    }
    c->nchk = nchk;
    for (j = 0; j < nchk; ++j) {
        if (chk[j] < 0 || chk[j] >= c->m->ng)
            return WM_ERR_ARGS;
        c->chk[j] = chk[j];
        c->off[j] = off[j];
        c->tip[j] = tip[j];
    }
    return 0;
}

/* Guards and record row of a mode at (t, x): v = [guards (ng), record (WM_NR)]. */
int wm_record(int mode, double t, const double *x, const double *p, const double *law, double *v)
{
    wm_ctx c;
    static const double sel[3] = {0.0, 0.0, 0.0};
    int rc = wm_setup(&c, mode, p, law, sel, 0.0, 0, 0, NULL, NULL, NULL);
    return rc ? rc : wm_record_row(&c, t, x, v);
}

/* Integrate one segment.
 *
 * in:  mode, p[WM_NP], law[7], select[3] (rolling rows), opts = {rtol, atol, gamma,
 *      event_tol, max_steps, split}, checked guards (nchk, chk, off, tip), t0, xs0[WM_N],
 *      the output grid (n_grid increasing times in (t0, t_end], the last one t_end)
 * out: t_out[k], x_out[i][k] (i < WM_N), v_out[i][k] (i < ng + WM_NR), row stride
 *      n_grid, for the *n_out grid samples before the event (all without an event);
 *      t_ev, x_ev[WM_N], v_ev[ng + WM_NR]: the event (or t_end) and the state there;
 *      *which: the position in chk of the guard that ended the segment, with
 *      *kind 1 for a switch, 2 for a tip, 0 if t_end was reached;
 *      stats = {accepted steps, rejected steps, rhs evaluations}.
 * returns WM_DONE, WM_EVENT or a negative error code (the samples so far are valid).
 */
int wm_segment(int mode, const double *p, const double *law, const double *select, const double *opts,
               int nchk, const int *chk, const double *off, const int *tip,
               double t0, const double *xs0, int n_grid, const double *grid,
               double *t_out, double *x_out, double *v_out, int *n_out,
               double *t_ev, double *x_ev, double *v_ev, int *which, int *kind, double *stats)
{
    wm_ctx c;
    wm_step s;
    double y[WM_N], y_new[WM_N], ytmp[WM_N], err5[WM_N], err3[WM_N], scale[WM_N];
    double g_new[WM_MAXG], r_new[WM_NR], gs[WM_MAXG], rs[WM_NR];
    double vk[WM_MAXG + WM_NR], yk[WM_N];
    const double rtol = opts[0], atol = opts[1], gamma = opts[2], event_tol = opts[3];
    const long max_steps = (long)opts[4];
    double t = t0, t_end, h_abs, t_check, phi_check;
    long n_acc = 0, n_rej = 0;
    int rc, kg = 0, nv, i, j, st, w;

    *n_out = 0;
    *kind = 0;
    *which = -1;
    if (n_grid < 1)
        return WM_ERR_ARGS;
    rc = wm_setup(&c, mode, p, law, select, gamma, (int)opts[5], nchk, chk, off, tip);
    if (rc)
        return rc;
    nv = c.m->ng + WM_NR;
    t_end = grid[n_grid - 1];
    memcpy(y, xs0, sizeof(y));
    wm_rhs(&c, t, y, s.K[0], gs, rs);
    if (c.fail || !wm_finite(s.K[0], WM_N))
        return WM_ERR_NONFINITE;
    h_abs = wm_initial_step(&c, t, y, s.K[0], t_end, rtol, atol);
    t_check = t0;
    phi_check = wm_phi(&c, gs, NULL);
    rc = WM_DONE;

    while (t < t_end) {
        double h, t_new, err_norm;
        int accepted = 0, rejected = 0;
        const double min_step = 10.0 * fabs(nextafter(t, INFINITY) - t);
        if (n_acc + n_rej >= max_steps) {
            rc = WM_ERR_MAX_STEPS;
            break;
        }
        if (h_abs < min_step)
            h_abs = min_step;
        while (!accepted) {
            double e5, e3, factor;
            if (h_abs < min_step) {
                rc = WM_ERR_SMALL_STEP;
                goto finish;
            }
            t_new = t + h_abs;
            if (t_new > t_end)
                t_new = t_end;
            h = t_new - t;
            h_abs = h;
            for (st = 1; st < WM_STAGES; ++st) {
                for (i = 0; i < WM_N; ++i) {
                    double acc = 0.0;
                    for (j = 0; j < st; ++j)
                        if (DP_A[st][j] != 0.0)
                            acc += DP_A[st][j] * s.K[j][i];
                    ytmp[i] = y[i] + h * acc;
                }
                wm_rhs(&c, t + DP_C[st] * h, ytmp, s.K[st], gs, rs);
            }
            for (i = 0; i < WM_N; ++i) {
                double acc = 0.0;
                for (j = 0; j < WM_STAGES; ++j)
                    if (DP_B[j] != 0.0)
                        acc += DP_B[j] * s.K[j][i];
                y_new[i] = y[i] + h * acc;
            }
            wm_rhs(&c, t + h, y_new, s.K[WM_STAGES], g_new, r_new);
            for (i = 0; i < WM_N; ++i) {
                double a5 = 0.0, a3 = 0.0;
                for (j = 0; j <= WM_STAGES; ++j) {
                    a5 += DP_E5[j] * s.K[j][i];
                    a3 += DP_E3[j] * s.K[j][i];
                }
                err5[i] = a5;
                err3[i] = a3;
                scale[i] = atol + fmax(fabs(y[i]), fabs(y_new[i])) * rtol;
            }
            e5 = wm_norm(err5, scale);
            e3 = wm_norm(err3, scale);
            e5 *= e5;
            e3 *= e3;
            if (e5 == 0.0 && e3 == 0.0)
                err_norm = 0.0;
            else
                err_norm = h * e5 / sqrt(e5 + 0.01 * e3); /* wm_norm already divides by n */
            if (c.fail || !wm_finite(y_new, WM_N) || !wm_finite(s.K[WM_STAGES], WM_N))
                err_norm = NAN;
            c.fail = 0;
            if (err_norm < 1.0) {
                factor = err_norm == 0.0 ? 10.0 : fmin(10.0, 0.9 * pow(err_norm, -1.0 / 8.0));
                if (rejected)
                    factor = fmin(1.0, factor);
                h_abs *= factor;
                accepted = 1;
            } else {
                factor = 0.9 * pow(err_norm, -1.0 / 8.0);
                h_abs *= (factor > 0.2) ? factor : 0.2; /* NaN -> 0.2 */
                rejected = 1;
                n_rej++;
            }
        }
        n_acc++;
        s.t_old = t;
        s.h = h;
        memcpy(s.y_old, y, sizeof(y));
        s.dense_ready = 0;

        /* grid samples in (t, t_new] */
        while (kg < n_grid && grid[kg] <= t_new) {
            double tk = grid[kg], phik;
            int errk = 0;
            if (tk == t_new) {
                memcpy(yk, y_new, sizeof(yk));
                if (wm_record_row(&c, tk, yk, vk) != 0) {
                    rc = WM_ERR_EVAL;
                    goto finish;
                }
                phik = wm_phi(&c, vk, NULL);
            } else {
                if (!s.dense_ready)
                    wm_dense_prepare(&c, &s, y_new);
                phik = wm_phi_at(&c, &s, tk, yk, vk, NULL, &errk);
                if (errk) {
                    rc = WM_ERR_EVAL;
                    goto finish;
                }
            }
            if (phik < 0) {
                if (!s.dense_ready)
                    wm_dense_prepare(&c, &s, y_new);
                rc = wm_locate(&c, &s, t_check, phi_check, tk, phik, yk, vk, event_tol, t_ev, x_ev, v_ev, &w);
                if (rc)
                    goto finish;
                rc = WM_EVENT;
                *which = w;
                goto event;
            }
            t_out[*n_out] = tk;
            for (i = 0; i < WM_N; ++i)
                x_out[(size_t)i * (size_t)n_grid + (size_t)(*n_out)] = yk[i];
            for (i = 0; i < nv; ++i)
                v_out[(size_t)i * (size_t)n_grid + (size_t)(*n_out)] = vk[i];
            (*n_out)++;
            kg++;
            t_check = tk;
            phi_check = phik;
        }
        /* the step's end (its guards come with the last stage) */
        {
            double phin = wm_phi(&c, g_new, NULL);
            if (phin < 0 && t_check < t_new) {
                double vn[WM_MAXG + WM_NR];
                if (wm_record_row(&c, t_new, y_new, vn) != 0) {
                    rc = WM_ERR_EVAL;
                    goto finish;
                }
                if (!s.dense_ready)
                    wm_dense_prepare(&c, &s, y_new);
                rc = wm_locate(&c, &s, t_check, phi_check, t_new, phin, y_new, vn, event_tol, t_ev, x_ev, v_ev,
                               &w);
                if (rc)
                    goto finish;
                rc = WM_EVENT;
                *which = w;
                goto event;
            }
            t_check = t_new;
            phi_check = phin;
        }
        t = t_new;
        memcpy(y, y_new, sizeof(y));
        if (c.split) {
            /* the drift correction over the step, exactly for its linear decay */
            static const double zero[3] = {0.0, 0.0, 0.0};
            double xn[WM_NX], w = -expm1(-gamma * h);
            if (wm_reset(y, c.select, zero, p, xn) != 0) {
                rc = WM_ERR_EVAL;
                goto finish;
            }
            for (i = 0; i < WM_NX; ++i)
                y[i] += w * (xn[i] - y[i]);
            wm_rhs(&c, t, y, s.K[0], gs, rs);
        } else {
            memcpy(s.K[0], s.K[WM_STAGES], sizeof(s.K[0]));
        }
    }
    if (rc == WM_DONE) {
        *t_ev = t;
        memcpy(x_ev, y, sizeof(y));
        if (*n_out > 0)
            for (i = 0; i < nv; ++i)
                v_ev[i] = v_out[(size_t)i * (size_t)n_grid + (size_t)(*n_out - 1)];
    }
    goto finish;

event:
    /* a tip guard at or below zero takes precedence, as in hybrid.py's _locate */
    *kind = 1;
    for (j = 0; j < c.nchk; ++j)
        if (c.tip[j] && v_ev[c.chk[j]] <= 0) {
            *kind = 2;
            *which = j;
            break;
        }

finish:
    stats[0] = (double)n_acc;
    stats[1] = (double)n_rej;
    stats[2] = (double)c.nfev;
    return rc;
}
