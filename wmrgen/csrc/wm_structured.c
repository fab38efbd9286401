/* wmrgen's structured mode solve (see wm_structured.h).  Part of the runtime, compiled once. */

#include "wm_structured.h"

#define WM_ABS(v) ((v) < 0 ? -(v) : (v))
#define WM_FINITE(v) ((v) - (v) == 0) /* false for NaN and +-Inf */

/* idata: a header, then arrays at offsets fixed by the model's sizes. */
#define ID_NS 0     /* sliding rows (the rows a friction force acts in) */
#define ID_NH 1     /* held rows */
#define ID_NCO 2    /* coupled balance equations */
#define ID_NK 3     /* friction contributions (a contact's direction in one row) */
#define ID_NA 4     /* active rows: ns + nh */
#define ID_ACTIVE 5 /* n_rows: the active rows, sliding ones first, then the held ones in the mode's order;
                     then the inactive rows */
#define ID_EQ(nr) (ID_ACTIVE + (nr))            /* n_eq: the coupled equations, then the others */
#define ID_POS(nr, ne) (ID_EQ(nr) + (ne))       /* n_eq: an equation's place among the coupled, or -1 */
#define ID_CONTRIB(nr, ne) (ID_POS(nr, ne) + (ne)) /* CONTRIB per contribution: slot, contact, kind, index, first */
#define CONTRIB 5
#define KIND_DIR2 0
#define KIND_DIR1 1
#define KIND_CASTOR 2

/* In-place LU with partial pivoting of the m x m column-major a: the largest |pivot|,
 * the first row on a tie.  -1 on a zero or non-finite pivot. */
static int lu_factor(wm_real *a, int m, int *piv)
{
    int i, j, k;
    for (k = 0; k < m; ++k) {
        int p = k;
        wm_real best = WM_ABS(a[k + k * m]);
        for (i = k + 1; i < m; ++i) {
            wm_real v = WM_ABS(a[i + k * m]);
            if (v > best) {
                best = v;
                p = i;
            }
        }
        piv[k] = p;
        if (!(best > 0) || !WM_FINITE(best))
            return -1;
        if (p != k) {
            for (j = 0; j < m; ++j) {
                wm_real t = a[k + j * m];
                a[k + j * m] = a[p + j * m];
                a[p + j * m] = t;
            }
        }
        for (i = k + 1; i < m; ++i) {
            wm_real l = a[i + k * m] / a[k + k * m];
            a[i + k * m] = l;
            for (j = k + 1; j < m; ++j)
                a[i + j * m] -= l * a[k + j * m];
        }
    }
    return 0;
}

/* b := a^-1 b (b with stride inc) with the factors of lu_factor. */
static void lu_solve(const wm_real *a, int m, const int *piv, wm_real *b, int inc)
{
    int i, j;
    for (i = 0; i < m; ++i) {
        if (piv[i] != i) {
            wm_real t = b[i * inc];
            b[i * inc] = b[piv[i] * inc];
            b[piv[i] * inc] = t;
        }
    }
    for (i = 1; i < m; ++i)
        for (j = 0; j < i; ++j)
            b[i * inc] -= a[i + j * m] * b[j * inc];
    for (i = m - 1; i >= 0; --i) {
        for (j = i + 1; j < m; ++j)
            b[i * inc] -= a[i + j * m] * b[j * inc];
        b[i * inc] /= a[i + i * m];
    }
}

int wm_work_size(const wm_sizes *sz)
{
    return WM_WORK_SIZE(sz->n_eq, sz->n_rows, sz->n_contacts);
}

int wm_iwork_size(const wm_sizes *sz)
{
    return WM_IWORK_SIZE(sz->n_eq, sz->n_rows);
}

int wm_mode_data_size(const wm_sizes *sz)
{
    return WM_MODE_DATA_SIZE(sz->n_eq, sz->n_rows, sz->n_contacts);
}

int wm_mode_idata_size(const wm_sizes *sz)
{
    return WM_MODE_IDATA_SIZE(sz->n_eq, sz->n_rows, sz->n_contacts);
}

int wm_solve_work_size(const wm_sizes *sz)
{
    return WM_SOLVE_WORK_SIZE(sz->n_eq, sz->n_rows, sz->n_contacts);
}

int wm_solve_iwork_size(const wm_sizes *sz)
{
    return WM_SOLVE_IWORK_SIZE(sz->n_eq, sz->n_rows, sz->n_contacts);
}

/* A contact's friction direction in one row: its slot among the sliding rows (the row
 * added once: two wheels of one axle share its lateral row).  -1 past the sizes. */
static int add_contribution(const wm_sizes *sz, int *idata, int row, int contact, int kind, int index)
{
    const int nr = sz->n_rows, ne = sz->n_eq;
    int *active = idata + ID_ACTIVE, *contrib = idata + ID_CONTRIB(nr, ne) + CONTRIB * idata[ID_NK];
    int s;
    if (row < 0 || row >= nr || contact < 0 || contact >= sz->n_contacts || idata[ID_NK] >= 2 * sz->n_contacts)
        return -1;
    for (s = 0; s < idata[ID_NS] && active[s] != row; ++s)
        ;
    contrib[4] = s == idata[ID_NS]; /* the slot's first contribution */
    if (s == idata[ID_NS])
        active[idata[ID_NS]++] = row;
    contrib[0] = s;
    contrib[1] = contact;
    contrib[2] = kind;
    contrib[3] = index;
    idata[ID_NK]++;
    return 0;
}

int wm_mode_prepare(const wm_sizes *sz, const wm_kernel_out *k, const wm_mode_rows *mode, wm_real *data,
                    int *idata, wm_real *work, int *iwork)
{
    const int ne = sz->n_eq, nr = sz->n_rows, nh = mode->n_held;
    int *active = idata + ID_ACTIVE, *eq = idata + ID_EQ(nr), *pos = idata + ID_POS(nr, ne);
    const int *contrib = idata + ID_CONTRIB(nr, ne);
    int ns, na, nk, nco = 0, i, j, a, g, status = 0;
    wm_real *q, *km, *pw, *kk = work, *ra = work + nr * nr, total = 0;

    idata[ID_NS] = idata[ID_NK] = 0;
    for (i = 0; i < mode->n_sliding; ++i) {
        const int *s = mode->sliding + 4 * i;
        if (s[2] >= 0) {
            status |= add_contribution(sz, idata, s[1], s[0], KIND_DIR2, 2 * s[3]);
            status |= add_contribution(sz, idata, s[2], s[0], KIND_DIR2, 2 * s[3] + 1);
        } else {
            status |= add_contribution(sz, idata, s[1], s[0], KIND_DIR1, s[3]);
        }
    }
    for (i = 0; i < mode->n_castors; ++i) {
        const int *s = mode->castors + 4 * i;
        status |= add_contribution(sz, idata, s[1], s[0], KIND_CASTOR, 2 * s[3]);
        status |= add_contribution(sz, idata, s[2], s[0], KIND_CASTOR, 2 * s[3] + 1);
    }
    ns = idata[ID_NS];
    nk = idata[ID_NK];
    na = ns + nh;
    if (status != 0 || na > nr)
        return -1;
    for (i = 0; i < nh; ++i) {
        if (mode->held[i] < 0 || mode->held[i] >= nr)
            return -1;
        for (a = 0; a < ns + i; ++a) /* a row is held once, and never slides */
            if (active[a] == mode->held[i])
                return -1;
        active[ns + i] = mode->held[i];
    }
    for (i = 0, j = na; i < nr; ++i) { /* the inactive rows after the active ones */
        for (a = 0; a < na && active[a] != i; ++a)
            ;
        if (a == na)
            active[j++] = i;
    }
    idata[ID_NH] = nh;
    idata[ID_NA] = na;
    q = data;            /* n_eq x nh: q = R_H K^-1 */
    km = q + ne * nh;    /* nh x na: -K^-1 [delassus_HS | I] */
    pw = km + nh * na;   /* nco x n_eq: the coupled rows of I; then per contribution, nco x n_eq:
                            Q[coupled, slot] W[contact, :] */

    /* km = -K^-1 [delassus_HS | I]: K's LU (column-major, in work), then na solves */
    if (nh > 0) {
        for (j = 0; j < nh; ++j)
            for (i = 0; i < nh; ++i)
                kk[i + j * nh] = k->delassus[active[ns + i] * nr + active[ns + j]];
        for (i = 0; i < nh; ++i)
            for (a = 0; a < na; ++a)
                km[i * na + a] = a < ns ? -k->delassus[active[ns + i] * nr + active[a]] : (wm_real)(a == ns + i ? -1 : 0);
        if (lu_factor(kk, nh, iwork) != 0)
            return -1;
        for (a = 0; a < na; ++a)
            lu_solve(kk, nh, iwork, km + a, na);
    }
    /* ra = [Q_S | q] (n_eq x na, in work): Q_S = R_S + R_H km_S, q = -R_H km_H */
    for (i = 0; i < ne; ++i) {
        const wm_real *r = k->R_eff + i * nr;
        for (a = 0; a < na; ++a) {
            wm_real s = a < ns ? r[active[a]] : 0;
            for (g = 0; g < nh; ++g)
                s += r[active[ns + g]] * km[g * na + a];
            ra[i * na + a] = a < ns ? s : -s;
            total += s * 0;
        }
        for (g = 0; g < nh; ++g)
            q[i * nh + g] = ra[i * na + ns + g];
    }
    for (i = 0; i < nh * na; ++i)
        total += km[i] * 0;
    for (i = 0; i < sz->n_contacts * ne; ++i)
        total += k->W[i] * 0;
    if (!WM_FINITE(total))
        return -1;
    /* the coupled equations: a nonzero in their row of Q_S; the others read beta_i = rhs_i */
    for (i = 0; i < ne; ++i) {
        int coupled = 0;
        for (a = 0; a < ns; ++a)
            coupled |= ra[i * na + a] != 0;
        pos[i] = coupled ? nco : -1;
        if (coupled)
            eq[nco++] = i;
    }
    for (i = 0, j = nco; i < ne; ++i)
        if (pos[i] < 0)
            eq[j++] = i;
    idata[ID_NCO] = nco;
    /* (I - Q_S D_S W) = I + sum over contributions of d Q[:, slot] W[contact, :] */
    for (i = 0; i < nco; ++i)
        for (j = 0; j < ne; ++j)
            pw[i * ne + j] = (wm_real)(eq[i] == j ? 1 : 0);
    for (g = 0; g < nk; ++g) {
        const int *t = contrib + CONTRIB * g;
        for (i = 0; i < nco; ++i)
            for (j = 0; j < ne; ++j)
                pw[((g + 1) * nco + i) * ne + j] = ra[eq[i] * na + t[0]] * k->W[t[1] * ne + j];
    }
    return 0;
}

static wm_real direction(const wm_kernel_out *k, const int *c)
{
    return c[2] == KIND_DIR2 ? k->dir2[c[3]] : c[2] == KIND_DIR1 ? k->dir1[c[3]] : k->dir_castor[c[3]];
}

int wm_mode_eval(const wm_sizes *sz, const wm_kernel_out *k, const wm_real *data, const int *idata, wm_real *xdot,
                 wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                 int *iwork)
{
    const int ne = sz->n_eq, nr = sz->n_rows, nc = sz->n_contacts, nf = sz->n_force;
    const int ns = idata[ID_NS], nh = idata[ID_NH], nco = idata[ID_NCO], nk = idata[ID_NK], na = idata[ID_NA];
    const int *active = idata + ID_ACTIVE, *eq = idata + ID_EQ(nr), *pos = idata + ID_POS(nr, ne);
    const int *contrib = idata + ID_CONTRIB(nr, ne);
    const wm_real *q = data, *km = q + ne * nh, *pw = km + nh * na, *W = k->W, *a_free = k->a_free;
    wm_real *beta = work;      /* n_eq: the right-hand side, then beta */
    wm_real *v = beta + ne;    /* na: [Lambda_S, a_free_H] */
    wm_real *lam = v + nr;     /* n_rows: Lambda */
    wm_real *d = lam + nr;     /* nk: the contributions' directions */
    wm_real *b = d + 2 * nc;   /* nco x n_eq: the coupled equations */
    wm_real *z = b + ne * ne;  /* nco x nco column-major, then nco: the coupled system */
    wm_real total = 0;         /* non-finite when any result is (one test, not one per entry) */
    int i, j, g, a;

    for (a = ns; a < na; ++a)
        v[a] = a_free[active[a]];
    for (i = 0; i < ne; ++i) { /* b_free - q a_free_H */
        const wm_real *qi = q + i * nh, *va = v + ns;
        wm_real s = k->b_free[i];
        for (g = 0; g < nh; ++g)
            s -= qi[g] * va[g];
        beta[i] = s;
    }
    for (g = 0; g < nk; ++g)
        d[g] = direction(k, contrib + CONTRIB * g);
    if (nco > 0) {
        /* the coupled rows of I + sum d Q[:, slot] W[contact, :]; the decoupled betas (their
         * right-hand sides) moved right */
        const int m = nco * ne;
        for (i = 0; i < m; ++i) {
            wm_real s = pw[i];
            for (g = 0; g < nk; ++g)
                s += d[g] * pw[(g + 1) * m + i];
            b[i] = s;
        }
        if (nco == 1) { /* the usual case: one coupled equation (the paper model's pitch) */
            const int e = eq[0];
            wm_real r = beta[e];
            for (j = 0; j < ne; ++j)
                if (j != e)
                    r -= b[j] * beta[j];
            if (!(WM_ABS(b[e]) > 0))
                return -1;
            beta[e] = r / b[e];
        } else {
            wm_real *rz = z + nco * nco;
            for (i = 0; i < nco; ++i) {
                wm_real r = beta[eq[i]];
                for (j = 0; j < ne; ++j) {
                    if (pos[j] >= 0)
                        z[i + pos[j] * nco] = b[i * ne + j];
                    else
                        r -= b[i * ne + j] * beta[j];
                }
                rz[i] = r;
            }
            if (lu_factor(z, nco, iwork) != 0)
                return -1;
            lu_solve(z, nco, iwork, rz, 1);
            for (i = 0; i < nco; ++i)
                beta[eq[i]] = rz[i];
        }
    }
    for (i = 0; i < ne; ++i)
        total += beta[i] * 0;
    if (normal_load) {
        for (g = 0; g < nc; ++g) {
            wm_real s = 0;
            for (j = 0; j < ne; ++j)
                s += W[g * ne + j] * beta[j];
            normal_load[g] = s;
            total += s * 0;
        }
    }
    /* Lambda_S = -d N at the sliding contacts, then lambda = -K^-1 (delassus_HS Lambda_S + a_free_H) */
    for (g = 0; g < nk; ++g) {
        const int *t = contrib + CONTRIB * g;
        const wm_real *wc = W + t[1] * ne;
        wm_real s = 0;
        for (j = 0; j < ne; ++j)
            s += wc[j] * beta[j];
        v[t[0]] = (t[4] ? 0 : v[t[0]]) - d[g] * s;
    }
    /* Lambda by row (zero in the rows neither held nor sliding) */
    for (a = na; a < nr; ++a)
        lam[active[a]] = 0;
    for (a = 0; a < ns; ++a) {
        lam[active[a]] = v[a];
        total += v[a] * 0;
    }
    for (i = 0; i < nh; ++i) {
        const wm_real *ki = km + i * na;
        wm_real s = 0;
        for (a = 0; a < na; ++a)
            s += ki[a] * v[a];
        lam[active[ns + i]] = s;
        total += s * 0;
    }
    if (xdot) {
        const wm_real *xa = k->X_A;
        wm_real sum = 0; /* non-finite when an entry is (or where their sum overflows: no dynamics) */
        if (xdot != k->xdot_free) /* (the kernel may have written xdot_free into xdot) */
            for (i = 0; i < sz->nx; ++i)
                xdot[i] = k->xdot_free[i];
        for (i = 0; i < nf; ++i) { /* the force states: X_A Lambda */
            const wm_real *xi = xa + i * nr;
            wm_real s = 0;
            for (j = 0; j < nr; ++j)
                s += xi[j] * lam[j];
            xdot[sz->force_states[i]] += s;
        }
        for (i = 0; i < sz->nx; ++i)
            sum += xdot[i];
        total += sum * 0;
    }
    if (!WM_FINITE(total))
        return -1;
    if (contact_force)
        for (i = 0; i < nr; ++i)
            contact_force[i] = lam[i];
    if (constraint_force)
        for (i = 0; i < nh; ++i)
            constraint_force[i] = lam[active[ns + i]];
    return 0;
}

int wm_mode_solve(const wm_sizes *sz, const wm_kernel_out *k, const wm_mode_rows *mode, wm_real *xdot,
                  wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                  int *iwork)
{
    wm_real *data = work + wm_work_size(sz);
    int *idata = iwork + wm_iwork_size(sz);
    if (wm_mode_prepare(sz, k, mode, data, idata, work, iwork) != 0)
        return -1;
    return wm_mode_eval(sz, k, data, idata, xdot, normal_load, contact_force, constraint_force, work, iwork);
}
