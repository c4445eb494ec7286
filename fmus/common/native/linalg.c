/*
 * linalg.c: dense linear algebra for the native FMUs (see linalg.h for the conventions).
 *
 * Methods, and why they were chosen
 *
 *   LU            Gaussian elimination with partial pivoting (Golub & Van Loan, Matrix Computations,
 *                 3rd ed., 1996, Alg. 3.4.1): backward stable in practice, and the only factorisation the
 *                 rest needs.  The public la_lu_factor calls a pivot below n eps max|a_ij| singular (the
 *                 matrix is then within ~n^2 eps ||A|| of a singular one: an answer would be noise); the
 *                 internal uses (sign iteration, Pade denominator, Kronecker systems) only refuse an exact
 *                 zero, since their matrices may legitimately be ill-conditioned on the way.
 *
 *   la_expm       Scaling and squaring with diagonal Pade approximants, N. J. Higham, "The scaling and
 *                 squaring method for the matrix exponential revisited", SIAM J. Matrix Anal. Appl. 26(4),
 *                 2005, Algorithm 2.3: the degree m in {3, 5, 7, 9, 13} and the number of squarings s are
 *                 chosen from ||A||_1 and the thresholds theta_m of that paper, so that the backward error
 *                 of r_m(2^-s A)^(2^s) is below the unit roundoff; degree 13 is evaluated with 6 matrix
 *                 products by the paper's splitting.  With the trace shift of the paper's Sec. 5 when it
 *                 lowers the norm (it removes the cancellation of strongly negative spectra).
 *
 *   la_care       The matrix sign function of the Hamiltonian H = [[A, -G], [-Q, -A^T]], G = B R^-1 B^T,
 *                 by Newton's iteration Z <- (c Z + (c Z)^-1) / 2 with determinant scaling
 *                 c = |det Z|^(-1/2n) (R. Byers, "Solving the algebraic Riccati equation with the matrix
 *                 sign function", Linear Algebra Appl. 85, 1987; J. D. Gardiner & A. J. Laub, "A
 *                 generalization of the matrix-sign-function solution for algebraic Riccati equations",
 *                 Int. J. Control 44, 1986).  sign(H) = -I on the stable invariant subspace range [I; X],
 *                 so (sign(H) + I) [I; X] = 0, i.e. [W12; W22 + I] X = -[W11 + I; W21], which is solved in
 *                 the least-squares sense by Householder QR (2n equations, n unknowns per column: the
 *                 overdetermined form uses all of W and is the better conditioned one).  The sign
 *                 function needs no eigenvalue ordering, which makes it robust for small dense problems;
 *                 its accuracy is limited by the conditioning of the inversions, so the result is then
 *                 refined by Newton's method in defect-correction form (D. L. Kleinman, "On an iterative
 *                 technique for Riccati equation computations", IEEE Trans. Automat. Control 13, 1968):
 *                 (A - G X)^T D + D (A - G X) = -Res(X), X <- X + D, which converges quadratically from
 *                 any stabilising X and brings the residual to rounding level.  The Lyapunov equation is
 *                 solved in Kronecker form (n^2 <= 64 unknowns, LU in the workspace).
 *
 *   la_dare       The structure-preserving doubling algorithm (SDA): A0 = A, G0 = B R^-1 B^T, H0 = Q,
 *                 W = I + G_k H_k, A_k+1 = A_k W^-1 A_k, G_k+1 = G_k + A_k W^-1 G_k A_k^T,
 *                 H_k+1 = H_k + A_k^T H_k W^-1 A_k; H_k -> X quadratically (E. K.-W. Chu, H.-Y. Fan &
 *                 W.-W. Lin, "A structure-preserving doubling algorithm for continuous-time algebraic
 *                 Riccati equations", Linear Algebra Appl. 396, 2005; W.-W. Lin & S.-F. Xu, "Convergence
 *                 analysis of structure-preserving doubling algorithms for Riccati-type matrix equations",
 *                 SIAM J. Matrix Anal. Appl. 28, 2006).  W is nonsingular for any G, H positive
 *                 semi-definite, so no pivoting decisions or eigenvalue ordering are needed.  Then Newton
 *                 refinement (G. A. Hewer, "An iterative technique for the computation of the steady
 *                 state gains for the discrete optimal regulator", IEEE Trans. Automat. Control 16, 1971),
 *                 again in defect-correction form: Ac^T D Ac - D = -Res(X), the Stein equation in
 *                 Kronecker form.
 *
 *   stability     la_is_hurwitz / la_is_schur compute the eigenvalues: Parlett-Reinsch balancing, Householder
 *                 reduction to Hessenberg form and the Francis double-shift QR iteration (Golub & Van Loan
 *                 Alg. 7.4.2, 7.5.1, 7.5.2), eigenvalues only.  The QR algorithm is backward stable, so the
 *                 computed eigenvalues are exact for A + E with ||E|| ~ n eps ||A||; the decision therefore
 *                 uses a margin of n * DBL_EPSILON * ||A||_F (Hurwitz: max Re(lambda) < -margin; Schur:
 *                 max |lambda| < 1 - n * DBL_EPSILON * max(1, ||A||_F)), so an eigenvalue on the boundary
 *                 (an integrator, an undamped mode) is never reported stable by a rounding error.  The
 *                 verdict matches the exact spectrum whenever every eigenvalue is farther from the
 *                 boundary than about (1 + its condition number) n eps ||A||_F (1e-13 for a well
 *                 conditioned 16 x 16 of norm 10; the tests use 1e-6).
 *
 * The Riccati solvers accept a solution only if its closed loop is stable with a relative margin
 * (LA_RICCATI_MARGIN below): when the Hamiltonian (symplectic) spectrum touches the imaginary axis (unit
 * circle) there is no stabilising solution, but rounding moves those eigenvalues off the boundary by up to
 * ~sqrt(eps) (a Jordan block splits), and the iterations may then converge to a "solution" whose closed
 * loop is stable only by about that much.  Such a result is refused with LA_NOT_STABILISING.  A solution
 * must also satisfy its equation (residual relative to the terms below LA_RESIDUAL_TOL; refused with
 * LA_NO_CONVERGENCE otherwise): in those critical problems Newton's method converges only linearly, to
 * the non-stabilising boundary solution.  What cannot be decided in floating point: a critical problem
 * given in coordinates that round it (a random similarity of an exactly critical one) is within rounding
 * of problems that do have a stabilising solution with a margin of ~1e-6, and is then occasionally (about
 * 1 in 100 in experiments with random similarity transforms) solved as that nearby problem.  Exactly
 * representable critical problems, and unstable uncontrollable / undetectable modes in any coordinates,
 * are always refused.
 */
#include "linalg.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* The Hamiltonian of an LA_MAX_RICCATI-state problem must fit a scratch matrix. */
typedef char la_check_hamiltonian_fits[(LA_MAX_N >= 2 * LA_MAX_RICCATI) ? 1 : -1];
/* The Kronecker right-hand side and the pivots of a 2n x 2n LU fit their arrays. */
typedef char la_check_kron_fits[(LA_MAX_KRON >= LA_MAX_N) ? 1 : -1];

/* Closed-loop stability margin a Riccati solution must have, relative to the closed-loop spectrum:
 * CARE: max Re(lambda(A - G X)) < -LA_RICCATI_MARGIN * max |lambda(A - G X)|;
 * DARE: max |lambda(A - B K)| < 1 - LA_RICCATI_MARGIN * min(max |ln lambda(A - B K)|, 1) (schur_margin).
 * Rounding splits a boundary eigenvalue of the Hamiltonian (a Jordan block on the axis) by ~sqrt(eps) =
 * 1.5e-8 times its conditioning; in experiments with critical problems in rounded coordinates the
 * "solutions" found had margins up to a few 1e-7, and 1e-6 refuses 99% of them.  It is far below the
 * margins of the designs this serves: the AUV's control and filter AREs have 5.0e-2 and 3.4e-2, and still
 * 2e-4 with a cheap-control R = 1e-10; its sampled filter has 1 - rho ~ 0.01 h for the FW-LQG weights'
 * 0.01 rad/s pole, which the DARE's margin, relative to the sampled spectrum's size, accepts at any h.  The
 * price: a continuous closed loop
 * with a pole closer to the axis than 1e-6 times its largest pole modulus (a stiff design spanning more
 * than six decades) is refused. */
#define LA_RICCATI_MARGIN 1e-6

/* Newton's sign iteration: iteration cap; relative step below which it has converged; relative step below
 * which the determinant scaling is switched off (near convergence it only slows the quadratic phase). */
#define SIGN_MAX_ITER 100
#define SIGN_TOL 1e-10
#define SIGN_SCALING_OFF 1e-2
/* SDA: iteration cap (2^60 steps of the Riccati difference equation) and convergence tolerance. */
#define SDA_MAX_ITER 60
#define SDA_TOL (4.0 * DBL_EPSILON)
/* Newton refinement: at most this many steps, continued while the residual at least halves. */
#define NEWTON_MAX_STEPS 8
/* A Riccati solution is accepted only if its residual, relative to the size of the equation's terms, is at
 * most this (the refined solutions of well- and ill-conditioned problems alike reach 1e-15..1e-12; the
 * critical problems with no stabilising solution, where Newton's method converges only linearly to a
 * boundary solution, stay above it for many steps). */
#define LA_RESIDUAL_TOL 1e-10
/* Francis QR: iterations allowed per eigenvalue (exceptional shifts every 10). */
#define QR_MAX_ITER 60

/* ---------------------------------------------------------------------------------------------------- */
/* Small helpers                                                                                         */

const char *la_status_text(int status)
{
    switch (status) {
    case LA_OK: return "ok";
    case LA_SINGULAR: return "singular matrix";
    case LA_NO_CONVERGENCE: return "iteration did not converge";
    case LA_NOT_STABILISING: return "no stabilising solution";
    case LA_TOO_LARGE: return "dimension too large";
    case LA_NOT_FINITE: return "NaN or infinity";
    case LA_BAD_ARGUMENT: return "bad argument";
    default: return "unknown status";
    }
}

static int all_finite(size_t count, const double *x)
{
    size_t i;
    for (i = 0; i < count; ++i)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

static size_t sq(int n) { return (size_t)n * (size_t)n; }

/* 1-norm (largest column sum) of an r x c matrix. */
static double norm1(int r, int c, const double *a)
{
    double best = 0.0;
    int i, j;
    for (j = 0; j < c; ++j) {
        double s = 0.0;
        for (i = 0; i < r; ++i)
            s += fabs(a[i * c + j]);
        if (s > best)
            best = s;
    }
    return best;
}

/* Frobenius norm, scaled so that it neither overflows nor underflows. */
static double norm_fro(size_t count, const double *a)
{
    double scale = 0.0, sum = 1.0;
    size_t i;
    for (i = 0; i < count; ++i) {
        double v = fabs(a[i]);
        if (v > 0.0) {
            if (v > scale) {
                sum = 1.0 + sum * (scale / v) * (scale / v);
                scale = v;
            } else {
                sum += (v / scale) * (v / scale);
            }
        }
    }
    return scale * sqrt(sum);
}

static double max_abs(size_t count, const double *a)
{
    double best = 0.0;
    size_t i;
    for (i = 0; i < count; ++i)
        if (fabs(a[i]) > best)
            best = fabs(a[i]);
    return best;
}

static void set_identity(int n, double *a)
{
    int i;
    memset(a, 0, sq(n) * sizeof *a);
    for (i = 0; i < n; ++i)
        a[i * n + i] = 1.0;
}

static void symmetrise(int n, double *a)
{
    int i, j;
    for (i = 0; i < n; ++i)
        for (j = i + 1; j < n; ++j) {
            double v = 0.5 * (a[i * n + j] + a[j * n + i]);
            a[i * n + j] = v;
            a[j * n + i] = v;
        }
}

/* c (n x m) = a^T b, a k x n, b k x m. */
static void matmul_tn(int n, int k, int m, const double *a, const double *b, double *c)
{
    int i, j, l;
    memset(c, 0, (size_t)n * (size_t)m * sizeof *c);
    for (l = 0; l < k; ++l)
        for (i = 0; i < n; ++i) {
            double s = a[l * n + i];
            if (s != 0.0)
                for (j = 0; j < m; ++j)
                    c[i * m + j] += s * b[l * m + j];
        }
}

void la_matmul(int n, int k, int m, const double *a, const double *b, double *c)
{
    int i, j, l;
    if (n <= 0 || m <= 0)
        return;
    memset(c, 0, (size_t)n * (size_t)m * sizeof *c);
    for (i = 0; i < n; ++i)
        for (l = 0; l < k; ++l) {
            double s = a[i * k + l];
            if (s != 0.0)
                for (j = 0; j < m; ++j)
                    c[i * m + j] += s * b[l * m + j];
        }
}

/* ---------------------------------------------------------------------------------------------------- */
/* LU, Cholesky, triangular solves, least squares                                                        */

/* In-place LU with partial pivoting; a pivot of modulus <= tol (or not a number) is singular. */
static int lu_factor_tol(int n, double *a, int *piv, double tol)
{
    int i, j, k;
    for (k = 0; k < n; ++k) {
        int p = k;
        double big = fabs(a[k * n + k]);
        for (i = k + 1; i < n; ++i)
            if (fabs(a[i * n + k]) > big) {
                big = fabs(a[i * n + k]);
                p = i;
            }
        piv[k] = p;
        if (!(big > tol))
            return LA_SINGULAR;
        if (p != k)
            for (j = 0; j < n; ++j) {
                double t = a[k * n + j];
                a[k * n + j] = a[p * n + j];
                a[p * n + j] = t;
            }
        {
            const double inv = 1.0 / a[k * n + k];
            for (i = k + 1; i < n; ++i) {
                double l = a[i * n + k] * inv;
                a[i * n + k] = l;
                if (l != 0.0)
                    for (j = k + 1; j < n; ++j)
                        a[i * n + j] -= l * a[k * n + j];
            }
        }
    }
    return LA_OK;
}

static void lu_solve_raw(int n, const double *lu, const int *piv, int nrhs, double *b)
{
    int i, j, k;
    for (k = 0; k < n; ++k)
        if (piv[k] != k)
            for (j = 0; j < nrhs; ++j) {
                double t = b[k * nrhs + j];
                b[k * nrhs + j] = b[piv[k] * nrhs + j];
                b[piv[k] * nrhs + j] = t;
            }
    for (k = 0; k < n; ++k) /* L y = P b, unit diagonal */
        for (i = k + 1; i < n; ++i) {
            double l = lu[i * n + k];
            if (l != 0.0)
                for (j = 0; j < nrhs; ++j)
                    b[i * nrhs + j] -= l * b[k * nrhs + j];
        }
    for (k = n - 1; k >= 0; --k) { /* U x = y */
        const double inv = 1.0 / lu[k * n + k];
        for (j = 0; j < nrhs; ++j)
            b[k * nrhs + j] *= inv;
        for (i = 0; i < k; ++i) {
            double u = lu[i * n + k];
            if (u != 0.0)
                for (j = 0; j < nrhs; ++j)
                    b[i * nrhs + j] -= u * b[k * nrhs + j];
        }
    }
}

int la_lu_factor(int n, double *a, int *piv)
{
    if (n < 1 || a == NULL || piv == NULL)
        return LA_BAD_ARGUMENT;
    if (!all_finite(sq(n), a))
        return LA_NOT_FINITE;
    /* A pivot this small means A is within about n^2 eps ||A|| of a singular matrix. */
    return lu_factor_tol(n, a, piv, (double)n * DBL_EPSILON * max_abs(sq(n), a));
}

int la_lu_solve(int n, const double *lu, const int *piv, int nrhs, double *b)
{
    int k;
    if (n < 1 || nrhs < 0 || lu == NULL || piv == NULL || (b == NULL && nrhs > 0))
        return LA_BAD_ARGUMENT;
    for (k = 0; k < n; ++k)
        if (piv[k] < k || piv[k] >= n)
            return LA_BAD_ARGUMENT;
    if (nrhs == 0)
        return LA_OK;
    if (!all_finite((size_t)n * (size_t)nrhs, b))
        return LA_NOT_FINITE;
    lu_solve_raw(n, lu, piv, nrhs, b);
    return all_finite((size_t)n * (size_t)nrhs, b) ? LA_OK : LA_NOT_FINITE;
}

int la_solve(int n, const double *a, int nrhs, double *b, LaWorkspace *ws)
{
    int st;
    if (n < 1 || nrhs < 0 || a == NULL || ws == NULL || (b == NULL && nrhs > 0))
        return LA_BAD_ARGUMENT;
    if (n > LA_MAX_N)
        return LA_TOO_LARGE;
    memcpy(ws->mat[0], a, sq(n) * sizeof *a);
    st = la_lu_factor(n, ws->mat[0], ws->piv);
    if (st != LA_OK)
        return st;
    return la_lu_solve(n, ws->mat[0], ws->piv, nrhs, b);
}

int la_inverse(int n, const double *a, double *out, LaWorkspace *ws)
{
    int st;
    if (n < 1 || a == NULL || out == NULL || ws == NULL)
        return LA_BAD_ARGUMENT;
    if (n > LA_MAX_N)
        return LA_TOO_LARGE;
    memcpy(ws->mat[0], a, sq(n) * sizeof *a);
    st = la_lu_factor(n, ws->mat[0], ws->piv);
    if (st != LA_OK)
        return st;
    set_identity(n, ws->mat[1]);
    lu_solve_raw(n, ws->mat[0], ws->piv, n, ws->mat[1]);
    if (!all_finite(sq(n), ws->mat[1]))
        return LA_NOT_FINITE;
    memcpy(out, ws->mat[1], sq(n) * sizeof *out);
    return LA_OK;
}

/* Cholesky factor L (lower, row-major m x m) of the symmetric part of r; LA_SINGULAR if not positive
 * definite. */
static int cholesky(int m, const double *r, double *l)
{
    int i, j, k;
    memset(l, 0, sq(m) * sizeof *l);
    for (j = 0; j < m; ++j) {
        double d = r[j * m + j];
        for (k = 0; k < j; ++k)
            d -= l[j * m + k] * l[j * m + k];
        if (!(d > 0.0))
            return LA_SINGULAR;
        d = sqrt(d);
        l[j * m + j] = d;
        for (i = j + 1; i < m; ++i) {
            double s = 0.5 * (r[i * m + j] + r[j * m + i]);
            for (k = 0; k < j; ++k)
                s -= l[i * m + k] * l[j * m + k];
            l[i * m + j] = s / d;
        }
    }
    return LA_OK;
}

/* b (m x c) <- L^-1 b, L lower triangular m x m. */
static void forward_subst(int m, const double *l, int c, double *b)
{
    int i, j, k;
    for (i = 0; i < m; ++i) {
        for (k = 0; k < i; ++k) {
            double f = l[i * m + k];
            if (f != 0.0)
                for (j = 0; j < c; ++j)
                    b[i * c + j] -= f * b[k * c + j];
        }
        for (j = 0; j < c; ++j)
            b[i * c + j] /= l[i * m + i];
    }
}

/* b (m x c) <- L^-T b, L lower triangular m x m. */
static void backward_subst_t(int m, const double *l, int c, double *b)
{
    int i, j, k;
    for (i = m - 1; i >= 0; --i) {
        for (k = i + 1; k < m; ++k) {
            double f = l[k * m + i];
            if (f != 0.0)
                for (j = 0; j < c; ++j)
                    b[i * c + j] -= f * b[k * c + j];
        }
        for (j = 0; j < c; ++j)
            b[i * c + j] /= l[i * m + i];
    }
}

/* Least squares min ||M x - b||_F by Householder QR: M is r x c (r >= c, destroyed), b r x k (destroyed),
 * x c x k.  LA_SINGULAR if a diagonal element of R is at most tol (M numerically rank deficient). */
static int qr_lstsq(int r, int c, double *mtx, int k, double *b, double *x, double tol)
{
    double rdiag[LA_MAX_N];
    int i, j, col;
    for (j = 0; j < c; ++j) {
        double nrm = 0.0, alpha, vtv, scale = 0.0;
        for (i = j; i < r; ++i)
            scale += fabs(mtx[i * c + j]);
        if (scale == 0.0)
            return LA_SINGULAR;
        for (i = j; i < r; ++i) {
            double v = mtx[i * c + j] / scale;
            nrm += v * v;
        }
        nrm = sqrt(nrm) * scale;
        alpha = mtx[j * c + j] > 0.0 ? -nrm : nrm;
        /* v = x - alpha e1 in column j (rows j..r-1); v^T v = 2 (nrm^2 + |x_1| nrm). */
        mtx[j * c + j] -= alpha;
        vtv = 2.0 * nrm * (nrm + fabs(mtx[j * c + j] + alpha));
        rdiag[j] = alpha;
        if (!(fabs(alpha) > tol))
            return LA_SINGULAR;
        for (col = j + 1; col < c; ++col) {
            double s = 0.0;
            for (i = j; i < r; ++i)
                s += mtx[i * c + j] * mtx[i * c + col];
            s *= 2.0 / vtv;
            for (i = j; i < r; ++i)
                mtx[i * c + col] -= s * mtx[i * c + j];
        }
        for (col = 0; col < k; ++col) {
            double s = 0.0;
            for (i = j; i < r; ++i)
                s += mtx[i * c + j] * b[i * k + col];
            s *= 2.0 / vtv;
            for (i = j; i < r; ++i)
                b[i * k + col] -= s * mtx[i * c + j];
        }
    }
    /* R x = (Q^T b)[0:c] */
    for (i = c - 1; i >= 0; --i)
        for (col = 0; col < k; ++col) {
            double s = b[i * k + col];
            for (j = i + 1; j < c; ++j)
                s -= mtx[i * c + j] * x[j * k + col];
            x[i * k + col] = s / rdiag[i];
        }
    return LA_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* Matrix exponential                                                                                    */

/* Pade coefficients b_j of r_m = p_m / q_m, p_m(x) = sum b_j x^j, q_m(x) = p_m(-x) (Higham 2005, eq. 2.2
 * scaled to integers), and the thresholds theta_m of Higham 2005, Table 2.3. */
static const double pade3[4] = {120.0, 60.0, 12.0, 1.0};
static const double pade5[6] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
static const double pade7[8] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0};
static const double pade9[10] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                                 2162160.0, 110880.0, 3960.0, 90.0, 1.0};
static const double pade13[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                  1187353796428800.0, 129060195264000.0, 10559470521600.0,
                                  670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
                                  960960.0, 16380.0, 182.0, 1.0};
static const double theta3 = 1.495585217958292e-2;
static const double theta5 = 2.539398330063230e-1;
static const double theta7 = 9.504178996162932e-1;
static const double theta9 = 2.097847961257068e0;
static const double theta13 = 5.371920351148152e0;

/* dst = sum_i coef[i] * mats[i] (+ coef_i0 on the diagonal): the even/odd polynomial parts. */
static void lincomb(int n, double *dst, int count, const double *coef, double *const *mats, double diag)
{
    size_t e, total = sq(n);
    int i;
    for (e = 0; e < total; ++e) {
        double s = 0.0;
        for (i = 0; i < count; ++i)
            s += coef[i] * mats[i][e];
        dst[e] = s;
    }
    for (i = 0; i < n; ++i)
        dst[i * n + i] += diag;
}

int la_expm(int n, const double *a, double *out, LaWorkspace *ws)
{
    double *x, *a2, *a4, *a6, *a8, *u, *v, *t, *p;
    double nrm, mu, odd[6], even[6];
    double *mats[6];
    const double *b;
    int degree, s = 0, i, st;
    size_t e, total;

    if (n < 1 || a == NULL || out == NULL || ws == NULL)
        return LA_BAD_ARGUMENT;
    if (n > LA_MAX_N)
        return LA_TOO_LARGE;
    total = sq(n);
    if (!all_finite(total, a))
        return LA_NOT_FINITE;
    x = ws->mat[0];
    a2 = ws->mat[1];
    a4 = ws->mat[2];
    a6 = ws->mat[3];
    a8 = ws->mat[4];
    u = ws->mat[5];
    v = ws->mat[6];
    t = ws->mat[7];
    p = ws->mat[8];
    memcpy(x, a, total * sizeof *x);

    /* Preprocessing by the trace shift e^A = e^mu e^(A - mu I), mu = trace(A) / n (Higham 2005, Sec. 5;
     * Ward 1977), used only when it lowers the 1-norm.  It matters for matrices dominated by a large
     * negative real part (a stiff stable model, or -A in the Van Loan matrix): there the Pade numerator
     * p(x) suffers cancellation (for the scalar -80 unshifted, ~1e-12 relative after the squarings), and the
     * shift removes it.  e^(mu 2^-s) is applied before the squarings, so no intermediate result overflows
     * or underflows more than the unshifted ones would. */
    nrm = norm1(n, n, x);
    {
        double trace = 0.0, shifted;
        for (i = 0; i < n; ++i)
            trace += x[i * n + i];
        mu = trace / n;
        for (i = 0; i < n; ++i)
            x[i * n + i] -= mu;
        shifted = norm1(n, n, x);
        if (mu != 0.0 && shifted < nrm) {
            nrm = shifted;
        } else {
            memcpy(x, a, total * sizeof *x);
            mu = 0.0;
        }
    }

    /* Algorithm 2.3 of Higham 2005: the lowest degree whose theta_m bounds ||A||_1, else degree 13 after
     * s squarings with ||2^-s A||_1 <= theta_13. */
    if (nrm <= theta3) {
        degree = 3;
        b = pade3;
    } else if (nrm <= theta5) {
        degree = 5;
        b = pade5;
    } else if (nrm <= theta7) {
        degree = 7;
        b = pade7;
    } else if (nrm <= theta9) {
        degree = 9;
        b = pade9;
    } else {
        int ex;
        double f = frexp(nrm / theta13, &ex); /* nrm / theta13 = f 2^ex, f in [0.5, 1) */
        s = (f == 0.5) ? ex - 1 : ex;
        if (s < 0)
            s = 0;
        if (s > 0) {
            double scale = ldexp(1.0, -s); /* a power of two: exact */
            for (e = 0; e < total; ++e)
                x[e] *= scale;
        }
        degree = 13;
        b = pade13;
    }

    la_matmul(n, n, n, x, x, a2);
    if (degree == 13) {
        /* U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I],
         * V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I. */
        la_matmul(n, n, n, a2, a2, a4);
        la_matmul(n, n, n, a4, a2, a6);
        mats[0] = a6;
        mats[1] = a4;
        mats[2] = a2;
        odd[0] = b[13];
        odd[1] = b[11];
        odd[2] = b[9];
        lincomb(n, t, 3, odd, mats, 0.0);
        la_matmul(n, n, n, a6, t, p);
        odd[0] = b[7];
        odd[1] = b[5];
        odd[2] = b[3];
        lincomb(n, t, 3, odd, mats, b[1]);
        for (e = 0; e < total; ++e)
            t[e] += p[e];
        la_matmul(n, n, n, x, t, u);
        even[0] = b[12];
        even[1] = b[10];
        even[2] = b[8];
        lincomb(n, t, 3, even, mats, 0.0);
        la_matmul(n, n, n, a6, t, v);
        even[0] = b[6];
        even[1] = b[4];
        even[2] = b[2];
        lincomb(n, t, 3, even, mats, b[0]);
        for (e = 0; e < total; ++e)
            v[e] += t[e];
    } else {
        /* U = A sum_j b_(2j+1) A^(2j), V = sum_j b_(2j) A^(2j), the even powers A2, A4, A6, A8. */
        int half = (degree - 1) / 2; /* the highest even power is A^(2 half) */
        mats[0] = a2;
        if (half >= 2)
            la_matmul(n, n, n, a2, a2, a4);
        if (half >= 3)
            la_matmul(n, n, n, a4, a2, a6);
        if (half >= 4)
            la_matmul(n, n, n, a4, a4, a8);
        mats[1] = a4;
        mats[2] = a6;
        mats[3] = a8;
        for (i = 0; i < half; ++i) {
            odd[i] = b[2 * i + 3];
            even[i] = b[2 * i + 2];
        }
        lincomb(n, t, half, odd, mats, b[1]);
        la_matmul(n, n, n, x, t, u);
        lincomb(n, v, half, even, mats, b[0]);
    }

    /* r_m(A) = (V - U)^-1 (V + U); q_m(A) = V - U is well conditioned for ||A||_1 <= theta_m. */
    for (e = 0; e < total; ++e) {
        double vu = v[e], uu = u[e];
        p[e] = vu - uu;
        t[e] = vu + uu;
    }
    st = lu_factor_tol(n, p, ws->piv, 0.0);
    if (st != LA_OK)
        return LA_NOT_FINITE; /* only if the approximant overflowed */
    lu_solve_raw(n, p, ws->piv, n, t);

    /* Undo the shift and the scaling: (e^(mu 2^-s) r_m(2^-s (A - mu I)))^(2^s). */
    if (mu != 0.0) {
        const double f = exp(ldexp(mu, -s));
        for (e = 0; e < total; ++e)
            t[e] *= f;
    }
    for (i = 0; i < s; ++i) {
        double *swap;
        la_matmul(n, n, n, t, t, p);
        swap = t;
        t = p;
        p = swap;
    }
    if (!all_finite(total, t))
        return LA_NOT_FINITE;
    memcpy(out, t, total * sizeof *out);
    return LA_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* Eigenvalues (for the stability tests)                                                                 */

/* Parlett-Reinsch balancing by powers of 2 (exact): a diagonal similarity that makes row and column norms
 * comparable, so that the QR iteration's backward error ||E|| ~ eps ||A|| is small for badly scaled
 * matrices too (physical models mix units). */
static void balance(int n, double *a)
{
    int sweep, i, j, changed = 1;
    for (sweep = 0; sweep < 100 && changed; ++sweep) {
        changed = 0;
        for (i = 0; i < n; ++i) {
            double c = 0.0, r = 0.0, g, f = 1.0, total;
            int guard;
            for (j = 0; j < n; ++j)
                if (j != i) {
                    c += fabs(a[j * n + i]);
                    r += fabs(a[i * n + j]);
                }
            if (c == 0.0 || r == 0.0)
                continue;
            total = c + r;
            g = r / 2.0;
            for (guard = 0; c < g && guard < 2000; ++guard) {
                f *= 2.0;
                c *= 4.0;
            }
            g = r * 2.0;
            for (guard = 0; c >= g && guard < 2000; ++guard) {
                f /= 2.0;
                c /= 4.0;
            }
            if ((c + r) / f < 0.95 * total) {
                changed = 1;
                for (j = 0; j < n; ++j)
                    a[i * n + j] /= f;
                for (j = 0; j < n; ++j)
                    a[j * n + i] *= f;
            }
        }
    }
}

/* Householder reduction to upper Hessenberg form, in place (the transformations are not kept). */
static void hessenberg(int n, double *a)
{
    double v[LA_MAX_N];
    int i, j, k;
    for (k = 0; k + 2 < n; ++k) {
        double scale = 0.0, s2 = 0.0, alpha, beta;
        for (i = k + 1; i < n; ++i)
            scale += fabs(a[i * n + k]);
        if (scale == 0.0)
            continue;
        for (i = k + 1; i < n; ++i) {
            v[i] = a[i * n + k] / scale;
            s2 += v[i] * v[i];
        }
        alpha = v[k + 1] > 0.0 ? -sqrt(s2) : sqrt(s2);
        v[k + 1] -= alpha;
        beta = 0.0;
        for (i = k + 1; i < n; ++i)
            beta += v[i] * v[i];
        if (beta == 0.0)
            continue;
        beta = 2.0 / beta;
        for (j = k; j < n; ++j) { /* (I - beta v v^T) A */
            double s = 0.0;
            for (i = k + 1; i < n; ++i)
                s += v[i] * a[i * n + j];
            s *= beta;
            for (i = k + 1; i < n; ++i)
                a[i * n + j] -= s * v[i];
        }
        for (i = 0; i < n; ++i) { /* A (I - beta v v^T) */
            double s = 0.0;
            for (j = k + 1; j < n; ++j)
                s += a[i * n + j] * v[j];
            s *= beta;
            for (j = k + 1; j < n; ++j)
                a[i * n + j] -= s * v[j];
        }
        a[(k + 1) * n + k] = alpha * scale;
        for (i = k + 2; i < n; ++i)
            a[i * n + k] = 0.0;
    }
}

/* Running extremes of a spectrum: largest real part, largest modulus, and the largest |ln lambda|
 * (capped at 1; the size of the spectrum in the discrete-time sense, for the DARE's relative margin). */
typedef struct {
    double max_re, max_mod, max_log;
} Extremes;

/* Record an eigenvalue re + i im in the running extremes. */
static void note_eig(double re, double im, Extremes *e)
{
    double mod = hypot(re, im);
    double log_size = mod > 0.0 ? hypot(log(mod), atan2(im, re)) : 1.0;
    if (re > e->max_re)
        e->max_re = re;
    if (mod > e->max_mod)
        e->max_mod = mod;
    if (log_size > e->max_log)
        e->max_log = log_size > 1.0 ? 1.0 : log_size;
}

/* The eigenvalues of the 2 x 2 block [[p, q], [r, s]]. */
static void note_block(double p, double q, double r, double s, Extremes *e)
{
    double half = 0.5 * (p - s), w = q * r, disc = half * half + w;
    if (disc >= 0.0) { /* real pair, computed without cancellation */
        double z = half + (half >= 0.0 ? sqrt(disc) : -sqrt(disc));
        double l1 = s + z;
        double l2 = (z != 0.0) ? s - w / z : s;
        note_eig(l1, 0.0, e);
        note_eig(l2, 0.0, e);
    } else {
        note_eig(s + half, sqrt(-disc), e);
    }
}

/* Francis double-shift QR on the upper Hessenberg h (destroyed), eigenvalues only: only the active
 * unreduced window is transformed, since the blocks outside it do not change the spectrum. */
static int hqr_extremes(int n, double *h, Extremes *e)
{
    const double hnorm = norm_fro(sq(n), h);
    int hi = n - 1, its = 0;
    e->max_re = -DBL_MAX;
    e->max_mod = 0.0;
    e->max_log = 0.0;
#define H(i, j) h[(i) * n + (j)]
    while (hi >= 0) {
        int l, k;
        double sum, prod, x, y, z;
        for (l = hi; l > 0; --l) { /* the lowest negligible subdiagonal splits the problem */
            double s = fabs(H(l - 1, l - 1)) + fabs(H(l, l));
            if (s == 0.0)
                s = hnorm;
            if (fabs(H(l, l - 1)) <= DBL_EPSILON * s) {
                H(l, l - 1) = 0.0;
                break;
            }
        }
        if (l == hi) {
            note_eig(H(hi, hi), 0.0, e);
            hi -= 1;
            its = 0;
            continue;
        }
        if (l == hi - 1) {
            note_block(H(hi - 1, hi - 1), H(hi - 1, hi), H(hi, hi - 1), H(hi, hi), e);
            hi -= 2;
            its = 0;
            continue;
        }
        if (its >= QR_MAX_ITER)
            return LA_NO_CONVERGENCE;
        if (its > 0 && its % 10 == 0) {
            /* exceptional shifts (a complex pair of modulus w around h_hi,hi) to break a cycle */
            double w = fabs(H(hi, hi - 1)) + fabs(H(hi - 1, hi - 2)), d = H(hi, hi);
            sum = 2.0 * d + 1.5 * w;
            prod = d * d + 1.5 * w * d + w * w;
        } else { /* the eigenvalues of the trailing 2 x 2 block (Francis) */
            sum = H(hi - 1, hi - 1) + H(hi, hi);
            prod = H(hi - 1, hi - 1) * H(hi, hi) - H(hi - 1, hi) * H(hi, hi - 1);
        }
        ++its;
        /* first column of (H - s1 I)(H - s2 I) = H^2 - sum H + prod I at the top of the window */
        x = H(l, l) * H(l, l) + H(l, l + 1) * H(l + 1, l) - sum * H(l, l) + prod;
        y = H(l + 1, l) * (H(l, l) + H(l + 1, l + 1) - sum);
        z = H(l + 1, l) * H(l + 2, l + 1);
        for (k = l; k <= hi - 1; ++k) {
            /* reflector I - beta v v^T with (x, y, z) -> (alpha, 0, 0); 2 x 2 at the last step */
            const int three = (k < hi - 1);
            double nrm, alpha, beta, v0, v1, v2 = 0.0;
            int i, j, jlo, ihi;
            nrm = three ? sqrt(x * x + y * y + z * z) : hypot(x, y);
            if (nrm == 0.0 || (y == 0.0 && (!three || z == 0.0))) {
                if (k < hi - 1) {
                    x = H(k + 1, k);
                    y = H(k + 2, k);
                    if (k < hi - 2)
                        z = H(k + 3, k);
                }
                continue;
            }
            alpha = x > 0.0 ? -nrm : nrm;
            v0 = x - alpha;
            v1 = y;
            if (three)
                v2 = z;
            beta = 2.0 / (v0 * v0 + v1 * v1 + v2 * v2);
            jlo = (k > l) ? k - 1 : l;
            for (j = jlo; j <= hi; ++j) {
                double s = v0 * H(k, j) + v1 * H(k + 1, j);
                if (three)
                    s += v2 * H(k + 2, j);
                s *= beta;
                H(k, j) -= s * v0;
                H(k + 1, j) -= s * v1;
                if (three)
                    H(k + 2, j) -= s * v2;
            }
            ihi = (k + 3 < hi) ? k + 3 : hi;
            for (i = l; i <= ihi; ++i) {
                double s = H(i, k) * v0 + H(i, k + 1) * v1;
                if (three)
                    s += H(i, k + 2) * v2;
                s *= beta;
                H(i, k) -= s * v0;
                H(i, k + 1) -= s * v1;
                if (three)
                    H(i, k + 2) -= s * v2;
            }
            if (k > l) { /* the bulge column is now (alpha, 0, 0) exactly */
                H(k + 1, k - 1) = 0.0;
                if (three)
                    H(k + 2, k - 1) = 0.0;
            }
            if (k < hi - 1) {
                x = H(k + 1, k);
                y = H(k + 2, k);
                if (k < hi - 2)
                    z = H(k + 3, k);
            }
        }
    }
#undef H
    return LA_OK;
}

/* Largest real part and largest modulus of the eigenvalues of a (n x n); work holds n x n. */
static int eig_extremes(int n, const double *a, double *work, Extremes *e)
{
    memcpy(work, a, sq(n) * sizeof *work);
    balance(n, work);
    hessenberg(n, work);
    return hqr_extremes(n, work, e);
}

/* Hurwitz with the margin max(tol_rel * rho(a), n eps ||a||_F): rounding's part scales with the norm,
 * the Riccati solvers' extra margin with the spectrum (a closed loop A - B K with a large gain has a large
 * norm whatever its poles). */
static int hurwitz_margin(int n, const double *a, double *work, double tol_rel)
{
    Extremes e;
    double margin, floor_tol;
    int st = eig_extremes(n, a, work, &e);
    if (st != LA_OK)
        return st;
    floor_tol = (double)n * DBL_EPSILON * norm_fro(sq(n), a);
    margin = tol_rel * e.max_mod;
    if (margin < floor_tol)
        margin = floor_tol;
    return (e.max_re < -margin) ? LA_OK : LA_NOT_STABILISING;
}

/* Schur stable with |lambda| < 1 - max(tol_rel * min(max |ln lambda|, 1), n eps max(1, ||a||_F)).  The
 * relative part is the discrete twin of hurwitz_margin's: lambda = e^{s h} maps the continuous margin
 * Re s < -tol |s|_max to ln|lambda| < -tol |ln lambda|_max, so that a sampled system with slow and fast
 * poles is judged the same at any sampling step h (a fixed margin of 1 - |lambda| would refuse the
 * sampled filter of a 0.01 rad/s pole at h < 1e-4 s). */
static int schur_margin(int n, const double *a, double *work, double tol_rel)
{
    Extremes e;
    double f = norm_fro(sq(n), a), floor_tol, tol;
    int st = eig_extremes(n, a, work, &e);
    if (st != LA_OK)
        return st;
    floor_tol = (double)n * DBL_EPSILON * (f > 1.0 ? f : 1.0);
    tol = tol_rel * e.max_log;
    if (tol < floor_tol)
        tol = floor_tol;
    return (e.max_mod < 1.0 - tol) ? LA_OK : LA_NOT_STABILISING;
}

int la_is_hurwitz(int n, const double *A, LaWorkspace *ws)
{
    if (n < 1 || A == NULL || ws == NULL)
        return LA_BAD_ARGUMENT;
    if (n > LA_MAX_N)
        return LA_TOO_LARGE;
    if (!all_finite(sq(n), A))
        return LA_NOT_FINITE;
    return hurwitz_margin(n, A, ws->mat[0], 0.0);
}

int la_is_schur(int n, const double *A, LaWorkspace *ws)
{
    if (n < 1 || A == NULL || ws == NULL)
        return LA_BAD_ARGUMENT;
    if (n > LA_MAX_N)
        return LA_TOO_LARGE;
    if (!all_finite(sq(n), A))
        return LA_NOT_FINITE;
    return schur_margin(n, A, ws->mat[0], 0.0);
}

/* ---------------------------------------------------------------------------------------------------- */
/* Riccati equations: shared pieces                                                                      */

static int riccati_args(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                        const double *X, const LaWorkspace *ws)
{
    if (n < 1 || m < 1 || !A || !B || !Q || !R || !X || !ws)
        return LA_BAD_ARGUMENT;
    if (n > LA_MAX_RICCATI || m > LA_MAX_RICCATI)
        return LA_TOO_LARGE;
    if (!all_finite(sq(n), A) || !all_finite((size_t)n * (size_t)m, B) || !all_finite(sq(n), Q) ||
        !all_finite(sq(m), R))
        return LA_NOT_FINITE;
    return LA_OK;
}

/* From R = L L^T: bt = L^-1 B^T (m x n) and G = B R^-1 B^T = bt^T bt (n x n, exactly symmetric and
 * positive semi-definite by construction). */
static int input_weight(int n, int m, const double *B, const double *R, double *l, double *bt, double *g)
{
    int i, j, st = cholesky(m, R, l);
    if (st != LA_OK)
        return st;
    for (i = 0; i < m; ++i)
        for (j = 0; j < n; ++j)
            bt[i * n + j] = B[j * m + i];
    forward_subst(m, l, n, bt);
    matmul_tn(n, m, n, bt, bt, g);
    symmetrise(n, g);
    return LA_OK;
}

/* Solve the Kronecker form of the Lyapunov (discrete = 0) equation Ac^T D + D Ac = rhs or of the Stein
 * equation (discrete = 1) Ac^T D Ac - D = rhs; D (n x n) overwrites rhs.  The unknown D_pq is entry
 * p n + q; equation (i, j) has the coefficient Ac_pi delta_qj + delta_pi Ac_qj (Lyapunov) or
 * Ac_pi Ac_qj - delta_pi delta_qj (Stein) for it. */
static int kron_solve(int n, const double *ac, double *rhs, int discrete, LaWorkspace *ws)
{
    const int n2 = n * n;
    double *k = ws->kron;
    int i, j, p, q, st;
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            double *row = k + (size_t)(i * n + j) * (size_t)n2;
            if (discrete) {
                for (p = 0; p < n; ++p)
                    for (q = 0; q < n; ++q)
                        row[p * n + q] = ac[p * n + i] * ac[q * n + j];
                row[i * n + j] -= 1.0;
            } else {
                memset(row, 0, (size_t)n2 * sizeof *row);
                for (p = 0; p < n; ++p)
                    row[p * n + j] += ac[p * n + i];
                for (q = 0; q < n; ++q)
                    row[i * n + q] += ac[q * n + j];
            }
        }
    st = lu_factor_tol(n2, k, ws->piv, 0.0);
    if (st != LA_OK)
        return st;
    lu_solve_raw(n2, k, ws->piv, 1, rhs);
    symmetrise(n, rhs);
    return all_finite(sq(n), rhs) ? LA_OK : LA_NOT_FINITE;
}

/* Whether a refined Riccati solution is accepted: its residual is at rounding level relative to the
 * equation's terms, or Newton's method was still converging quadratically when it stopped (the last step
 * cut the residual by 1e6 or more: a homogeneous problem such as Q = 0 with the solution X = 0, where the
 * relative measure compares rounding noise with rounding noise).  The critical problems without a
 * stabilising solution fail both: Newton converges there only linearly (a factor ~4 per step). */
static int newton_accepts(double ratio, double last_gain)
{
    return ratio <= LA_RESIDUAL_TOL || last_gain <= 1e-6;
}

/* ---------------------------------------------------------------------------------------------------- */
/* Continuous algebraic Riccati equation                                                                 */

/* res = A^T X + X A - (bt X)^T (bt X) + Q (symmetrised); f (m x n) scratch.  Returns ||res||_1 divided by
 * the size of the terms, ||Q||_1 + 2 ||A||_1 ||X||_1 + ||bt X||_F^2 (a bound on ||X G X||_1), so that 1e-16
 * is the rounding level whatever the scaling of the problem (0 if all terms are 0); *abs_res = ||res||_1. */
static double care_residual(int n, int m, const double *A, const double *bt, const double *Q,
                            const double *X, double *res, double *f, double *abs_res)
{
    double scale, fn;
    int i, j, k;
    la_matmul(m, n, n, bt, X, f);
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            double s = Q[i * n + j];
            for (k = 0; k < n; ++k)
                s += A[k * n + i] * X[k * n + j] + X[i * n + k] * A[k * n + j];
            for (k = 0; k < m; ++k)
                s -= f[k * n + i] * f[k * n + j];
            res[i * n + j] = s;
        }
    symmetrise(n, res);
    fn = norm_fro((size_t)m * (size_t)n, f);
    scale = norm1(n, n, Q) + 2.0 * norm1(n, n, A) * norm1(n, n, X) + fn * fn;
    *abs_res = norm1(n, n, res);
    return scale > 0.0 ? *abs_res / scale : 0.0;
}

/* Newton's sign iteration on z (N x N) in place; y, zinv scratch.  Scaled by |det Z|^(-1/N) until the
 * relative step is below SIGN_SCALING_OFF; stops at a relative step below SIGN_TOL, or when the step stops
 * decreasing once it is below 1e-6 (rounding level of an ill-conditioned Z). */
static int sign_iteration(int N, double *z, double *y, double *zinv, int *piv)
{
    int it, i, scaling = 1;
    double prev = HUGE_VAL;
    const size_t total = sq(N);
    for (it = 0; it < SIGN_MAX_ITER; ++it) {
        double c = 1.0, colsum_d[LA_MAX_N], colsum_z[LA_MAX_N], diff = 0.0, nrm = 0.0;
        size_t e;
        memcpy(y, z, total * sizeof *y);
        if (lu_factor_tol(N, y, piv, 0.0) != LA_OK)
            return LA_NOT_STABILISING; /* an eigenvalue at 0 (on the imaginary axis) */
        set_identity(N, zinv);
        lu_solve_raw(N, y, piv, N, zinv);
        if (scaling) {
            double logdet = 0.0;
            for (i = 0; i < N; ++i)
                logdet += log(fabs(y[i * N + i]));
            c = exp(-logdet / N);
            if (!(c > 0.0) || !isfinite(c))
                c = 1.0;
        }
        for (i = 0; i < N; ++i)
            colsum_d[i] = colsum_z[i] = 0.0;
        for (e = 0; e < total; ++e) {
            double znew = 0.5 * (c * z[e] + zinv[e] / c);
            colsum_d[e % (size_t)N] += fabs(znew - z[e]);
            colsum_z[e % (size_t)N] += fabs(znew);
            z[e] = znew;
        }
        for (i = 0; i < N; ++i) {
            if (colsum_d[i] > diff)
                diff = colsum_d[i];
            if (colsum_z[i] > nrm)
                nrm = colsum_z[i];
        }
        if (!isfinite(diff) || !isfinite(nrm))
            return LA_NO_CONVERGENCE;
        if (diff <= SIGN_TOL * nrm)
            return LA_OK;
        if (diff <= 1e-6 * nrm && diff > 0.5 * prev && !scaling)
            return LA_OK; /* stagnation at rounding level */
        if (diff <= SIGN_SCALING_OFF * nrm)
            scaling = 0;
        prev = diff;
    }
    return LA_NO_CONVERGENCE;
}

int la_care(int n, int m, const double *A, const double *B, const double *Q, const double *R, double *X,
            LaWorkspace *ws)
{
    double *l, *bt, *g, *qs, *z, *y, *zinv, *lsm, *rhs, *x, *best, *ac, *res, *f;
    const int N = 2 * n;
    double best_abs, best_ratio, last_gain = 1.0, sigma;
    int i, j, st, step;

    st = riccati_args(n, m, A, B, Q, R, X, ws);
    if (st != LA_OK)
        return st;
    l = ws->mat[0];
    bt = ws->mat[1];
    g = ws->mat[2];
    qs = ws->mat[3];
    z = ws->mat[4];
    y = ws->mat[5];
    zinv = ws->mat[6];
    x = ws->mat[7];
    best = ws->mat[8];
    ac = ws->mat[9];
    res = ws->mat[10];
    f = ws->mat[11];

    st = input_weight(n, m, B, R, l, bt, g);
    if (st != LA_OK)
        return st;
    memcpy(qs, Q, sq(n) * sizeof *qs);
    symmetrise(n, qs);

    /* Hamiltonian and its sign.  The equation is scaled first: X = sigma Y, Y the solution for sigma G and
     * Q / sigma, with sigma (a power of 2, so exact) making ||sigma G|| = ||Q / sigma||: a cheap-control
     * design (R = 1e-10: ||G|| ~ 1e11, ||Q|| ~ 1) otherwise gives a sign matrix with a norm of 1e9 and a
     * subspace basis to match, which the Newton steps then have to repair from far away. */
    {
        double gn = norm1(n, n, g), qn = norm1(n, n, qs);
        int ex;
        sigma = 1.0;
        if (gn > 0.0 && qn > 0.0) {
            (void)frexp(sqrt(qn / gn), &ex);
            sigma = ldexp(1.0, ex - 1);
        }
    }
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            z[i * N + j] = A[i * n + j];
            z[i * N + n + j] = -sigma * g[i * n + j];
            z[(n + i) * N + j] = -qs[i * n + j] / sigma;
            z[(n + i) * N + n + j] = -A[j * n + i];
        }
    st = sign_iteration(N, z, y, zinv, ws->piv);
    if (st != LA_OK)
        return st;

    /* [W12; W22 + I] X = -[W11 + I; W21] */
    lsm = y;
    rhs = zinv;
    for (i = 0; i < N; ++i)
        for (j = 0; j < n; ++j) {
            lsm[i * n + j] = z[i * N + n + j] + (i == n + j ? 1.0 : 0.0);
            rhs[i * n + j] = -(z[i * N + j] + (i == j ? 1.0 : 0.0));
        }
    /* A rank-deficient [W12; W22 + I]: the stable subspace is not a graph [I; X] (an uncontrollable
     * unstable mode).  The sign matrix has norm >= 1, so the tolerance is relative to it. */
    st = qr_lstsq(N, n, lsm, n, rhs, x, 100.0 * N * DBL_EPSILON * norm1(N, N, z));
    if (st != LA_OK)
        return LA_NOT_STABILISING;
    for (i = 0; i < n * n; ++i)
        x[i] *= sigma;
    symmetrise(n, x);
    if (!all_finite(sq(n), x))
        return LA_NOT_STABILISING;

    /* Newton-Kleinman refinement while the residual at least halves (quadratic convergence takes it to
     * rounding level in one to three steps; then it stagnates).  The iterate with the smallest residual is
     * kept. */
    best_ratio = care_residual(n, m, A, bt, qs, x, res, f, &best_abs);
    memcpy(best, x, sq(n) * sizeof *x);
    for (step = 0; step < NEWTON_MAX_STEPS && best_abs > 0.0; ++step) {
        double r_abs, r_ratio;
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) {
                double s = A[i * n + j];
                int k;
                for (k = 0; k < n; ++k)
                    s -= g[i * n + k] * x[k * n + j];
                ac[i * n + j] = s;
            }
        for (i = 0; i < n * n; ++i)
            ws->vec[i] = -res[i];
        if (kron_solve(n, ac, ws->vec, 0, ws) != LA_OK)
            break;
        for (i = 0; i < n * n; ++i)
            x[i] += ws->vec[i];
        symmetrise(n, x);
        r_ratio = care_residual(n, m, A, bt, qs, x, res, f, &r_abs);
        if (!(r_abs < best_abs))
            break;
        memcpy(best, x, sq(n) * sizeof *x);
        last_gain = r_abs / best_abs;
        best_abs = r_abs;
        best_ratio = r_ratio;
        if (!(last_gain < 0.5))
            break;
    }
    if (!newton_accepts(best_ratio, last_gain))
        return LA_NO_CONVERGENCE;
    if (!all_finite(sq(n), best))
        return LA_NOT_FINITE;

    /* the closed loop A - G X must be stable, with a margin */
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            double s = A[i * n + j];
            int k;
            for (k = 0; k < n; ++k)
                s -= g[i * n + k] * best[k * n + j];
            ac[i * n + j] = s;
        }
    st = hurwitz_margin(n, ac, z, LA_RICCATI_MARGIN);
    if (st != LA_OK)
        return st == LA_NO_CONVERGENCE ? LA_NO_CONVERGENCE : LA_NOT_STABILISING;
    memcpy(X, best, sq(n) * sizeof *X);
    return LA_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* Discrete algebraic Riccati equation                                                                   */

/* For X: the closed loop ac = A - B K, K = (R + B^T X B)^-1 B^T X A, and the residual
 * res = A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q (symmetrised).  Returns ||res||_1 divided by
 * ||Q||_1 + ||X||_1 + ||A||_1^2 ||X||_1 + ||E||_F^2 (the size of the terms, as in care_residual), or -1 if
 * R + B^T X B is not positive definite; *abs_res = ||res||_1.  Scratch: lt (m x m), e, bx (m x n),
 * t (n x n). */
static double dare_residual(int n, int m, const double *A, const double *B, const double *Q,
                            const double *R, const double *X, double *ac, double *res, double *lt,
                            double *e, double *bx, double *t, double *abs_res)
{
    int i, j, k;
    double *rt = res; /* R + B^T X B, m x m, before res is needed */
    double scale, en, an;
    matmul_tn(m, n, n, B, X, bx); /* B^T X */
    for (i = 0; i < m; ++i)
        for (j = 0; j < m; ++j) {
            double s = R[i * m + j];
            for (k = 0; k < n; ++k)
                s += bx[i * n + k] * B[k * m + j];
            rt[i * m + j] = s;
        }
    if (cholesky(m, rt, lt) != LA_OK)
        return -1.0;
    la_matmul(m, n, n, bx, A, e); /* B^T X A */
    forward_subst(m, lt, n, e);   /* E = Lt^-1 B^T X A, so A^T X B Rt^-1 B^T X A = E^T E */
    memcpy(bx, e, (size_t)m * (size_t)n * sizeof *bx);
    backward_subst_t(m, lt, n, bx); /* K = Lt^-T E */
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            double s = A[i * n + j];
            for (k = 0; k < m; ++k)
                s -= B[i * m + k] * bx[k * n + j];
            ac[i * n + j] = s;
        }
    la_matmul(n, n, n, X, A, t); /* X A */
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            double s = Q[i * n + j] - X[i * n + j];
            for (k = 0; k < n; ++k)
                s += A[k * n + i] * t[k * n + j];
            for (k = 0; k < m; ++k)
                s -= e[k * n + i] * e[k * n + j];
            res[i * n + j] = s;
        }
    symmetrise(n, res);
    en = norm_fro((size_t)m * (size_t)n, e);
    an = norm1(n, n, A);
    scale = norm1(n, n, Q) + (1.0 + an * an) * norm1(n, n, X) + en * en;
    *abs_res = norm1(n, n, res);
    return scale > 0.0 ? *abs_res / scale : 0.0;
}

int la_dare(int n, int m, const double *A, const double *B, const double *Q, const double *R, double *X,
            LaWorkspace *ws)
{
    double *l, *bt, *gk, *hk, *ak, *w, *ya, *zg, *t, *t2, *best, *ac, *res;
    double best_abs, best_ratio, last_gain = 1.0;
    const size_t nn = sq(n);
    int i, it, st, step, converged = 0;

    st = riccati_args(n, m, A, B, Q, R, X, ws);
    if (st != LA_OK)
        return st;
    l = ws->mat[0];
    bt = ws->mat[1];
    gk = ws->mat[2];
    hk = ws->mat[3];
    ak = ws->mat[4];
    w = ws->mat[5];
    ya = ws->mat[6];
    zg = ws->mat[7];
    t = ws->mat[8];
    t2 = ws->mat[9];
    best = ws->mat[10];
    ac = ws->mat[11];

    st = input_weight(n, m, B, R, l, bt, gk);
    if (st != LA_OK)
        return st;
    memcpy(hk, Q, nn * sizeof *hk);
    symmetrise(n, hk);
    memcpy(ak, A, nn * sizeof *ak);

    for (it = 0; it < SDA_MAX_ITER; ++it) {
        double diff, nrm;
        size_t e;
        /* W = I + G_k H_k (nonsingular: G_k H_k has real non-negative eigenvalues) */
        la_matmul(n, n, n, gk, hk, w);
        for (i = 0; i < n; ++i)
            w[i * n + i] += 1.0;
        if (lu_factor_tol(n, w, ws->piv, 0.0) != LA_OK)
            return LA_NO_CONVERGENCE;
        memcpy(ya, ak, nn * sizeof *ya);
        lu_solve_raw(n, w, ws->piv, n, ya); /* W^-1 A_k */
        memcpy(zg, gk, nn * sizeof *zg);
        lu_solve_raw(n, w, ws->piv, n, zg); /* W^-1 G_k */
        /* G_k+1 = G_k + A_k (W^-1 G_k) A_k^T */
        la_matmul(n, n, n, ak, zg, t);
        for (i = 0; i < n; ++i) {
            int j, k;
            for (j = 0; j < n; ++j) {
                double s = 0.0;
                for (k = 0; k < n; ++k)
                    s += t[i * n + k] * ak[j * n + k];
                t2[i * n + j] = s;
            }
        }
        for (e = 0; e < nn; ++e)
            gk[e] += t2[e];
        symmetrise(n, gk);
        /* H_k+1 = H_k + A_k^T H_k (W^-1 A_k) */
        la_matmul(n, n, n, hk, ya, t);
        matmul_tn(n, n, n, ak, t, t2);
        symmetrise(n, t2);
        diff = norm1(n, n, t2);
        for (e = 0; e < nn; ++e)
            hk[e] += t2[e];
        /* A_k+1 = A_k W^-1 A_k */
        la_matmul(n, n, n, ak, ya, t);
        memcpy(ak, t, nn * sizeof *ak);
        if (!all_finite(nn, hk) || !all_finite(nn, gk) || !all_finite(nn, ak))
            return LA_NO_CONVERGENCE;
        nrm = norm1(n, n, hk);
        /* Converged when H no longer changes and A_k has gone to 0 (it decays like rho(Ac)^(2^k); without
         * this a problem with a unit-circle mode that H does not see, such as Q = 0, would "converge"). */
        if (diff <= SDA_TOL * nrm && norm1(n, n, ak) <= 1e-12 * (1.0 + norm1(n, n, A))) {
            converged = 1;
            break;
        }
    }
    if (!converged)
        return LA_NO_CONVERGENCE;

    /* Newton (Hewer) refinement while the residual at least halves, keeping the iterate with the smallest
     * residual; scratch: l (m x m), bt, gk (m x n), zg (n x n) */
    res = w;
    best_ratio = dare_residual(n, m, A, B, Q, R, hk, ac, res, l, bt, gk, zg, &best_abs);
    if (best_ratio < 0.0)
        return LA_NOT_STABILISING;
    memcpy(best, hk, nn * sizeof *best);
    for (step = 0; step < NEWTON_MAX_STEPS && best_abs > 0.0; ++step) {
        double r_abs, r_ratio;
        for (i = 0; i < n * n; ++i)
            ws->vec[i] = -res[i];
        if (kron_solve(n, ac, ws->vec, 1, ws) != LA_OK)
            break;
        for (i = 0; i < n * n; ++i)
            hk[i] += ws->vec[i];
        symmetrise(n, hk);
        r_ratio = dare_residual(n, m, A, B, Q, R, hk, ac, res, l, bt, gk, zg, &r_abs);
        if (r_ratio < 0.0 || !(r_abs < best_abs))
            break;
        memcpy(best, hk, nn * sizeof *best);
        last_gain = r_abs / best_abs;
        best_abs = r_abs;
        best_ratio = r_ratio;
        if (!(last_gain < 0.5))
            break;
    }
    if (!newton_accepts(best_ratio, last_gain))
        return LA_NO_CONVERGENCE;
    if (!all_finite(nn, best))
        return LA_NOT_FINITE;
    if (dare_residual(n, m, A, B, Q, R, best, ac, res, l, bt, gk, zg, &best_abs) < 0.0)
        return LA_NOT_STABILISING;
    st = schur_margin(n, ac, t, LA_RICCATI_MARGIN);
    if (st != LA_OK)
        return st == LA_NO_CONVERGENCE ? LA_NO_CONVERGENCE : LA_NOT_STABILISING;
    memcpy(X, best, nn * sizeof *X);
    return LA_OK;
}
