"""auv_cosim.roots.brentq against scipy.optimize.brentq: the same root, bit for bit, and the same refusals."""

import math

import numpy as np
import pytest
import scipy.optimize

from auv_cosim.roots import brentq


def _functions():
    rng = np.random.default_rng(7)
    cases = [
        (lambda x: x * x - 2.0, 0.0, 2.0, 2e-12),
        (lambda x: math.cos(x) - x, 0.0, 1.0, 1e-14),
        (lambda x: x**3 - 2.0 * x - 5.0, 2.0, 3.0, 2e-12),
        (lambda x: math.exp(x) - 1e3, 0.0, 20.0, 1e-12),
        (lambda x: math.atan(x - 0.3), -50.0, 40.0, 2e-12),
        (lambda x: (x - 1.0) ** 5, 0.0, 3.0, 2e-12),  # flat root: scipy gives up after 100 iterations
        (lambda x: (x - 1.0) ** 3, 0.0, 3.0, 1e-10),  # flat root: many bisections
        (lambda x: x, -1.0, 1.0, 2e-12),
        (lambda x: math.tanh(1e3 * (x - 0.123)), -1.0, 1.0, 1e-15),
    ]
    for _ in range(40):  # random cubics with a sign change over their bracket
        c = rng.normal(size=4)
        a, b = sorted(rng.uniform(-5.0, 5.0, 2))
        f = np.polynomial.Polynomial(c)
        if f(a) * f(b) < 0.0:
            cases.append((lambda x, f=f: float(f(x)), float(a), float(b), float(10.0 ** rng.uniform(-15, -6))))
    return cases


def test_brentq_equals_scipy_bit_for_bit():
    cases = _functions()
    assert len(cases) > 20
    converged = 0
    for f, a, b, xtol in cases:
        try:
            theirs = scipy.optimize.brentq(f, a, b, xtol=xtol)
        except RuntimeError:  # (x - 1)^5: 100 iterations are not enough for scipy either
            with pytest.raises(RuntimeError):
                brentq(f, a, b, xtol=xtol)
            continue
        ours = brentq(f, a, b, xtol=xtol)
        assert ours == theirs, (a, b, xtol, ours, theirs)
        converged += 1
    assert converged >= 20


def test_brentq_converges_to_the_known_roots():
    assert brentq(lambda x: x * x - 2.0, 0.0, 2.0, xtol=1e-15) == pytest.approx(math.sqrt(2.0), abs=2e-15)
    assert brentq(lambda x: math.cos(x) - x, 0.0, 1.0, xtol=1e-15) == pytest.approx(0.7390851332151607, abs=2e-15)
    assert brentq(lambda x: x - 0.25, 0.25, 1.0) == 0.25  # a bracket end that is the root


def test_brentq_refuses_as_scipy_does():
    for kwargs, error in (({"xtol": 0.0}, ValueError), ({"rtol": 1e-17}, ValueError)):
        with pytest.raises(error):
            brentq(lambda x: x, -1.0, 1.0, **kwargs)
        with pytest.raises(error):
            scipy.optimize.brentq(lambda x: x, -1.0, 1.0, **kwargs)
    with pytest.raises(ValueError, match="different signs"):
        brentq(lambda x: x * x + 1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        brentq(lambda x: math.nan if x > 0.1 else -1.0, -1.0, 1.0)
    with pytest.raises(RuntimeError, match="converge"):
        brentq(lambda x: (x - 1.0) ** 5, 0.0, 3.0, xtol=1e-300, maxiter=5)
    with pytest.raises(RuntimeError):
        scipy.optimize.brentq(lambda x: (x - 1.0) ** 5, 0.0, 3.0, xtol=1e-300, maxiter=5)


def test_library_roots_need_no_scipy_optimize():
    """Building a plant and a controller (their two roots) imports no scipy.optimize."""
    import subprocess
    import sys

    code = ("import sys; from auv_cosim.parameters import make_plant, make_controller; "
            "make_plant({}); make_controller({}); print('scipy.optimize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
