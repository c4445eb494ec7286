"""The native FMUs' dense linear algebra (fmus/common/native/linalg.c) against numpy and scipy.

linalg.c is compiled with the project's strict flags into a shared library in a temporary directory
(with a small test-only helper: sizeof(LaWorkspace) and a C timing loop) and called through ctypes.
Every figure is checked against an independent computation: scipy.linalg.expm / solve_continuous_are /
solve_discrete_are, numpy's eigenvalues, an extended-precision Taylor series for e^A, closed forms.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg

NATIVE = Path(__file__).resolve().parents[1] / "fmus" / "common" / "native"
STRICT = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-pedantic"]

LA_OK, LA_SINGULAR, LA_NO_CONVERGENCE, LA_NOT_STABILISING, LA_TOO_LARGE, LA_NOT_FINITE, LA_BAD_ARGUMENT = range(7)
REFUSED = (LA_NOT_STABILISING, LA_NO_CONVERGENCE)

# Test-only C: the workspace size, and a timing loop that keeps ctypes' call overhead out of the figures.
HELPER_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "linalg.h"

size_t la_test_workspace_size(void) { return sizeof(LaWorkspace); }

static double now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

/* which: 0 la_care, 1 la_dare, 2 la_expm (of A); microseconds per call, -1 if a call failed */
double la_test_time(int which, int n, int m, const double *A, const double *B, const double *Q, const double *R,
                    double *X, LaWorkspace *ws, int reps)
{
    int i, st = 0;
    double t0 = now_us();
    for (i = 0; i < reps; ++i) {
        if (which == 0)
            st |= la_care(n, m, A, B, Q, R, X, ws);
        else if (which == 1)
            st |= la_dare(n, m, A, B, Q, R, X, ws);
        else
            st |= la_expm(n, A, X, ws);
    }
    return st ? -1.0 : (now_us() - t0) / reps;
}
"""

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_V = ctypes.c_void_p


def _run(cmd):
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not found")
    d = tmp_path_factory.mktemp("native_linalg")
    src = NATIVE / "linalg.c"
    # as the FMUs build it (hidden visibility), and exported for ctypes
    hidden = _run([gcc, *STRICT, "-c", str(src), "-o", str(d / "linalg_hidden.o")])
    exported = _run([gcc, *STRICT, "-DLA_EXPORT_SYMBOLS", "-fstack-usage", "-c", str(src), "-o", str(d / "linalg.o")])
    assert hidden.returncode == 0, hidden.stderr
    assert exported.returncode == 0, exported.stderr
    (d / "helper.c").write_text(HELPER_C)
    helper = _run([gcc, "-std=c99", "-O2", "-fPIC", "-DLA_EXPORT_SYMBOLS", f"-I{NATIVE}", "-c", str(d / "helper.c"),
                   "-o", str(d / "helper.o")])
    assert helper.returncode == 0, helper.stderr
    link = _run([gcc, "-shared", "-o", str(d / "liblinalg.so"), str(d / "linalg.o"), str(d / "helper.o"), "-lm"])
    assert link.returncode == 0, link.stderr
    lib = ctypes.CDLL(str(d / "liblinalg.so"))
    sig = {
        "la_status_text": (ctypes.c_char_p, [ctypes.c_int]),
        "la_lu_factor": (ctypes.c_int, [ctypes.c_int, _D, _I]),
        "la_lu_solve": (ctypes.c_int, [ctypes.c_int, _D, _I, ctypes.c_int, _D]),
        "la_solve": (ctypes.c_int, [ctypes.c_int, _D, ctypes.c_int, _D, _V]),
        "la_inverse": (ctypes.c_int, [ctypes.c_int, _D, _D, _V]),
        "la_matmul": (None, [ctypes.c_int, ctypes.c_int, ctypes.c_int, _D, _D, _D]),
        "la_expm": (ctypes.c_int, [ctypes.c_int, _D, _D, _V]),
        "la_care": (ctypes.c_int, [ctypes.c_int, ctypes.c_int, _D, _D, _D, _D, _D, _V]),
        "la_dare": (ctypes.c_int, [ctypes.c_int, ctypes.c_int, _D, _D, _D, _D, _D, _V]),
        "la_is_hurwitz": (ctypes.c_int, [ctypes.c_int, _D, _V]),
        "la_is_schur": (ctypes.c_int, [ctypes.c_int, _D, _V]),
        "la_test_workspace_size": (ctypes.c_size_t, []),
        "la_test_time": (ctypes.c_double, [ctypes.c_int, ctypes.c_int, ctypes.c_int, _D, _D, _D, _D, _D, _V,
                                           ctypes.c_int]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return SimpleNamespace(lib=lib, dir=d, gcc=gcc, stderr=hidden.stderr + exported.stderr)


def _p(a):
    return a.ctypes.data_as(_D)


def _arr(a):
    return np.ascontiguousarray(a, dtype=np.float64)


class La:
    """ctypes wrappers: numpy in, (status, result) out; one workspace per instance."""

    def __init__(self, lib):
        self.lib = lib
        self.ws = ctypes.create_string_buffer(lib.la_test_workspace_size())

    def expm(self, a):
        a = _arr(a)
        out = np.full_like(a, np.nan)
        return self.lib.la_expm(a.shape[0], _p(a), _p(out), self.ws), out

    def care(self, A, B, Q, R, X=None):
        A, B, Q, R = (_arr(np.atleast_2d(m)) for m in (A, B, Q, R))
        X = np.zeros_like(A) if X is None else X
        return self.lib.la_care(A.shape[0], B.shape[1], _p(A), _p(B), _p(Q), _p(R), _p(X), self.ws), X

    def dare(self, A, B, Q, R, X=None):
        A, B, Q, R = (_arr(np.atleast_2d(m)) for m in (A, B, Q, R))
        X = np.zeros_like(A) if X is None else X
        return self.lib.la_dare(A.shape[0], B.shape[1], _p(A), _p(B), _p(Q), _p(R), _p(X), self.ws), X

    def solve(self, a, b):
        a, b = _arr(a), _arr(b).copy()
        nrhs = 1 if b.ndim == 1 else b.shape[1]
        return self.lib.la_solve(a.shape[0], _p(a), nrhs, _p(b), self.ws), b

    def inverse(self, a):
        a = _arr(a)
        out = np.zeros_like(a)
        return self.lib.la_inverse(a.shape[0], _p(a), _p(out), self.ws), out

    def hurwitz(self, a):
        a = _arr(a)
        return self.lib.la_is_hurwitz(a.shape[0], _p(a), self.ws)

    def schur(self, a):
        a = _arr(a)
        return self.lib.la_is_schur(a.shape[0], _p(a), self.ws)

    def time(self, which, A, B=None, Q=None, R=None, reps=100):
        A = _arr(A)
        B, Q, R = (_arr(np.eye(1)) if m is None else _arr(np.atleast_2d(m)) for m in (B, Q, R))
        X = np.zeros_like(A)
        return self.lib.la_test_time(which, A.shape[0], B.shape[1], _p(A), _p(B), _p(Q), _p(R), _p(X), self.ws, reps)


@pytest.fixture(scope="module")
def la(build):
    return La(build.lib)


def rel(x, ref):
    return float(np.linalg.norm(x - ref) / np.linalg.norm(ref))


# --------------------------------------------------------------------------------------------------------------
# the project's model (the 5-state linearised AUV, as auv_cosim builds it)

def auv_model():
    m, I, C_zw, C_zq, C_mw, C_mq, u0, A_d, G_d = 800.0, 660.0, -303.0, -300.0, 303.0, -360.0, 2.0, -0.1, 5.0
    M = np.array([[m, 0.0], [0.0, I]])
    D = u0 * np.array([[C_zw, C_zq + m], [C_mw, C_mq]])
    a = np.linalg.solve(M, D)
    C_zow, C_xow, rho, S_w, d_aw, c_w = 1.25 / (15 * math.pi / 180), 0.01, 1025.0, 0.2, -1.5, 0.2
    dyn = 0.5 * rho * S_w * u0**2
    gamma = np.linalg.solve(M, [-dyn * (C_zow - C_xow), dyn * (d_aw * (C_zow - C_xow) - 0.2 * c_w * C_zow)])
    A = np.zeros((5, 5))
    A[:2, :2] = a
    A[2, 1] = 1.0
    A[2, 4] = -A_d
    A[3, 0] = -1.0
    A[3, 2] = u0
    A[4, 4] = A_d
    B = np.array([[gamma[0]], [gamma[1]], [0.0], [0.0], [0.0]])
    G = np.array([[0.0], [0.0], [0.0], [0.0], [G_d]])
    C = np.zeros((1, 5))
    C[0, 3] = 1.0
    return A, B, G, C


def test_the_test_model_is_the_projects():
    from auv_cosim.linear_model import VehicleParams, linear_model

    model = linear_model(VehicleParams(), 2.0)
    for mine, theirs in zip(auv_model(), (model.A, model.B, model.G, model.C)):
        np.testing.assert_array_equal(mine, np.asarray(theirs, dtype=float).reshape(mine.shape))


def van_loan_matrix(A, Q, h):
    n = A.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -A
    big[:n, n:] = Q
    big[n:, n:] = A.T
    return big * h


def van_loan(A, Q, h, expm=scipy.linalg.expm):
    n = A.shape[0]
    e = expm(van_loan_matrix(A, Q, h))
    phi = e[n:, n:].T
    q_d = phi @ e[:n, n:]
    return phi, 0.5 * (q_d + q_d.T)


# --------------------------------------------------------------------------------------------------------------
# build

def test_strict_build_is_warning_free_and_self_contained(build):
    assert build.stderr == ""
    # no heap, no I/O: the object file needs nothing but <math.h> and <string.h>
    nm = shutil.which("nm")
    if nm is not None:
        undefined = set(_run([nm, "-u", str(build.dir / "linalg.o")]).stdout.split()) - {"U"}
        allowed = {"exp", "log", "atan2", "sqrt", "hypot", "frexp", "ldexp", "fabs", "memcpy", "memset", "memmove"}
        assert undefined <= allowed, undefined - allowed
    # stack: gcc's per-function frames; their sum bounds any call chain (there is no recursion)
    frames = {}
    for line in (build.dir / "linalg.su").read_text().splitlines():
        where, size, kind = line.split("\t")
        frames[where.rsplit(":", 3)[-1]] = int(size)
        assert "unbounded" not in kind
    assert max(frames.values()) < 2048, frames
    assert sum(frames.values()) < 8192, sum(frames.values())


def test_workspace_size(build):
    size = build.lib.la_test_workspace_size()
    assert size == 12 * 16 * 16 * 8 + 64 * 64 * 8 + 64 * 8 + 64 * 4 == 58112


def test_status_texts(build):
    texts = [build.lib.la_status_text(s).decode() for s in range(7)]
    assert texts[0] == "ok"
    assert len(set(texts)) == 7 and all(texts)
    assert build.lib.la_status_text(99).decode() == "unknown status"


# --------------------------------------------------------------------------------------------------------------
# LU, solve, inverse, product

def test_lu_solve_inverse_matmul_against_numpy(la, build):
    rng = np.random.default_rng(11)
    lib = build.lib
    for n in range(1, 21):
        a = rng.standard_normal((n, n)) + n * np.eye(n) * rng.uniform(0, 1)
        b = rng.standard_normal((n, 3))
        lu = a.copy()
        piv = np.zeros(n, dtype=np.intc)
        assert lib.la_lu_factor(n, _p(lu), piv.ctypes.data_as(_I)) == LA_OK
        x = b.copy()
        assert lib.la_lu_solve(n, _p(lu), piv.ctypes.data_as(_I), 3, _p(x)) == LA_OK
        ref = np.linalg.solve(a, b)
        assert rel(x, ref) < 1e-12
        if n <= 16:
            st, x2 = la.solve(a, b)
            assert st == LA_OK and rel(x2, ref) < 1e-12
            st, inv = la.inverse(a)
            assert st == LA_OK and rel(inv, np.linalg.inv(a)) < 1e-12
        k, m = int(rng.integers(0, 6)), int(rng.integers(1, 6))
        p, q = rng.standard_normal((n, k)), rng.standard_normal((k, m))
        c = np.full((n, m), np.nan)
        lib.la_matmul(n, k, m, _p(_arr(p)), _p(_arr(q)), _p(c))
        np.testing.assert_allclose(c, p @ q, rtol=1e-14, atol=1e-14)


def test_inverse_may_overwrite_its_input(la, build):
    a = np.array([[4.0, 1.0], [2.0, 3.0]])
    buf = a.copy()
    assert build.lib.la_inverse(2, _p(buf), _p(buf), la.ws) == LA_OK
    np.testing.assert_allclose(buf, np.linalg.inv(a), rtol=1e-15)


def test_solve_refusals(la, build):
    b = np.array([1.0, 2.0])
    for singular in (np.array([[1.0, 2.0], [2.0, 4.0]]), np.zeros((2, 2))):
        st, x = la.solve(singular, b)
        assert st == LA_SINGULAR
        np.testing.assert_array_equal(x, b)  # untouched on failure
        assert la.inverse(singular)[0] == LA_SINGULAR
    rng = np.random.default_rng(3)
    for _ in range(50):  # rank deficient in floating point: singular to working precision
        u, v = rng.standard_normal((5, 2)), rng.standard_normal((2, 5))
        assert la.solve(u @ v, np.ones(5))[0] == LA_SINGULAR
    assert la.solve(np.array([[1.0, np.nan], [0.0, 1.0]]), b)[0] == LA_NOT_FINITE
    assert la.solve(np.eye(2), np.array([np.inf, 0.0]))[0] == LA_NOT_FINITE
    assert la.solve(np.eye(17), np.ones(17))[0] == LA_TOO_LARGE
    assert build.lib.la_solve(0, _p(np.eye(1)), 1, _p(np.ones(1)), la.ws) == LA_BAD_ARGUMENT


# --------------------------------------------------------------------------------------------------------------
# matrix exponential

def expm_extended(a):
    """e^a by a 30-term Taylor series of 2^-s a (||2^-s a||_1 <= 0.05) in numpy's extended precision."""
    x = a.astype(np.longdouble)
    nrm = float(np.abs(a).sum(axis=0).max())
    s = max(0, math.ceil(math.log2(nrm / 0.05))) if nrm > 0 else 0
    x = x / np.longdouble(2) ** s
    n = a.shape[0]
    e = np.eye(n, dtype=np.longdouble)
    term = np.eye(n, dtype=np.longdouble)
    for k in range(1, 30):
        term = term @ x / k
        e = e + term
    for _ in range(s):
        e = e @ e
    return e.astype(np.float64)


def test_expm_random_against_scipy_and_extended_precision(la):
    """200 random matrices, n 1..16, ||A||_1 1e-4..1e2 (log-uniform).

    The accuracy claim is against an extended-precision Taylor series: 1e-13 relative (Frobenius).  Against
    scipy.linalg.expm the bound is looser because scipy (Al-Mohy & Higham 2009, fewer squarings) is itself
    off by up to ~3e-12 on some matrices of norm 10..100; every such discrepancy is checked to be scipy's.
    """
    rng = np.random.default_rng(2024)
    extended = np.finfo(np.longdouble).eps < 1e-18  # 80-bit long double (x86-64); else plain double
    worst_small = worst_large = worst_ext = 0.0
    for _ in range(200):
        n = int(rng.integers(1, 17))
        nrm = 10 ** rng.uniform(-4, 2)
        a = rng.standard_normal((n, n))
        a *= nrm / np.linalg.norm(a, 1)
        st, e = la.expm(a)
        assert st == LA_OK
        ref = scipy.linalg.expm(a)
        err = rel(e, ref)
        if nrm <= 5:
            worst_small = max(worst_small, err)
        else:
            worst_large = max(worst_large, err)
        if extended:
            exact = expm_extended(a)
            worst_ext = max(worst_ext, rel(e, exact))
            if err > 1e-13:  # then scipy is the one that is off
                assert rel(ref, exact) > 1e-13 > rel(e, exact)
    print(f"\nexpm vs scipy: max rel err {worst_small:.2e} (||A||_1 <= 5), {worst_large:.2e} (5..100); "
          f"vs extended-precision Taylor {worst_ext:.2e}")
    assert worst_small < 1e-13
    assert worst_large < 5e-12
    if extended:
        assert worst_ext < 1e-13


def test_expm_stiff_matrices_keep_their_relative_accuracy(la):
    """Large negative spectra (where the Pade numerator cancels; the trace shift removes it)."""
    rng = np.random.default_rng(6)
    for _ in range(20):
        n = int(rng.integers(1, 9))
        a = rng.standard_normal((n, n)) - rng.uniform(20, 90) * np.eye(n)
        st, e = la.expm(a)
        assert st == LA_OK and rel(e, expm_extended(a)) < 1e-13
    st, e = la.expm(np.array([[-80.0]]))
    assert st == LA_OK and abs(e[0, 0] / math.exp(-80.0) - 1) < 1e-15


def test_expm_closed_forms(la):
    for t in (1e-3, 0.3, 1.0, 2.5, 10.0, 100.0):  # rotation generator
        st, e = la.expm(np.array([[0.0, -t], [t, 0.0]]))
        assert st == LA_OK
        ref = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        assert np.abs(e - ref).max() < 1e-14 * max(1.0, t)
    for c in (1e-3, 1.0, 7.0, 60.0):  # nilpotent: e^N = I + N + N^2/2 + N^3/6 + N^4/24 exactly
        N = np.triu(np.arange(1.0, 26.0).reshape(5, 5), 1) * c / 25.0
        ref = np.eye(5) + N + N @ N / 2 + N @ N @ N / 6 + N @ N @ N @ N / 24
        st, e = la.expm(N)
        assert st == LA_OK and rel(e, ref) < 1e-14
    d = np.array([-30.0, -1.0, 0.0, 1e-5, 2.0, 40.0])  # diagonal
    st, e = la.expm(np.diag(d))
    assert st == LA_OK
    np.testing.assert_allclose(np.diag(e), np.exp(d), rtol=1e-13)  # ~ |d| eps, the condition of exp
    assert np.all(e[~np.eye(6, dtype=bool)] == 0.0)
    assert la.expm(np.zeros((3, 3)))[1].tolist() == np.eye(3).tolist()


def test_expm_in_place_and_refusals(la, build):
    a = np.array([[0.1, 2.0], [-0.3, 0.4]])
    buf = a.copy()
    assert build.lib.la_expm(2, _p(buf), _p(buf), la.ws) == LA_OK
    assert rel(buf, scipy.linalg.expm(a)) < 1e-15
    assert la.expm(np.array([[np.nan]]))[0] == LA_NOT_FINITE
    st, out = la.expm(np.array([[800.0]]))  # e^800 overflows
    assert st == LA_NOT_FINITE and np.isnan(out).all()  # out untouched
    assert la.expm(np.zeros((17, 17)))[0] == LA_TOO_LARGE


def test_expm_van_loan_of_the_auv_filter(la):
    A, B, G, C = auv_model()
    Q_o = B @ B.T + G @ G.T
    for h in (0.01, 0.05, 0.5):
        big = van_loan_matrix(A, Q_o, h)
        st, e = la.expm(big)
        assert st == LA_OK and rel(e, scipy.linalg.expm(big)) < 1e-14


# --------------------------------------------------------------------------------------------------------------
# Riccati equations

def random_riccati(rng, n, m, discrete):
    A = rng.standard_normal((n, n)) / math.sqrt(n)
    if discrete:
        A *= rng.uniform(0.5, 1.3)
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((n, n))
    Q = C.T @ C / n
    F = rng.standard_normal((m, m))
    R = F @ F.T / m + 0.5 * np.eye(m)
    return A, B, Q, R


def care_residual(A, B, Q, R, X):
    return A.T @ X + X @ A - X @ B @ np.linalg.solve(R, B.T @ X) + Q


def dare_residual(A, B, Q, R, X):
    return A.T @ X @ A - X - A.T @ X @ B @ np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A) + Q


@pytest.mark.parametrize("discrete", [False, True], ids=["care", "dare"])
def test_riccati_random_against_scipy(la, discrete):
    """200 random stabilisable/detectable problems, n 1..8, m 1..2.

    Problems whose solution is large against Q (||X||_F > 100 ||Q||_F: badly conditioned, where scipy's own
    error grows to 1e-7 while la_care / la_dare keep a residual at rounding level) are drawn again, after
    la_care / la_dare has been asserted to solve them.
    """
    rng = np.random.default_rng(77 if discrete else 76)
    ref_solver = scipy.linalg.solve_discrete_are if discrete else scipy.linalg.solve_continuous_are
    solver = la.dare if discrete else la.care
    residual = dare_residual if discrete else care_residual
    worst_err = worst_res = 0.0
    done = 0
    while done < 200:
        n, m = int(rng.integers(1, 9)), int(rng.integers(1, 3))
        A, B, Q, R = random_riccati(rng, n, m, discrete)
        st, X = solver(A, B, Q, R)
        assert st == LA_OK, (n, m)
        if np.linalg.norm(X) > 100 * np.linalg.norm(Q):
            continue
        done += 1
        ref = ref_solver(A, B, Q, R)
        assert np.array_equal(X, X.T)
        worst_err = max(worst_err, rel(X, ref))
        worst_res = max(worst_res, float(np.linalg.norm(residual(A, B, Q, R, X)) / np.linalg.norm(Q)))
        if discrete:
            K = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
            assert np.abs(np.linalg.eigvals(A - B @ K)).max() < 1.0
        else:
            assert np.linalg.eigvals(A - B @ np.linalg.solve(R, B.T @ X)).real.max() < 0.0
    print(f"\n{'dare' if discrete else 'care'} random: max rel err vs scipy {worst_err:.2e}, "
          f"max residual / ||Q|| {worst_res:.2e}")
    assert worst_err < 1e-10
    assert worst_res < 1e-11


def test_riccati_badly_conditioned_keeps_a_rounding_level_residual(la):
    """Unfiltered random problems (||X|| up to ~1e9 ||Q||): the residual relative to the terms stays tiny."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(100):
        n, m = int(rng.integers(4, 9)), 1
        A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
        C = rng.standard_normal((n, n))
        Q, R = C.T @ C, np.eye(1)
        st, X = la.care(A, B, Q, R)
        assert st == LA_OK
        XGX = X @ B @ np.linalg.solve(R, B.T @ X)
        scale = 2 * np.linalg.norm(A.T @ X) + np.linalg.norm(XGX) + np.linalg.norm(Q)
        worst = max(worst, float(np.linalg.norm(care_residual(A, B, Q, R, X)) / scale))
    assert worst < 1e-12


def test_riccati_homogeneous_problem_gives_zero(la):
    """Q = 0 with a stable A: X = 0 (the relative residual is then noise over noise; Newton's quadratic
    convergence is what accepts it)."""
    rng = np.random.default_rng(12)
    for _ in range(50):
        n = int(rng.integers(1, 9))
        A = rng.standard_normal((n, n))
        A -= (np.linalg.eigvals(A).real.max() + 0.5) * np.eye(n)
        st, X = la.care(A, rng.standard_normal((n, 2)), np.zeros((n, n)), np.eye(2))
        assert st == LA_OK and np.abs(X).max() < 1e-13
        Ad = A / (1.1 * np.abs(np.linalg.eigvals(A)).max())
        st, X = la.dare(Ad, rng.standard_normal((n, 2)), np.zeros((n, n)), np.eye(2))
        assert st == LA_OK and np.abs(X).max() < 1e-13


def test_auv_design_equations(la):
    """The project's shapes: control ARE (A, B, C^T C, 30), filter ARE (A^T, C^T, B B^T + G G^T, 0.1), and the
    sampled filter's DARE (Phi^T, C^T, Q_d, R_o / h) at h = 0.05 s (Phi, Q_d by Van Loan)."""
    A, B, G, C = auv_model()
    Q_c, R_c = C.T @ C, np.array([[30.0]])
    st, P = la.care(A, B, Q_c, R_c)
    assert st == LA_OK
    assert rel(P, scipy.linalg.solve_continuous_are(A, B, Q_c, R_c)) < 1e-10
    assert np.linalg.eigvals(A - B @ B.T @ P / 30.0).real.max() < 0.0

    Q_o, R_o = B @ B.T + G @ G.T, np.array([[0.1]])
    st, S = la.care(A.T, C.T, Q_o, R_o)
    assert st == LA_OK
    assert rel(S, scipy.linalg.solve_continuous_are(A.T, C.T, Q_o, R_o)) < 1e-10
    assert np.linalg.eigvals(A - S @ C.T @ C / 0.1).real.max() < 0.0

    for h in (0.05, 0.01, 0.2):
        phi, q_d = van_loan(A, Q_o, h)
        r_d = R_o / h
        ref = scipy.linalg.solve_discrete_are(phi.T, C.T, q_d, r_d)
        st, Pd = la.dare(phi.T, C.T, q_d, r_d)
        assert st == LA_OK and rel(Pd, ref) < 1e-10
        # the whole native chain: Phi and Q_d from la_expm
        phi_n, q_d_n = van_loan(A, Q_o, h, expm=lambda a: la.expm(a)[1])
        assert rel(phi_n, phi) < 1e-14 and rel(q_d_n, q_d) < 1e-13
        st, Pn = la.dare(phi_n.T, C.T, q_d_n, r_d)
        assert st == LA_OK and rel(Pn, ref) < 1e-10


def test_riccati_output_may_alias_an_input(la, build):
    A, B, G, C = auv_model()
    Q = _arr(C.T @ C)
    ref = scipy.linalg.solve_continuous_are(A, B, Q, np.array([[30.0]]))
    st = build.lib.la_care(5, 1, _p(_arr(A)), _p(_arr(B)), _p(Q), _p(_arr([[30.0]])), _p(Q), la.ws)
    assert st == LA_OK and rel(Q, ref) < 1e-10


ROT = np.array([[0.0, 1.0], [-1.0, 0.0]])
ROT_D = np.array([[math.cos(0.3), math.sin(0.3)], [-math.sin(0.3), math.cos(0.3)]])
E1, E2, E3 = np.array([[1.0], [0.0]]), np.array([[0.0], [1.0]]), np.array([[0.0], [0.0], [1.0]])

NO_STABILISING_CARE = {
    "unstable uncontrollable mode": (np.diag([1.0, -1.0]), E2, np.eye(2)),
    "unstable uncontrollable mode, coupled": (np.array([[0.5, 0.0], [1.0, -1.0]]), E2, np.eye(2)),
    "uncontrollable mode on the imaginary axis": (scipy.linalg.block_diag(0.7 * ROT, -1.0), E3, np.eye(3)),
    "uncontrollable mode at 0": (np.diag([0.0, -1.0]), E2, np.eye(2)),
    "unobservable modes on the imaginary axis (Q = 0)": (ROT, E2, np.zeros((2, 2))),
    "unobservable integrator": (np.array([[0.0, 1.0], [0.0, -1.0]]), E2, np.diag([0.0, 1.0])),
    "B = 0, unstable": (np.array([[0.2]]), np.zeros((1, 1)), np.eye(1)),
}

NO_STABILISING_DARE = {
    "unstable uncontrollable mode": (np.diag([1.5, 0.5]), E2, np.eye(2)),
    "unstable uncontrollable mode, coupled": (np.array([[1.5, 0.0], [1.0, 0.3]]), E2, np.eye(2)),
    "uncontrollable mode on the unit circle": (scipy.linalg.block_diag(ROT_D, 0.5), E3, np.eye(3)),
    "uncontrollable mode at -1": (np.diag([-1.0, 0.3]), E2, np.eye(2)),
    "unobservable modes on the unit circle (Q = 0)": (ROT_D, E2, np.zeros((2, 2))),
    "unobservable mode at 1": (np.array([[1.0, 1.0], [0.0, 0.5]]), E2, np.diag([0.0, 1.0])),
}


@pytest.mark.parametrize("case", list(NO_STABILISING_CARE))
def test_care_refuses_problems_without_a_stabilising_solution(la, case):
    A, B, Q = NO_STABILISING_CARE[case]
    X = np.full(A.shape, 7.0)
    st, X = la.care(A, B, Q, np.eye(B.shape[1]), X)
    assert st in REFUSED
    assert (X == 7.0).all()  # untouched


@pytest.mark.parametrize("case", list(NO_STABILISING_DARE))
def test_dare_refuses_problems_without_a_stabilising_solution(la, case):
    A, B, Q = NO_STABILISING_DARE[case]
    st, _ = la.dare(A, B, Q, np.eye(B.shape[1]))
    assert st in REFUSED


def test_riccati_refuses_an_unstabilisable_mode_in_any_coordinates(la):
    """The coupled unstable uncontrollable mode under 200 random similarity transforms (generic rounding)."""
    rng = np.random.default_rng(8)
    for solver, A in ((la.care, np.array([[0.5, 0.0], [1.0, -1.0]])), (la.dare, np.array([[1.5, 0.0], [1.0, 0.3]]))):
        for _ in range(100):
            T = rng.standard_normal((2, 2)) + 2 * np.eye(2)
            Ti = np.linalg.inv(T)
            assert solver(T @ A @ Ti, T @ E2, Ti.T @ Ti, np.eye(1))[0] in REFUSED


@pytest.mark.parametrize("solver", ["care", "dare"])
def test_riccati_argument_refusals(la, solver):
    f = getattr(la, solver)
    A, B, Q, R = np.eye(2) * 0.5, np.ones((2, 1)), np.eye(2), np.eye(1)
    bad = A.copy()
    bad[0, 1] = np.nan
    assert f(bad, B, Q, R)[0] == LA_NOT_FINITE
    assert f(A, B, Q, np.array([[np.inf]]))[0] == LA_NOT_FINITE
    assert f(np.eye(9) * 0.5, np.ones((9, 1)), np.eye(9), R)[0] == LA_TOO_LARGE
    assert f(A, np.ones((2, 9)), Q, np.eye(9))[0] == LA_TOO_LARGE
    assert f(A, B, Q, np.array([[0.0]]))[0] == LA_SINGULAR  # R not positive definite
    assert f(A, B, Q, np.array([[-1.0]]))[0] == LA_SINGULAR


# --------------------------------------------------------------------------------------------------------------
# stability tests

def test_hurwitz_and_schur_agree_with_numpy(la):
    """200 random matrices (n 1..16, half of them badly scaled by a diagonal similarity) whose spectral
    abscissa / radius is 1e-6..1 away from the boundary, on either side."""
    rng = np.random.default_rng(99)
    for _ in range(200):
        n = int(rng.integers(1, 17))
        M = rng.standard_normal((n, n)) * rng.uniform(0.1, 10)
        lam = np.linalg.eigvals(M)
        gap = 10 ** rng.uniform(-6, 0) * rng.choice([-1.0, 1.0])
        H = M - (lam.real.max() + gap) * np.eye(n)  # abscissa -gap
        S = M / np.abs(lam).max() * (1.0 + gap)  # radius 1 + gap
        if rng.random() < 0.5:
            d = 10 ** rng.uniform(-3, 3, n)
            H, S = (d[:, None] * X / d[None, :] for X in (H, S))
        abscissa = np.linalg.eigvals(H).real.max()
        radius = np.abs(np.linalg.eigvals(S)).max()
        assert abs(abscissa) > 0.9e-6 and abs(radius - 1.0) > 0.9e-6
        assert la.hurwitz(H) == (LA_OK if abscissa < 0 else LA_NOT_STABILISING), (n, gap)
        assert la.schur(S) == (LA_OK if radius < 1 else LA_NOT_STABILISING), (n, gap)


def test_stability_on_the_boundary(la):
    A, B, G, C = auv_model()
    assert la.hurwitz(A) == LA_NOT_STABILISING  # two integrators (eigenvalue 0)
    assert la.hurwitz(np.zeros((3, 3))) == LA_NOT_STABILISING
    assert la.hurwitz(scipy.linalg.block_diag(3 * ROT, -np.eye(2))) == LA_NOT_STABILISING
    assert la.hurwitz(-np.eye(16)) == LA_OK
    assert la.schur(np.eye(4)) == LA_NOT_STABILISING
    assert la.schur(ROT_D) == LA_NOT_STABILISING
    assert la.schur(scipy.linalg.expm(A * 0.05)) == LA_NOT_STABILISING
    assert la.schur(0.999999 * ROT_D) == LA_OK
    assert la.schur(np.zeros((16, 16))) == LA_OK
    cyclic = np.roll(np.eye(16), 1, axis=1)  # roots of unity: the QR iteration needs its exceptional shifts
    assert la.schur(cyclic) == LA_NOT_STABILISING and la.schur(0.99 * cyclic) == LA_OK
    assert la.hurwitz(cyclic - 1.01 * np.eye(16)) == LA_OK and la.hurwitz(cyclic - 0.99 * np.eye(16)) != LA_OK
    jordan = -np.eye(8) + np.diag(np.ones(7), 1)  # defective: eigenvalue -1, condition ~ eps^(-7/8)
    assert la.hurwitz(jordan) == LA_OK and la.hurwitz(-jordan) == LA_NOT_STABILISING
    assert la.hurwitz(np.array([[np.nan]])) == LA_NOT_FINITE
    assert la.schur(np.eye(17)) == LA_TOO_LARGE


# --------------------------------------------------------------------------------------------------------------
# re-entrancy and cost

def test_threads_with_their_own_workspaces_agree_with_one_thread(build):
    rng = np.random.default_rng(4)
    problems = [random_riccati(rng, 6, 2, discrete=False) for _ in range(40)]
    ref = [La(build.lib).care(*p)[1] for p in problems]
    results = {}

    def work(k):
        la_k = La(build.lib)
        results[k] = [la_k.care(*p) for p in problems for _ in range(3)]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(4):
        for i, (st, X) in enumerate(results[k]):
            assert st == LA_OK and np.array_equal(X, ref[i // 3])


def test_cost(la, capsys):
    """Microseconds per call from a C loop (printed, not asserted)."""
    A, B, G, C = auv_model()
    Q_o = B @ B.T + G @ G.T
    phi, q_d = van_loan(A, Q_o, 0.05)
    rng = np.random.default_rng(0)
    A8, B8 = rng.standard_normal((8, 8)) / math.sqrt(8), rng.standard_normal((8, 2))
    figures = {
        "la_care n=5 (control ARE)": la.time(0, A, B, C.T @ C, [[30.0]], reps=2000),
        "la_care n=5 (filter ARE)": la.time(0, A.T, C.T, Q_o, [[0.1]], reps=2000),
        "la_care n=8 m=2": la.time(0, A8, B8, np.eye(8), np.eye(2), reps=300),
        "la_dare n=5 (sampled filter)": la.time(1, phi.T, C.T, q_d, [[0.1 / 0.05]], reps=2000),
        "la_dare n=8 m=2": la.time(1, A8, B8, np.eye(8), np.eye(2), reps=300),
        "la_expm n=10 (Van Loan)": la.time(2, van_loan_matrix(A, Q_o, 0.05), reps=20000),
    }
    with capsys.disabled():
        print("\nnative linalg cost (us/call): " + ", ".join(f"{k}: {v:.1f}" for k, v in figures.items()))
    assert all(v > 0 for v in figures.values())
