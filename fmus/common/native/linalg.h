/*
 * linalg.h: the small dense linear algebra of the native FMUs.
 *
 * What the controller and estimator FMUs compute at initialisation (the LQG
 * design: two continuous algebraic Riccati equations) and when the host's
 * communication step is known (the sampled Kalman filter: e^{A h}, Van Loan's
 * Q_d and a discrete algebraic Riccati equation), without Python, LAPACK or
 * the heap.
 *
 * Conventions
 *   - Matrices are row-major arrays of double: element (i, j) of an r x c
 *     matrix a is a[i*c + j].  Sizes are ints.
 *   - Every function but la_matmul and la_status_text returns an int status from LaStatus.
 *     On any status other than LA_OK the output arguments are left unchanged
 *     (exceptions: la_lu_factor, whose in-place matrix is then unspecified,
 *     and la_lu_solve / la_solve when the result overflows, LA_NOT_FINITE).
 *   - No heap, no global or static mutable state, no I/O: the functions are
 *     re-entrant and thread-safe as long as each thread passes its own
 *     LaWorkspace.  Whatever does not fit in a few hundred bytes of stack
 *     comes from the caller's LaWorkspace (keep one in the instance,
 *     allocated once; it needs no initialisation and holds nothing between
 *     calls).
 *   - Outputs may alias inputs for la_inverse, la_expm, la_care and la_dare
 *     (the result is assembled in the workspace and copied out last).  The
 *     matrix product la_matmul must not alias.
 *
 * References for the methods are in linalg.c.
 */
#ifndef AUV_LINALG_H
#define AUV_LINALG_H

#include <stddef.h>

/* Internal to the FMU's shared library, like model.h: two native FMUs in one process must not bind each
 * other's la_* functions.  A test harness that loads the library with dlopen defines LA_EXPORT_SYMBOLS. */
#if defined(__GNUC__) && !defined(_WIN32) && !defined(LA_EXPORT_SYMBOLS)
#pragma GCC visibility push(hidden)
#define LA_VISIBILITY_PUSHED 1
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* Largest general matrix (la_solve, la_inverse, la_expm, la_is_hurwitz, la_is_schur): 16, the Van Loan
 * block matrix [[-A, Q], [0, A^T]] of an 8-state model. */
#define LA_MAX_N 16
/* Largest state dimension n, and input dimension m, of la_care / la_dare (their Hamiltonian is 2n x 2n). */
#define LA_MAX_RICCATI 8
/* Unknowns of the Kronecker-form Lyapunov / Stein equation of the Newton refinement steps. */
#define LA_MAX_KRON (LA_MAX_RICCATI * LA_MAX_RICCATI)
/* Number of LA_MAX_N x LA_MAX_N scratch matrices in a workspace. */
#define LA_WS_MATRICES 12

typedef enum {
    LA_OK = 0,
    LA_SINGULAR,         /* a matrix to factor or invert is singular to working precision */
    LA_NO_CONVERGENCE,   /* an iteration did not converge within its cap */
    LA_NOT_STABILISING,  /* no stabilising Riccati solution exists, or the one found does not stabilise */
    LA_TOO_LARGE,        /* a dimension is above LA_MAX_N / LA_MAX_RICCATI */
    LA_NOT_FINITE,       /* an input or a result has a NaN or an infinity */
    LA_BAD_ARGUMENT      /* a dimension below 1 or a NULL pointer */
} LaStatus;

/* Scratch memory of one caller (58112 bytes with the limits above).  Its contents mean nothing between
 * calls, and it needs no initialisation. */
typedef struct LaWorkspace {
    double mat[LA_WS_MATRICES][LA_MAX_N * LA_MAX_N];
    double kron[LA_MAX_KRON * LA_MAX_KRON];
    double vec[LA_MAX_KRON];
    int piv[LA_MAX_KRON];
} LaWorkspace;

/* A short English phrase for a status ("ok", "singular matrix", ...); never NULL. */
const char *la_status_text(int status);

/* LU factorisation with partial pivoting, in place: P A = L U, L unit lower triangular below the diagonal,
 * U on and above it; piv[k] is the row exchanged with row k at step k (n entries).  Any n >= 1.
 * LA_SINGULAR when a pivot is at most n * DBL_EPSILON * max|a_ij| (singular to working precision). */
int la_lu_factor(int n, double *a, int *piv);

/* b (n x nrhs, row-major) <- A^-1 b from the factors of la_lu_factor. */
int la_lu_solve(int n, const double *lu, const int *piv, int nrhs, double *b);

/* b (n x nrhs) <- a^-1 b, a (n x n, n <= LA_MAX_N) untouched. */
int la_solve(int n, const double *a, int nrhs, double *b, LaWorkspace *ws);

/* out <- a^-1 (n <= LA_MAX_N); out may be a. */
int la_inverse(int n, const double *a, double *out, LaWorkspace *ws);

/* c (n x m) = a (n x k) b (k x m); c must not alias a or b.  k = 0 gives c = 0. */
void la_matmul(int n, int k, int m, const double *a, const double *b, double *c);

/* out <- e^a (n <= LA_MAX_N) by scaling and squaring with the Pade approximant of degree 3, 5, 7, 9 or 13
 * chosen by the 1-norm (Higham 2005), after a trace shift when it lowers the norm; out may be a.
 * LA_NOT_FINITE if e^a overflows. */
int la_expm(int n, const double *a, double *out, LaWorkspace *ws);

/* The stabilising solution X (n x n, symmetric) of the continuous algebraic Riccati equation
 *     A^T X + X A - X B R^-1 B^T X + Q = 0,
 * A n x n, B n x m, Q n x n symmetric positive semi-definite, R m x m symmetric positive definite,
 * n, m <= LA_MAX_RICCATI: the equation of scipy.linalg.solve_continuous_are(A, B, Q, R).  Only the
 * symmetric parts of Q and R are used.  LA_SINGULAR if R is not positive definite; LA_NOT_STABILISING /
 * LA_NO_CONVERGENCE if there is no stabilising solution (an unstabilisable or undetectable mode, a
 * Hamiltonian eigenvalue on or within rounding of the imaginary axis).  A solution is returned only if
 * its residual is at rounding level and its closed loop A - B R^-1 B^T X has every pole left of
 * -1e-6 * (its largest pole modulus): a design spanning more than six decades is refused. */
int la_care(int n, int m, const double *A, const double *B, const double *Q, const double *R, double *X,
            LaWorkspace *ws);

/* The stabilising solution X (n x n, symmetric) of the discrete algebraic Riccati equation
 *     X = A^T X A - A^T X B (R + B^T X B)^-1 B^T X A + Q,
 * the equation of scipy.linalg.solve_discrete_are(A, B, Q, R); same conditions and statuses as la_care
 * (an eigenvalue on the unit circle instead of the imaginary axis; the closed loop
 * A - B (R + B^T X B)^-1 B^T X A must have a spectral radius below 1 - 1e-6). */
int la_dare(int n, int m, const double *A, const double *B, const double *Q, const double *R, double *X,
            LaWorkspace *ws);

/* LA_OK if every eigenvalue of A (n x n, n <= LA_MAX_N) has a real part below -n * DBL_EPSILON * ||A||_F,
 * LA_NOT_STABILISING otherwise (see linalg.c for the method and the tolerance); LA_NO_CONVERGENCE in the
 * unlikely event that the QR iteration does not converge. */
int la_is_hurwitz(int n, const double *A, LaWorkspace *ws);

/* LA_OK if every eigenvalue of A has a modulus below 1 - n * DBL_EPSILON * max(1, ||A||_F),
 * LA_NOT_STABILISING otherwise. */
int la_is_schur(int n, const double *A, LaWorkspace *ws);

#ifdef __cplusplus
}
#endif

#ifdef LA_VISIBILITY_PUSHED
#pragma GCC visibility pop
#undef LA_VISIBILITY_PUSHED
#endif

#endif /* AUV_LINALG_H */
