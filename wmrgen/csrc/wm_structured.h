/* wmrgen's structured mode solve: one contact mode's dynamics from a model's kernel.
 *
 * Part of the runtime (wmrgen/csrc/), compiled once, not generated per model.  A model's
 * generated kernel function (wmrgen_<model>_kernel: derive/contacts/kernels.py) gives the
 * pieces every contact mode shares; a mode is data (wm_mode_rows: its held rows and its
 * sliding contacts: the manifest's "structured" table).  The kernel has already eliminated
 * the body-frame accelerations (nu_dot = M_b^-1 (f + A_b^T Lambda), once for every mode), so a
 * mode's system is, in the loads' unknowns beta (N = W beta) and the held rows' forces lambda,
 *
 *     [ I - R_eff D W        -R_eff P    ] [ beta ]   [ b_free    ]
 *     [ delassus_H D W       delassus_HH ] [lambda] = [ -a_free_H ]
 *
 * with D the sliding contacts' friction directions in their rows and P the held rows'
 * selection; then Lambda = D W beta + P lambda, N = W beta and xdot = xdot_free, with X_A Lambda
 * added to the rates of the force states (the velocity rates: the others do not feel Lambda).
 *
 * delassus, R_eff and W depend on the parameters only (and b_free, a_free in some models): the
 * generated kernel_constants(p) gives them, the per-state kernel(x, u, p) the rest, and the solve
 * is split in two:
 *
 *   wm_mode_prepare (once per mode and parameter set): lambda eliminated by its Schur
 *     complement, lambda = -K^-1 (a_free_H + delassus_HS Lambda_S) with K = delassus_HH
 *     (A_H M_b^-1 A_H^T, symmetric positive definite; LU with partial pivoting), leaving
 *
 *         (I - Q_S D_S W) beta = b_free - q a_free_H,
 *         Q_S = R_eff_S - R_eff_H K^-1 delassus_HS,   q = R_eff_H K^-1,
 *
 *     with S the rows a friction force acts in (found once here, not per state).  It stores
 *     the mode as dense, zero-padded blocks over the model's sizes: q, per sliding place
 *     (a contact's direction in one row) Q_S[:, row] W[contact, :], -K^-1 [delassus_HS | I]
 *     in the held rows, the held rows' mask, and W (and b_free, a_free where they are constants):
 *     the constants need not be kept after it.
 *   wm_mode_eval (per state): I + sum over the sliding places of dir Q_S[:, row] W[contact, :]
 *     (n_eq x n_eq) solved by LU with partial pivoting (skipped where nothing slides: the
 *     system is I), then N, Lambda and xdot.  Its loops run over the model's sizes; compiled
 *     with them fixed (-DWM_N_EQ=n_eq -DWM_N_ROWS -DWM_N_CONTACTS -DWM_NX -DWM_N_FORCE, as a
 *     model's core build passes them) they unroll and the temporaries are local arrays (a call
 *     with other sizes returns -1); without, the sizes come from wm_sizes and the temporaries
 *     from work.
 *
 * Pivoting: largest |pivot| in its column, the first row on a tie; -1 on a zero pivot or a
 * non-finite result (xdot is tested through the sum of its entries, so an overflowing sum of
 * finite rates, |xdot| ~ 1e308 or 3e38 in float, counts too).  The kernel's matrices are
 * row-major, as every generated C function writes them.  C99; no heap, no static state;
 * reentrant.  wm_real is double, or float with -DWM_REAL_FLOAT (one source for both
 * precisions). */

#ifndef WM_STRUCTURED_H
#define WM_STRUCTURED_H

/* WM_STATIC: the solve included into one translation unit (a model's hybrid core does
 * #include "wm_structured.c" with its sizes fixed): wm_mode_prepare and wm_mode_eval become
 * static there (so two models, or both precisions, link together), and the size queries and
 * wm_mode_solve, which a core does not call, are left out.  Without it: a library of its own. */
#ifdef WM_STATIC
#define WM_API static
#else
#define WM_API
#endif

#ifdef WM_REAL_FLOAT
typedef float wm_real;
#else
typedef double wm_real;
#endif

typedef struct {
    int n_eq;       /* load-balance equations (columns of W) */
    int n_rows;     /* contact rows (rows of A_b) */
    int n_contacts; /* load-carrying contacts (rows of W) */
    int nx;         /* states */
    int n_force;    /* states whose rate depends on the row forces (rows of X_A) */
    const int *force_states; /* ... their indices */
} wm_sizes;

typedef struct {
    int n_held;
    const int *held;      /* n_held row indices */
    int n_sliding;
    const int *sliding;   /* per sliding wheel: contact, lon row, lateral row (-1: 1-D), wheel index */
    int n_castors;
    const int *castors;   /* per loaded castor: contact, x row, y row, castor index */
} wm_mode_rows;

/* The kernel's parameter-only outputs (the generated wmrgen_<model>_kernel_constants(p, ...):
 * matrices row-major), read by wm_mode_prepare only, once per parameter set.  b_free and a_free
 * are constants in some models (the derivation decides, by what they depend on): NULL here where
 * they depend on the state (then they are in wm_kernel_out). */
typedef struct {
    const wm_real *delassus, *R_eff, *W, *b_free, *a_free;
} wm_kernel_constants;

/* The kernel's per-state outputs (the generated wmrgen_<model>_kernel(x, u, p, ...) or its
 * two-stage _kernel_eval), read by wm_mode_eval; b_free and a_free NULL where they are in
 * wm_kernel_constants; dir_castor NULL without loaded castors. */
typedef struct {
    const wm_real *w, *dir2, *dir1, *dir_castor, *b_free, *a_free, *xdot_free, *X_A;
} wm_kernel_out;

/* A prepared mode: MODE_DATA wm_real entries and MODE_IDATA int entries (by the model's sizes,
 * for any of its modes: the data of every mode of a model can be prepared once and kept; it
 * holds what wm_mode_eval needs of the constants, which need not be kept). */
#define WM_MODE_DATA_SIZE(n_eq, n_rows, n_contacts) \
    ((n_eq) * (n_rows) + 2 * (n_contacts) * (n_eq) * (n_eq) + (n_rows) * (n_rows) + (n_rows) + \
     (n_contacts) * (n_eq) + (n_eq) + (n_rows))
#define WM_MODE_IDATA_SIZE(n_eq, n_rows, n_contacts) (4 + (n_rows) + 8 * (n_contacts))
/* Work space (wm_real entries, and int entries) of wm_mode_prepare and wm_mode_eval. */
#define WM_WORK_SIZE(n_eq, n_rows, n_contacts) \
    (2 * (n_rows) * (n_rows) + (n_eq) * ((n_rows) + (n_eq) + 1) + 3 * (n_contacts) + 3 * (n_rows) + 1)
#define WM_IWORK_SIZE(n_eq, n_rows) (3 * (n_rows) + 1 + (n_eq))

#ifndef WM_STATIC
int wm_work_size(const wm_sizes *sz);
int wm_iwork_size(const wm_sizes *sz);
int wm_mode_data_size(const wm_sizes *sz);
int wm_mode_idata_size(const wm_sizes *sz);
#endif

/* A mode's parameter-only data (data, idata) from the kernel's constants.
 * Returns 0, or -1 where a pivot is zero or a result is not finite. */
WM_API int wm_mode_prepare(const wm_sizes *sz, const wm_kernel_constants *kc, const wm_mode_rows *mode, wm_real *data,
                    int *idata, wm_real *work, int *iwork);

/* A prepared mode at a state: xdot (nx), normal_load (n_contacts), contact_force (n_rows),
 * constraint_force (n_held, in the mode's held order); any output may be NULL.  k must come
 * from the parameters data was prepared with; xdot may be k->xdot_free (the kernel writing
 * into xdot, completed in place: no copy).  Returns 0, or -1 where a pivot is zero or a
 * result is not finite. */
WM_API int wm_mode_eval(const wm_sizes *sz, const wm_kernel_out *k, const wm_real *data, const int *idata, wm_real *xdot,
                 wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                 int *iwork);

/* wm_mode_prepare then wm_mode_eval, in one call (data and idata in the caller's work:
 * WM_SOLVE_WORK_SIZE and WM_SOLVE_IWORK_SIZE entries). */
#define WM_SOLVE_WORK_SIZE(n_eq, n_rows, n_contacts) \
    (WM_WORK_SIZE(n_eq, n_rows, n_contacts) + WM_MODE_DATA_SIZE(n_eq, n_rows, n_contacts))
#define WM_SOLVE_IWORK_SIZE(n_eq, n_rows, n_contacts) \
    (WM_IWORK_SIZE(n_eq, n_rows) + WM_MODE_IDATA_SIZE(n_eq, n_rows, n_contacts))
#ifndef WM_STATIC
int wm_solve_work_size(const wm_sizes *sz);
int wm_solve_iwork_size(const wm_sizes *sz);
int wm_mode_solve(const wm_sizes *sz, const wm_kernel_constants *kc, const wm_kernel_out *k,
                  const wm_mode_rows *mode, wm_real *xdot,
                  wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                  int *iwork);
#endif

#endif
