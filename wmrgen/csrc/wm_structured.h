/* wmrgen's structured mode solve: one contact mode's dynamics from a model's kernel.
 *
 * Part of the runtime (wmrgen/csrc/), compiled once, not generated per model.  A model's
 * generated kernel function (wmrgen_<model>_kernel: derive/contacts/kernels.py) gives the
 * pieces every contact mode shares; a mode is data (wm_mode_rows: its held rows and its
 * sliding contacts: the manifest's "structured" table).  wm_mode_solve eliminates the
 * row forces' system.  The kernel has already eliminated the body-frame accelerations
 * (nu_dot = M_b^-1 (f + A_b^T Lambda), once for every mode), so a mode's system is, in the
 * loads' unknowns beta (N = W beta) and the held rows' forces lambda,
 *
 *     [ I - R_eff D W        -R_eff P    ] [ beta ]   [ b_free    ]
 *     [ delassus_H D W       delassus_HH ] [lambda] = [ -a_free_H ]
 *
 * with D the sliding contacts' friction directions in their rows and P the held rows'
 * selection; then Lambda = D W beta + P lambda, N = W beta and xdot = xdot_free, with X_A Lambda
 * added to the rates of the force states (the velocity rates: the others do not feel Lambda).
 * Dense LU with partial pivoting (ties: the first row) of the (n_eq + held) system; the
 * products skip the rows no contact force acts in.  The kernel's matrices are row-major,
 * as every generated C function writes them.
 *
 * C99; no heap, no static state; reentrant.  wm_real is double, or float with
 * -DWM_REAL_FLOAT (one source for both precisions). */

#ifndef WM_STRUCTURED_H
#define WM_STRUCTURED_H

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

/* The kernel's outputs (matrices row-major). */
typedef struct {
    const wm_real *w, *dir2, *dir1, *dir_castor, *b_free, *a_free, *xdot_free, *delassus, *R_eff, *X_A, *W;
} wm_kernel_out;

/* Work space (wm_real entries, and int entries) wm_mode_solve needs for these sizes. */
#define WM_WORK_SIZE(n_eq, n_rows, n_contacts) \
    ((n_rows) * (n_eq) + ((n_eq) + (n_rows)) * ((n_eq) + (n_rows)) + ((n_eq) + (n_rows)) + (n_rows))
#define WM_IWORK_SIZE(n_eq, n_rows) ((n_eq) + 2 * (n_rows))

int wm_work_size(const wm_sizes *sz);
int wm_iwork_size(const wm_sizes *sz);

/* xdot (nx), normal_load (n_contacts), contact_force (n_rows), constraint_force (n_held);
 * any output may be NULL.  Returns 0, or -1 where a pivot is zero or a result is not finite. */
int wm_mode_solve(const wm_sizes *sz, const wm_kernel_out *k, const wm_mode_rows *mode, wm_real *xdot,
                  wm_real *normal_load, wm_real *contact_force, wm_real *constraint_force, wm_real *work,
                  int *iwork);

#endif
