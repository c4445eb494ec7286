"""Altimeter geometry (paper Section 3.1): closest floor point, y, theta* and f.

For a vehicle at (x_c, z_c) the closest floor point (s, z*(s)) minimises the
squared distance D^2(s) = (s - x_c)^2 + (z*(s) - z_c)^2, so it solves
``g(s) = (s - x_c) + (z*(s) - z_c) z*'(s) = 0``.

* Inclined line: closed form (``profile.closest``).
* Other profiles: Newton's method on g, warm-started from the previous
  closest point, each step limited and halved until D^2 does not increase, so
  the point moves continuously along the floor.  A local minimum at a
  distance d below half the floor's smallest radius of curvature
  (1 / ``profile.curvature_bound``) is the global one (the vehicle is inside
  the floor's tubular neighbourhood, where every point has one foot).
  Otherwise, and only then, the search also samples the window
  |s - x_c| <= d, which must contain the global minimiser, and refines every
  sampled local minimum: the reading is the closest point, not the nearest
  local one, and a far branch is only taken when it is closer.

Outputs:

* y = +-sqrt((x_c - s)^2 + (z_c - z*(s))^2), positive when the floor is below;
* theta* = -atan(dz*/dx) at s;
* f = -d theta*/dt = z*''/(1 + z*'^2) * ds/dt with
  ds/dt = (x_c' + z*'(s) z_c') / g'(s) from implicit differentiation of g,
  g'(s) = 1 + z*'^2 + (z* - z_c) z*''.
"""

from __future__ import annotations

import math
from typing import NamedTuple

#: Samples of the fallback window scan per smallest radius of curvature.
_SCAN_PER_RADIUS = 4
#: Upper bound on the samples of one fallback scan.
_SCAN_MAX = 4096


class AltimeterReading(NamedTuple):
    """Geometry of the vehicle relative to the floor at one instant.

    A named tuple (built once per reading, on the plant's hot path: a frozen
    dataclass costs about 1 us more to build).
    """

    altitude: float  #: signed orthogonal distance y (m)
    closest_x: float  #: x of the closest floor point (m)
    floor_z: float  #: z*(x_c), floor depth right under the vehicle (m)
    theta_star: float  #: floor slope angle theta* at the closest point (rad)
    f: float  #: disturbance f = -d theta*/dt (rad/s)


def _evaluator(profile):
    ev = getattr(profile, "z_dz_d2z", None)
    if ev is None:
        def ev(x, z=profile.z, dz=profile.dz, d2z=profile.d2z):
            return z(x), dz(x), d2z(x)
    return ev


def _newton(ev, x_c: float, z_c: float, s: float, tol: float) -> tuple:
    """Safeguarded Newton from ``s``; returns (s, z*, z*', z*'', D^2) at the local minimum."""
    z, dz, d2z = ev(s)
    ex, ez = s - x_c, z - z_c
    d2 = ex * ex + ez * ez
    # The global minimiser lies within sqrt(D^2(s)) of x_c, so no step needs
    # to be longer than twice that.
    max_step = 2.0 * math.sqrt(d2) + 1.0
    for _ in range(100):
        g = ex + ez * dz
        slope2 = 1.0 + dz * dz
        gp = slope2 + ez * d2z
        if gp <= 1e-9 * slope2:
            # Beyond the centre of curvature Newton heads for a maximum; the
            # Gauss-Newton step still descends the distance.
            gp = slope2
        step = -g / gp
        if step > max_step:
            step = max_step
        elif step < -max_step:
            step = -max_step
        for _ in range(60):
            s_new = s + step
            z_n, dz_n, d2z_n = ev(s_new)
            ex_n, ez_n = s_new - x_c, z_n - z_c
            d2_new = ex_n * ex_n + ez_n * ez_n
            # Near the minimum D^2 is flat to rounding: there a short step is
            # Newton's quadratic convergence and is taken without the test.
            if d2_new <= d2 or abs(step) <= 1e-7 * (1.0 + abs(s)):
                break
            step *= 0.5
        else:
            break
        s, z, dz, d2z, ex, ez, d2 = s_new, z_n, dz_n, d2z_n, ex_n, ez_n, d2_new
        if abs(step) <= tol * (1.0 + abs(s)):
            break
    return s, z, dz, d2z, d2


def _closest(profile, x_c: float, z_c: float, s0: float | None, tol: float) -> tuple:
    """(s, z*, z*', z*'', D^2) at the closest floor point."""
    exact = getattr(profile, "closest", None)
    ev = _evaluator(profile)
    if exact is not None:
        s = exact(x_c, z_c)
        z, dz, d2z = ev(s)
        ex, ez = s - x_c, z - z_c
        return s, z, dz, d2z, ex * ex + ez * ez
    best = _newton(ev, x_c, z_c, x_c if s0 is None else s0, tol)
    kappa = getattr(profile, "curvature_bound", math.inf)
    d = math.sqrt(best[4])
    if 2.0 * d * kappa < 1.0:
        return best
    # Fallback: sample the window that holds the global minimiser and refine
    # the sampled local minima of D that can beat the best one: D changes by
    # at most h sqrt(1 + z*'^2) between samples h apart.
    radius = 1.0 / kappa if kappa > 0.0 else math.inf
    n = int(min(_SCAN_MAX, max(8, math.ceil(2.0 * d / radius * _SCAN_PER_RADIUS)))) + 1
    lo, h = x_c - d, 2.0 * d / (n - 1)
    dist, margin = [], []
    for i in range(n):
        s = lo + i * h
        z, dz, _ = ev(s)
        dist.append(math.hypot(s - x_c, z - z_c))
        margin.append(1.5 * h * math.sqrt(1.0 + dz * dz))
    best_d = d
    for i in range(n):
        here = dist[i]
        if here - margin[i] >= best_d:
            continue
        if (i == 0 or dist[i - 1] >= here) and (i == n - 1 or dist[i + 1] >= here) and abs(lo + i * h - best[0]) > h:
            cand = _newton(ev, x_c, z_c, lo + i * h, tol)
            if cand[4] < best[4]:
                best, best_d = cand, math.sqrt(cand[4])
    return best


def closest_point(profile, x_c: float, z_c: float, s0: float | None = None, tol: float = 1e-12) -> float:
    """Abscissa s of the floor point closest to (x_c, z_c) (m).

    Parameters
    ----------
    profile : seabed profile (see :mod:`auv_cosim.seabed`)
    x_c, z_c : vehicle position (m, z down)
    s0 : previous closest abscissa (warm start); ``x_c`` if None
    tol : convergence tolerance on the Newton step, relative to 1 + |s| (m)
    """
    return _closest(profile, x_c, z_c, s0, tol)[0]


def altimeter_reading(profile, x_c: float, z_c: float, x_dot: float, z_dot: float, s0: float | None = None):
    """Altitude, closest point, theta* and f for a vehicle at (x_c, z_c) moving at (x_dot, z_dot) (m/s).

    Returns an :class:`AltimeterReading`.
    """
    s, zs, dzs, d2zs, d2 = _closest(profile, x_c, z_c, s0, 1e-12)
    dist = math.sqrt(d2)
    altitude = dist if zs >= z_c else -dist
    slope2 = 1.0 + dzs * dzs
    f = 0.0
    if d2zs != 0.0:
        gp = slope2 + (zs - z_c) * d2zs
        if gp > 1e-12:
            f = d2zs / slope2 * (x_dot + dzs * z_dot) / gp
    floor_z = zs if s == x_c else profile.z(x_c)
    return AltimeterReading(altitude=altitude, closest_x=s, floor_z=floor_z, theta_star=-math.atan(dzs), f=f)
