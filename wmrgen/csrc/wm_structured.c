/* wmrgen's structured mode solve (see wm_structured.h).  Part of the runtime, compiled once. */

#include "wm_structured.h"

/* The model's sizes: fixed at compile time where WM_N_EQ is given (with WM_N_ROWS,
 * WM_N_CONTACTS, WM_NX and WM_N_FORCE: then the loops of the
 * per-state evaluation have known trip counts, the compiler unrolls them and keeps the
 * temporaries in registers; a call with other sizes returns -1), else read from wm_sizes. */
#ifdef WM_N_EQ
#define SZ_EQ(sz) WM_N_EQ
#define SZ_ROWS(sz) WM_N_ROWS
#define SZ_CONTACTS(sz) WM_N_CONTACTS
#define SZ_NX(sz) WM_NX
#define SZ_FORCE(sz) WM_N_FORCE
#define SIZES_DIFFER(sz) \
    ((sz)->n_eq != WM_N_EQ || (sz)->n_rows != WM_N_ROWS || (sz)->n_contacts != WM_N_CONTACTS || \
     (sz)->nx != WM_NX || (sz)->n_force != WM_N_FORCE)
#else
#define SZ_EQ(sz) ((sz)->n_eq)
#define SZ_ROWS(sz) ((sz)->n_rows)
#define SZ_CONTACTS(sz) ((sz)->n_contacts)
#define SZ_NX(sz) ((sz)->nx)
#define SZ_FORCE(sz) ((sz)->n_force)
#define SIZES_DIFFER(sz) 0
#endif

#define WM_ABS(v) ((v) < 0 ? -(v) : (v))
#define WM_FINITE(v) ((v) - (v) == 0) /* false for NaN and +-Inf */

/* A friction direction's source: dir2, dir1, dir_castor (none: the contact does not slide in
 * this place). */
#define KIND_DIR2 0
#define KIND_DIR1 1
#define KIND_CASTOR 2
#define KIND_NONE 3

/* idata: the held rows (n_rows places), the places a friction force acts in (contact c's
 * direction j = 0, 1: place 2 c + j) while preparing, then the ones that do (np of them),
 * PLACE entries each: its direction's kind and index, its row, its contact. */
#define ID_NH 0
#define ID_NP 1
#define ID_FREE0 2 /* 1: the first balance equation (the vertical one) does not feel the friction forces */
#define ID_F0 3 /* the first force state where they are contiguous, else -1 */
#define ID_HELD 4
#define ID_PLACES(nr) (ID_HELD + (nr))
#define PLACE 4

/* data: q (nh x n_eq: q^T, q = R_H K^-1), pw (per place that slides, n_eq x n_eq:
 * Q_S[:, its row] W[c, :]), kh (n_rows x n_rows: -K^-1 [delassus_HS | I] in the held rows),
 * hmask (n_rows: 1 in the held rows), then copies of the constants the per-state evaluation
 * reads: W, b_free and a_free (zero where they depend on the state). */
#define D_PW(ne, nr) ((ne) * (nr))
#define D_KH(ne, nr, nc) (D_PW(ne, nr) + 2 * (nc) * (ne) * (ne))
#define D_HMASK(ne, nr, nc) (D_KH(ne, nr, nc) + (nr) * (nr))
#define D_W(ne, nr, nc) (D_HMASK(ne, nr, nc) + (nr))       /* W (n_contacts x n_eq) */
#define D_BFREE(ne, nr, nc) (D_W(ne, nr, nc) + (nc) * (ne)) /* b_free (n_eq), where it is constant */
#define D_AFREE(ne, nr, nc) (D_BFREE(ne, nr, nc) + (ne))    /* a_free (n_rows), where it is constant */
#define D_END(ne, nr, nc) (D_AFREE(ne, nr, nc) + (nr))

/* The pivot row of column k of the column-major a (leading dimension lda) below row k: the
 * largest |entry|, the first row on a tie (the one rule of both factorizations).  best: its
 * magnitude. */
static int pivot_row(const wm_real *a, int m, int lda, int k, wm_real *best)
{
    int i, p = k;
    *best = WM_ABS(a[k + k * lda]);
    for (i = k + 1; i < m; ++i) {
        wm_real v = WM_ABS(a[i + k * lda]);
        if (v > *best) {
            *best = v;
            p = i;
        }
    }
    return p;
}

/* In-place LU with partial pivoting of the m x m column-major a: the largest |pivot|,
 * the first row on a tie.  -1 on a zero or non-finite pivot. */
static int lu_factor(wm_real *a, int m, int *piv)
{
    int i, j, k;
    for (k = 0; k < m; ++k) {
        wm_real best;
        const int p = pivot_row(a, m, m, k, &best);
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

/* x := a^-1 x for the m x m column-major a (leading dimension lda), LU with partial pivoting
 * as lu_factor (the same rule), a's factors not kept: the per-state solve (a function of its
 * own, that the compiler inlines and, with the sizes fixed, unrolls). */
static int lu_solve_once(wm_real *a, int m, int lda, wm_real *x)
{
    int i, j, k;
    for (k = 0; k < m; ++k) {
        wm_real best;
        const int p = pivot_row(a, m, lda, k, &best);
        if (!(best > 0) || !WM_FINITE(best))
            return -1;
        if (p != k) {
            wm_real t;
            for (j = k; j < m; ++j) {
                t = a[k + j * lda];
                a[k + j * lda] = a[p + j * lda];
                a[p + j * lda] = t;
            }
            t = x[k];
            x[k] = x[p];
            x[p] = t;
        }
        for (i = k + 1; i < m; ++i) {
            wm_real l = a[i + k * lda] / a[k + k * lda];
            for (j = k + 1; j < m; ++j)
                a[i + j * lda] -= l * a[k + j * lda];
            x[i] -= l * x[k];
        }
    }
    for (i = m - 1; i >= 0; --i) {
        for (j = i + 1; j < m; ++j)
            x[i] -= a[i + j * lda] * x[j];
        x[i] /= a[i + i * lda];
    }
    return 0;
}

#ifndef WM_STATIC /* (the size queries: not in a core that includes this file) */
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
#endif

/* A contact's friction direction j in a row.  -1 past the sizes or where the place is taken. */
static int put_place(const wm_sizes *sz, int *idata, int contact, int j, int row, int kind, int index)
{
    const int nr = sz->n_rows, nc = sz->n_contacts;
    int *p = idata + ID_PLACES(nr) + PLACE * (2 * contact + j);
    if (row < 0 || row >= nr || contact < 0 || contact >= nc || p[0] != KIND_NONE)
        return -1;
    p[0] = kind;
    p[1] = index;
    p[2] = row;
    p[3] = contact;
    return 0;
}

WM_API int wm_mode_prepare(const wm_sizes *sz, const wm_kernel_constants *k, const wm_mode_rows *mode, wm_real *data,
                    int *idata, wm_real *work, int *iwork)
{
    const int ne = sz->n_eq, nr = sz->n_rows, nc = sz->n_contacts, nh = mode->n_held;
    int *places = idata + ID_PLACES(nr), *held = idata + ID_HELD;
    int *active = iwork, *piv = iwork + nr, *slot_of = iwork + 2 * nr; /* slot_of: n_rows + 1 */
    wm_real *qh = data, *pw = data + D_PW(ne, nr), *kh = data + D_KH(ne, nr, nc), *hmask = data + D_HMASK(ne, nr, nc);
    wm_real *kk = work, *km = kk + nr * nr, *ra = km + nr * nr, total = 0;
    int ns = 0, na, np = 0, i, j, a, g, c, status = 0;

    if (SIZES_DIFFER(sz) || nh < 0 || nh > nr)
        return -1;
    for (i = 0; i < 2 * nc; ++i)
        places[PLACE * i] = KIND_NONE;
    for (i = 0; i < mode->n_sliding; ++i) {
        const int *s = mode->sliding + 4 * i;
        if (s[2] >= 0) {
            status |= put_place(sz, idata, s[0], 0, s[1], KIND_DIR2, 2 * s[3]);
            status |= put_place(sz, idata, s[0], 1, s[2], KIND_DIR2, 2 * s[3] + 1);
        } else {
            status |= put_place(sz, idata, s[0], 0, s[1], KIND_DIR1, s[3]);
        }
    }
    for (i = 0; i < mode->n_castors; ++i) {
        const int *s = mode->castors + 4 * i;
        status |= put_place(sz, idata, s[0], 0, s[1], KIND_CASTOR, 2 * s[3]);
        status |= put_place(sz, idata, s[0], 1, s[2], KIND_CASTOR, 2 * s[3] + 1);
    }
    if (status != 0)
        return -1;
    for (i = 0; i < 2 * nc; ++i) /* the places that slide, in order, to the front */
        if (places[PLACE * i] != KIND_NONE) {
            for (j = 0; j < PLACE; ++j)
                places[PLACE * np + j] = places[PLACE * i + j];
            ++np;
        }
    idata[ID_NP] = np;
    idata[ID_FREE0] = 0;
    idata[ID_F0] = sz->n_force > 0 ? sz->force_states[0] : -1;
    for (i = 1; i < sz->n_force; ++i)
        if (sz->force_states[i] != sz->force_states[0] + i)
            idata[ID_F0] = -1;
    /* the active rows: the sliding ones (once each: two wheels of one axle share its lateral
     * row), then the held ones in the mode's order */
    for (i = 0; i <= nr; ++i)
        slot_of[i] = -1;
    for (i = 0; i < np; ++i) {
        const int r = places[PLACE * i + 2];
        if (slot_of[r] < 0) {
            slot_of[r] = ns;
            active[ns++] = r;
        }
    }
    for (i = 0; i < nh; ++i) {
        const int h = mode->held[i];
        if (h < 0 || h >= nr || slot_of[h] >= 0 || ns + i >= nr) /* a row is held once, and never slides */
            return -1;
        slot_of[h] = ns + i;
        active[ns + i] = h;
        held[i] = h;
    }
    na = ns + nh;
    idata[ID_NH] = nh;

    /* km = -K^-1 [delassus_HS | I] (nh x na): K = delassus_HH's LU (column-major), then na solves */
    if (nh > 0) {
        for (j = 0; j < nh; ++j)
            for (i = 0; i < nh; ++i)
                kk[i + j * nh] = k->delassus[active[ns + i] * nr + active[ns + j]];
        for (i = 0; i < nh; ++i)
            for (a = 0; a < na; ++a)
                km[i * na + a] = a < ns ? -k->delassus[active[ns + i] * nr + active[a]] : (wm_real)(a == ns + i ? -1 : 0);
        if (lu_factor(kk, nh, piv) != 0)
            return -1;
        for (a = 0; a < na; ++a)
            lu_solve(kk, nh, piv, km + a, na);
    }
    /* ra = [Q_S | q] (n_eq x na): Q_S = R_S + R_H km_S, q = -R_H km_H */
    for (i = 0; i < ne; ++i) {
        const wm_real *r = k->R_eff + i * nr;
        for (a = 0; a < na; ++a) {
            wm_real s = a < ns ? r[active[a]] : 0;
            for (g = 0; g < nh; ++g)
                s += r[active[ns + g]] * km[g * na + a];
            ra[i * na + a] = a < ns ? s : -s;
        }
    }
    /* the dense, zero-padded forms the per-state evaluation reads */
    for (i = 0; i < D_KH(ne, nr, nc); ++i)
        qh[i] = 0;
    for (i = 0; i < nr * nr; ++i)
        kh[i] = 0;
    for (i = 0; i < nr; ++i)
        hmask[i] = 0;
    for (g = 0; g < nh; ++g) {
        for (i = 0; i < ne; ++i)
            qh[g * ne + i] = ra[i * na + ns + g];
        for (a = 0; a < na; ++a)
            kh[active[ns + g] * nr + active[a]] = km[g * na + a];
        hmask[active[ns + g]] = 1;
    }
    for (c = 0; c < np; ++c) { /* (I - Q_S D_S W) = I + sum over places of d Q_S[:, row] W[contact, :] */
        const int *t = places + PLACE * c, s = slot_of[t[2]];
        wm_real *p = pw + c * ne * ne;
        for (i = 0; i < ne; ++i)
            for (j = 0; j < ne; ++j)
                p[i * ne + j] = ra[i * na + s] * k->W[t[3] * ne + j];
    }
    /* the first equation free of the friction forces (its row of I - Q_S D_S W is e_0 in every
     * state): beta_0 is its right-hand side, and the others form the system */
    idata[ID_FREE0] = 1;
    for (c = 0; c < np; ++c)
        for (j = 0; j < ne; ++j)
            idata[ID_FREE0] &= pw[c * ne * ne + j] == 0;
    for (i = 0; i < nc * ne; ++i)
        data[D_W(ne, nr, nc) + i] = k->W[i];
    for (i = 0; i < ne; ++i)
        data[D_BFREE(ne, nr, nc) + i] = k->b_free ? k->b_free[i] : 0;
    for (i = 0; i < nr; ++i)
        data[D_AFREE(ne, nr, nc) + i] = k->a_free ? k->a_free[i] : 0;
    for (i = 0; i < D_END(ne, nr, nc); ++i) /* (the unused entries zero) */
        total += data[i] * 0;
    return WM_FINITE(total) ? 0 : -1;
}

WM_API int wm_mode_eval(const wm_sizes *sz, const wm_kernel_out *k, const wm_real *data, const int *idata, wm_real *xdot,
                 wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                 int *iwork)
{
    const int ne = SZ_EQ(sz), nr = SZ_ROWS(sz), nc = SZ_CONTACTS(sz), nf = SZ_FORCE(sz), nx = SZ_NX(sz);
    const int nh = idata[ID_NH], np = idata[ID_NP], *held = idata + ID_HELD, *places = idata + ID_PLACES(nr);
    const wm_real *qh = data, *pw = data + D_PW(ne, nr), *kh = data + D_KH(ne, nr, nc);
    const wm_real *hmask = data + D_HMASK(ne, nr, nc), *W = data + D_W(ne, nr, nc);
    const wm_real *a_free = k->a_free ? k->a_free : data + D_AFREE(ne, nr, nc);
    const wm_real *b_free = k->b_free ? k->b_free : data + D_BFREE(ne, nr, nc);
    const int r0 = idata[ID_FREE0]; /* 1: the first row of the load system is free of friction */
    const int f0 = idata[ID_F0];
    const wm_real *source[3];
#ifdef WM_N_EQ /* the temporaries in local arrays of fixed size: registers, once unrolled */
    wm_real beta[WM_N_EQ], d[2 * WM_N_CONTACTS], b[WM_N_EQ * WM_N_EQ], n[WM_N_CONTACTS], ls[WM_N_ROWS],
        v[WM_N_ROWS], lam[WM_N_ROWS], f[WM_N_FORCE];
#else
    wm_real *beta = work;     /* n_eq: the right-hand side, then beta */
    wm_real *d = beta + ne;   /* 2 n_contacts: the places' directions */
    wm_real *b = d + 2 * nc;  /* n_eq x n_eq, column-major: I - Q_S D_S W */
    wm_real *n = b + ne * ne; /* n_contacts: N = W beta */
    wm_real *ls = n + nc;     /* n_rows: Lambda_S */
    wm_real *v = ls + nr;     /* n_rows: [Lambda_S, a_free_H] by row */
    wm_real *lam = v + nr;    /* n_rows: Lambda */
#endif
    wm_real total = 0;        /* non-finite when a result is (one test, not one per entry) */
    int i, j, c, g;

    (void)iwork; /* (kept in the signature: the same work space as wm_mode_prepare's) */
#ifdef WM_N_EQ
    (void)work;
#endif
    if (SIZES_DIFFER(sz))
        return -1;
    source[KIND_DIR2] = k->dir2;
    source[KIND_DIR1] = k->dir1;
    source[KIND_CASTOR] = k->dir_castor;
    for (i = 0; i < ne; ++i) /* b_free - q a_free_H */
        beta[i] = b_free[i];
    for (g = 0; g < nh; ++g) {
        const wm_real ag = a_free[held[g]], *qg = qh + g * ne;
        for (i = 0; i < ne; ++i)
            beta[i] -= qg[i] * ag;
    }
    if (np > 0) { /* (no contact slides: the system is I, beta its right-hand side) */
        for (i = 0; i < ne * ne; ++i) /* I + sum over the places of d pw, column-major */
            b[i] = (wm_real)(i % (ne + 1) == 0 ? 1 : 0);
        /* rows 1.., then row 0 only where it feels friction (else it is e_0: not summed); the
         * loops keep fixed trip counts.  The places' directions gathered on the way. */
        for (c = 0; c < np; ++c) {
            const int *t = places + PLACE * c;
            const wm_real dc = source[t[0]][t[1]], *p = pw + c * ne * ne;
            d[c] = dc;
            for (i = 1; i < ne; ++i)
                for (j = 0; j < ne; ++j)
                    b[i + j * ne] += dc * p[i * ne + j];
        }
        if (!r0)
            for (c = 0; c < np; ++c)
                for (j = 0; j < ne; ++j)
                    b[j * ne] += d[c] * pw[c * ne * ne + j];
        if (r0) {
            for (i = 1; i < ne; ++i)
                beta[i] -= b[i] * beta[0];
            /* (ne > 1: with one balance equation nothing is left, and b + 1 + ne is out of bounds) */
            if (ne > 1 && lu_solve_once(b + 1 + ne, ne - 1, ne, beta + 1) != 0)
                return -1;
        } else if (lu_solve_once(b, ne, ne, beta) != 0) {
            return -1;
        }
    }
    for (c = 0; c < nc; ++c) {
        wm_real s = 0;
        for (j = 0; j < ne; ++j)
            s += W[c * ne + j] * beta[j];
        n[c] = s;
    }
    if (normal_load || !xdot) /* (the finite tests: of the results asked for) */
        for (c = 0; c < nc; ++c)
            total += n[c] * 0;
    if (normal_load)
        for (c = 0; c < nc; ++c)
            normal_load[c] = n[c];
    /* Lambda_S = -d N, then Lambda = Lambda_S + (in the held rows) -K^-1 (delassus_HS Lambda_S + a_free_H) */
    for (i = 0; i < nr; ++i)
        ls[i] = 0;
    for (c = 0; c < np; ++c) {
        const int *t = places + PLACE * c;
        ls[t[2]] -= d[c] * n[t[3]];
    }
    if (nh > 0) {
        for (i = 0; i < nr; ++i)
            v[i] = ls[i] + hmask[i] * a_free[i];
        for (i = 0; i < nr; ++i) { /* (kh is zero but in the held rows) */
            wm_real s = ls[i];
            for (j = 0; j < nr; ++j)
                s += kh[i * nr + j] * v[j];
            lam[i] = s;
        }
    } else {
        for (i = 0; i < nr; ++i)
            lam[i] = ls[i];
    }
    if (contact_force || constraint_force || !xdot)
        for (i = 0; i < nr; ++i)
            total += lam[i] * 0;
    if (xdot) {
        const wm_real *xa = k->X_A;
        wm_real sum = 0; /* non-finite when an entry is (or where their sum overflows: no dynamics) */
        if (xdot != k->xdot_free) /* (the kernel may have written xdot_free into xdot) */
            for (i = 0; i < nx; ++i)
                xdot[i] = k->xdot_free[i];
#ifdef WM_N_EQ
        for (i = 0; i < nf; ++i) { /* the force states: X_A Lambda (all read before xdot is written) */
            wm_real s = 0;
            for (j = 0; j < nr; ++j)
                s += xa[i * nr + j] * lam[j];
            f[i] = s;
        }
        if (f0 >= 0) /* (contiguous force states: no index to load) */
            for (i = 0; i < nf; ++i)
                xdot[f0 + i] += f[i];
        else
            for (i = 0; i < nf; ++i)
                xdot[sz->force_states[i]] += f[i];
#else
        for (i = 0; i < nf; ++i) { /* the force states: X_A Lambda */
            wm_real s = 0;
            for (j = 0; j < nr; ++j)
                s += xa[i * nr + j] * lam[j];
            xdot[f0 >= 0 ? f0 + i : sz->force_states[i]] += s;
        }
#endif
        for (i = 0; i < nx; ++i)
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
            constraint_force[i] = lam[held[i]];
    return 0;
}

#ifndef WM_STATIC
int wm_mode_solve(const wm_sizes *sz, const wm_kernel_constants *kc, const wm_kernel_out *k,
                  const wm_mode_rows *mode, wm_real *xdot, wm_real *normal_load, wm_real *contact_force,
                  wm_real *constraint_force, wm_real *work, int *iwork)
{
    wm_real *data = work + wm_work_size(sz);
    int *idata = iwork + wm_iwork_size(sz);
    if (wm_mode_prepare(sz, kc, mode, data, idata, work, iwork) != 0)
        return -1;
    return wm_mode_eval(sz, k, data, idata, xdot, normal_load, contact_force, constraint_force, work, iwork);
}
#endif
