"""Brent's bracketing root finder, iterate for iterate as ``scipy.optimize.brentq``.

The library finds two roots while it builds its components: the depth that
puts the vehicle at its initial altitude (:class:`auv_cosim.plant.Plant`) and
the propeller rate of the surge trim
(:func:`auv_cosim.vehicle.trim_propeller_rate`).  Importing
``scipy.optimize`` for them cost 0.3-1 s of every process that builds a
plant or a controller (its docstring machinery; ``auv-cosim simulate`` and
every FMU process pay it), more than the whole 100 s run.  This is the same
algorithm as scipy's C ``brentq`` (``scipy/optimize/Zeros/brentq.c``, Brent
1973 ch. 4 in the form of Press et al.): the same operations in the same
order on IEEE doubles, so the same iterates and the same root, bit for bit
(``tests/test_roots.py`` checks it against scipy); the native FMUs port the
same C code (``fmus/plant/native/model.c``, ``fmus/common/native/auv_vehicle.c``).
"""

from __future__ import annotations

import math

#: scipy's default and smallest relative tolerance, 4 machine epsilons.
RTOL_DEFAULT = 4.0 * 2.220446049250313e-16


def _sign_bit(x: float) -> bool:
    return math.copysign(1.0, x) < 0.0


def _value(f, x: float) -> float:
    fx = float(f(x))
    if math.isnan(fx):  # scipy refuses a NaN the same way
        raise ValueError(f"The function value at x={x:f} is NaN; solver cannot continue.")
    return fx


def brentq(f, a: float, b: float, xtol: float = 2e-12, rtol: float = RTOL_DEFAULT, maxiter: int = 100) -> float:
    """A root of ``f`` in the bracket [a, b] (``f(a)`` and ``f(b)`` of opposite signs).

    Parameters
    ----------
    f : callable
        ``float -> float``.
    a, b : float
        The bracket's ends.
    xtol, rtol : float
        The root is within ``xtol + rtol |x|`` of the returned ``x`` (scipy's
        meaning and defaults; ``xtol > 0``, ``rtol >= 4 eps``).
    maxiter : int
        Most iterations.

    Returns
    -------
    float
        The root, equal to ``scipy.optimize.brentq(f, a, b, xtol, rtol, maxiter)``.

    Raises
    ------
    ValueError
        ``xtol`` or ``rtol`` too small, ``f(a)`` and ``f(b)`` of the same sign, or ``f`` NaN.
    RuntimeError
        No convergence in ``maxiter`` iterations.
    """
    if xtol <= 0:
        raise ValueError(f"xtol too small ({xtol:g} <= 0)")
    if rtol < RTOL_DEFAULT:
        raise ValueError(f"rtol too small ({rtol:g} < {RTOL_DEFAULT:g})")
    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = _value(f, xpre), _value(f, xcur)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if _sign_bit(fpre) == _sign_bit(fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(int(maxiter)):
        if fpre != 0.0 and fcur != 0.0 and _sign_bit(fpre) != _sign_bit(fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):  # keep the best estimate in xcur
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # secant
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # inverse quadratic extrapolation
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):  # a good short step
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0.0 else -delta)
        fcur = _value(f, xcur)
    raise RuntimeError(f"Failed to converge after {int(maxiter)} iterations, value is {xcur}.")
