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
    return WM_WORK_SIZE(sz->n, sz->n_eq, sz->n_rows, sz->n_contacts);
}

int wm_mode_solve(const wm_sizes *sz, const wm_kernel_out *k, const wm_mode_rows *mode, wm_real *xdot,
                  wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                  int *iwork)
{
    const int n = sz->n, ne = sz->n_eq, nr = sz->n_rows, nc = sz->n_contacts, nh = mode->n_held;
    const int m = ne + nh;
    wm_real *minv_f = work;              /* n: M^-1 f */
    wm_real *minv_at = minv_f + n;       /* n x nr: M^-1 A^T */
    wm_real *rp = minv_at + n * nr;      /* ne x nr: R' = R + G M^-1 A^T */
    wm_real *d = rp + ne * nr;           /* nr x nc: friction directions */
    wm_real *dw = d + nr * nc;           /* nr x ne: D W */
    wm_real *a = dw + nr * ne;           /* m x m: the Schur system */
    wm_real *z = a + (ne + nr) * (ne + nr); /* m: its right-hand side, then (beta, lambda) */
    wm_real *lam = z + (ne + nr);        /* nr: Lambda */
    wm_real *nu_dot = lam + nr;          /* n */
    int i, j, c, r;

    /* M^-1 f and M^-1 A^T (the kernel gives M^-1: M_b is constant) */
    for (i = 0; i < n; ++i) {
        wm_real s = 0;
        for (j = 0; j < n; ++j)
            s += k->Minv[i * n + j] * k->f[j];
        minv_f[i] = s;
    }
    for (r = 0; r < nr; ++r)
        for (i = 0; i < n; ++i) {
            wm_real s = 0;
            for (j = 0; j < n; ++j)
                s += k->Minv[i * n + j] * k->Ab[r * n + j];
            minv_at[i + r * n] = s;
        }
    /* R' = R + G M^-1 A^T */
    for (r = 0; r < nr; ++r)
        for (i = 0; i < ne; ++i) {
            wm_real s = k->R[i * nr + r];
            for (j = 0; j < n; ++j)
                s += k->G[i * n + j] * minv_at[j + r * n];
            rp[i + r * ne] = s;
        }
    /* D: a sliding wheel's force -N dir in its rows (2-D or longitudinal only), each castor's */
    for (i = 0; i < nr * nc; ++i)
        d[i] = 0;
    for (i = 0; i < mode->n_sliding; ++i) {
        const int *s = mode->sliding + 4 * i;
        if (s[2] >= 0) {
            d[s[1] + s[0] * nr] = -k->dir2[2 * s[3]];
            d[s[2] + s[0] * nr] = -k->dir2[2 * s[3] + 1];
        } else {
            d[s[1] + s[0] * nr] = -k->dir1[s[3]];
        }
    }
    for (i = 0; i < mode->n_castors; ++i) {
        const int *s = mode->castors + 4 * i;
        d[s[1] + s[0] * nr] = -k->dir_castor[2 * s[3]];
        d[s[2] + s[0] * nr] = -k->dir_castor[2 * s[3] + 1];
    }
    /* D W */
    for (j = 0; j < ne; ++j)
        for (r = 0; r < nr; ++r) {
            wm_real s = 0;
            for (c = 0; c < nc; ++c)
                s += d[r + c * nr] * k->W[c * ne + j];
            dw[r + j * nr] = s;
        }
    /* the Schur system, column-major m x m */
    for (j = 0; j < ne; ++j) {
        for (i = 0; i < ne; ++i) { /* I - R' D W */
            wm_real s = (i == j) ? 1 : 0;
            for (r = 0; r < nr; ++r)
                s -= rp[i + r * ne] * dw[r + j * nr];
            a[i + j * m] = s;
        }
        for (i = 0; i < nh; ++i) { /* A_H M^-1 A^T D W */
            const int h = mode->held[i];
            wm_real s = 0;
            for (r = 0; r < nr; ++r) {
                wm_real sh = 0; /* (A M^-1 A^T)[h, r] */
                for (c = 0; c < n; ++c)
                    sh += k->Ab[h * n + c] * minv_at[c + r * n];
                s += sh * dw[r + j * nr];
            }
            a[ne + i + j * m] = s;
        }
    }
    for (j = 0; j < nh; ++j) {
        const int hj = mode->held[j];
        for (i = 0; i < ne; ++i) /* -R' P */
            a[i + (ne + j) * m] = -rp[i + hj * ne];
        for (i = 0; i < nh; ++i) { /* A_H M^-1 A_H^T */
            const int h = mode->held[i];
            wm_real s = 0;
            for (c = 0; c < n; ++c)
                s += k->Ab[h * n + c] * minv_at[c + hj * n];
            a[ne + i + (ne + j) * m] = s;
        }
    }
    for (i = 0; i < ne; ++i) { /* b0 + G M^-1 f */
        wm_real s = k->b0[i];
        for (j = 0; j < n; ++j)
            s += k->G[i * n + j] * minv_f[j];
        z[i] = s;
    }
    for (i = 0; i < nh; ++i) { /* -A_H M^-1 f */
        const int h = mode->held[i];
        wm_real s = 0;
        for (c = 0; c < n; ++c)
            s -= k->Ab[h * n + c] * minv_f[c];
        z[ne + i] = s;
    }
    if (m > 0) {
        if (lu_factor(a, m, iwork) != 0)
            return -1;
        lu_solve(a, m, iwork, z);
    }
    /* Lambda = D W beta + P lambda; nu_dot = M^-1 f + M^-1 A^T Lambda; xdot = xdot0 + X nu_dot */
    for (r = 0; r < nr; ++r) {
        wm_real s = 0;
        for (j = 0; j < ne; ++j)
            s += dw[r + j * nr] * z[j];
        lam[r] = s;
    }
    for (i = 0; i < nh; ++i)
        lam[mode->held[i]] += z[ne + i];
    for (i = 0; i < n; ++i) {
        wm_real s = minv_f[i];
        for (r = 0; r < nr; ++r)
            s += minv_at[i + r * n] * lam[r];
        nu_dot[i] = s;
    }
    if (xdot) {
        for (i = 0; i < sz->nx; ++i) {
            wm_real s = k->xdot0[i];
            for (j = 0; j < n; ++j)
                s += k->X[i * n + j] * nu_dot[j];
            if (!WM_FINITE(s))
                return -1;
            xdot[i] = s;
        }
    }
    if (normal_load) {
        for (c = 0; c < nc; ++c) {
            wm_real s = 0;
            for (j = 0; j < ne; ++j)
                s += k->W[c * ne + j] * z[j];
            normal_load[c] = s;
        }
    }
    if (contact_force)
        for (r = 0; r < nr; ++r)
            contact_force[r] = lam[r];
    if (constraint_force)
        for (i = 0; i < nh; ++i)
            constraint_force[i] = z[ne + i];
    return 0;
}
