/* wmrgen's structured mode solve (see wm_structured.h).  Part of the runtime, compiled once. */

#include "wm_structured.h"

#define WM_ABS(v) ((v) < 0 ? -(v) : (v))
#define WM_FINITE(v) ((v) - (v) == 0) /* false for NaN and +-Inf */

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

/* b := a^-1 b with the factors of lu_factor. */
static void lu_solve(const wm_real *a, int m, const int *piv, wm_real *b)
{
    int i, j;
    for (i = 0; i < m; ++i) {
        if (piv[i] != i) {
            wm_real t = b[i];
            b[i] = b[piv[i]];
            b[piv[i]] = t;
        }
    }
    for (i = 1; i < m; ++i)
        for (j = 0; j < i; ++j)
            b[i] -= a[i + j * m] * b[j];
    for (i = m - 1; i >= 0; --i) {
        for (j = i + 1; j < m; ++j)
            b[i] -= a[i + j * m] * b[j];
        b[i] /= a[i + i * m];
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

/* A sliding contact's force -N dir in a row: row r of D W gains -dir W[contact, :] (two wheels
 * of one axle share its lateral row).  rows lists the rows a force acts in, once each. */
static int put_direction(int row, int contact, wm_real dir, int ne, const wm_real *W, wm_real *dw, int *rows,
                         int n_put)
{
    int j, seen = 0;
    for (j = 0; j < n_put; ++j)
        seen |= rows[j] == row;
    if (!seen) {
        for (j = 0; j < ne; ++j)
            dw[row * ne + j] = 0;
        rows[n_put++] = row;
    }
    for (j = 0; j < ne; ++j)
        dw[row * ne + j] -= dir * W[contact * ne + j];
    return n_put;
}

int wm_mode_solve(const wm_sizes *sz, const wm_kernel_out *k, const wm_mode_rows *mode, wm_real *xdot,
                  wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                  int *iwork)
{
    const int ne = sz->n_eq, nr = sz->n_rows, nc = sz->n_contacts, nh = mode->n_held;
    const int m = ne + nh;
    wm_real *dw = work;                  /* nr x ne, row-major: D W (its sliding rows only) */
    wm_real *a = dw + nr * ne;           /* m x m, column-major: the system */
    wm_real *z = a + (ne + nr) * (ne + nr); /* m: its right-hand side, then (beta, lambda) */
    wm_real *lam = z + (ne + nr);        /* nr: Lambda */
    int *piv = iwork;                    /* m */
    int *slid = iwork + ne + nr;         /* the rows a friction force acts in */
    int n_slid = 0, i, j, r, c;

    for (i = 0; i < mode->n_sliding; ++i) {
        const int *s = mode->sliding + 4 * i;
        if (s[2] >= 0) {
            n_slid = put_direction(s[1], s[0], k->dir2[2 * s[3]], ne, k->W, dw, slid, n_slid);
            n_slid = put_direction(s[2], s[0], k->dir2[2 * s[3] + 1], ne, k->W, dw, slid, n_slid);
        } else {
            n_slid = put_direction(s[1], s[0], k->dir1[s[3]], ne, k->W, dw, slid, n_slid);
        }
    }
    for (i = 0; i < mode->n_castors; ++i) {
        const int *s = mode->castors + 4 * i;
        n_slid = put_direction(s[1], s[0], k->dir_castor[2 * s[3]], ne, k->W, dw, slid, n_slid);
        n_slid = put_direction(s[2], s[0], k->dir_castor[2 * s[3] + 1], ne, k->W, dw, slid, n_slid);
    }
    for (j = 0; j < ne; ++j) {
        for (i = 0; i < ne; ++i) { /* I - R_eff D W */
            wm_real s = (i == j) ? 1 : 0;
            for (r = 0; r < n_slid; ++r)
                s -= k->R_eff[i * nr + slid[r]] * dw[slid[r] * ne + j];
            a[i + j * m] = s;
        }
        for (i = 0; i < nh; ++i) { /* delassus_H D W */
            const wm_real *kh = k->delassus + mode->held[i] * nr;
            wm_real s = 0;
            for (r = 0; r < n_slid; ++r)
                s += kh[slid[r]] * dw[slid[r] * ne + j];
            a[ne + i + j * m] = s;
        }
    }
    for (j = 0; j < nh; ++j) {
        const int hj = mode->held[j];
        for (i = 0; i < ne; ++i) /* -R_eff P */
            a[i + (ne + j) * m] = -k->R_eff[i * nr + hj];
        for (i = 0; i < nh; ++i) /* delassus_HH */
            a[ne + i + (ne + j) * m] = k->delassus[mode->held[i] * nr + hj];
    }
    for (i = 0; i < ne; ++i)
        z[i] = k->b_free[i];
    for (i = 0; i < nh; ++i)
        z[ne + i] = -k->a_free[mode->held[i]];
    if (m > 0) {
        if (lu_factor(a, m, piv) != 0)
            return -1;
        lu_solve(a, m, piv, z);
    }
    /* Lambda = D W beta + P lambda */
    for (r = 0; r < nr; ++r)
        lam[r] = 0;
    for (r = 0; r < n_slid; ++r) {
        wm_real s = 0;
        for (j = 0; j < ne; ++j)
            s += dw[slid[r] * ne + j] * z[j];
        lam[slid[r]] = s;
    }
    for (i = 0; i < nh; ++i)
        lam[mode->held[i]] += z[ne + i];
    if (xdot) {
        const wm_real *xa = k->X_A;
        wm_real total = 0; /* non-finite when any entry is (one test, not nx) */
        for (i = 0; i < sz->nx; ++i)
            xdot[i] = k->xdot_free[i];
        for (i = 0; i < sz->n_force; ++i) { /* the force states: X_A Lambda */
            wm_real s = 0;
            for (r = 0; r < nr; ++r)
                s += xa[i * nr + r] * lam[r];
            xdot[sz->force_states[i]] += s;
        }
        for (i = 0; i < sz->nx; ++i)
            total += xdot[i] * 0;
        if (!WM_FINITE(total))
            return -1;
    }
    {
        wm_real total = 0; /* the loads and the row forces: non-finite when any is */
        for (c = 0; c < nc; ++c) {
            wm_real s = 0;
            for (j = 0; j < ne; ++j)
                s += k->W[c * ne + j] * z[j];
            total += s * 0;
            if (normal_load)
                normal_load[c] = s;
        }
        for (r = 0; r < nr; ++r)
            total += lam[r] * 0;
        if (!WM_FINITE(total))
            return -1;
    }
    if (contact_force)
        for (r = 0; r < nr; ++r)
            contact_force[r] = lam[r];
    if (constraint_force)
        for (i = 0; i < nh; ++i)
            constraint_force[i] = z[ne + i];
    return 0;
}
