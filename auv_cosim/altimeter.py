"""Altimeter geometry (paper Section 3.1): closest floor point, y, theta* and f.

For a vehicle at (x_c, z_c) the closest floor point (s, z*(s)) solves
``g(s) = (s - x_c) + (z*(s) - z_c) z*'(s) = 0`` (stationarity of the squared
distance).  The search is Newton's method warm-started from the previous
closest point, with steps limited and checked to decrease the distance, so
the point moves continuously along the floor and never jumps to a far branch.

* y = +-sqrt((x_c - s)^2 + (z_c - z*(s))^2), positive when the floor is below;
* theta* = -atan(dz*/dx) at s;
* f = -d theta*/dt = z*''/(1 + z*'^2) * ds/dt with
  ds/dt = (x_c' + z*'(s) z_c') / g'(s) from implicit differentiation of g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class AltimeterReading:
    """Geometry of the vehicle relative to the floor at one instant."""

    altitude: float  #: signed orthogonal distance y (m)
    closest_x: float  #: x of the closest floor point (m)
    floor_z: float  #: z*(x_c), floor depth right under the vehicle (m)
    theta_star: float  #: floor slope angle theta* at the closest point (rad)
    f: float  #: disturbance f = -d theta*/dt (rad/s)


def _distance2(profile, s: float, x_c: float, z_c: float) -> float:
    dz = profile.z(s) - z_c
    dx = s - x_c
    return dx * dx + dz * dz


def closest_point(profile, x_c: float, z_c: float, s0: float | None = None, tol: float = 1e-12) -> float:
    """Abscissa s of the floor point closest to (x_c, z_c) (m).

    Parameters
    ----------
    profile : seabed profile with ``z``, ``dz``, ``d2z``
    x_c, z_c : vehicle position (m, z down)
    s0 : previous closest abscissa (warm start); ``x_c`` if None
    tol : convergence tolerance on the Newton step (m)
    """
    s = x_c if s0 is None else s0
    d2 = _distance2(profile, s, x_c, z_c)
    max_step = math.sqrt(d2) + 1.0
    for _ in range(50):
        zs, dzs, d2zs = profile.z(s), profile.dz(s), profile.d2z(s)
        g = (s - x_c) + (zs - z_c) * dzs
        gp = 1.0 + dzs * dzs + (zs - z_c) * d2zs
        if gp <= 1e-9:
            # Beyond the centre of curvature: Newton would head for a maximum;
            # a gradient step still descends the distance.
            gp = 1.0 + dzs * dzs
        step = -g / gp
        if abs(step) > max_step:
            step = math.copysign(max_step, step)
        # Halve the step until the distance does not increase (safeguard).
        for _ in range(30):
            s_new = s + step
            d2_new = _distance2(profile, s_new, x_c, z_c)
            if d2_new <= d2 * (1.0 + 1e-15) + 1e-300:
                break
            step *= 0.5
        else:
            return s
        s, d2 = s_new, d2_new
        if abs(step) < tol * (1.0 + abs(s)):
            break
    return s


def altimeter_reading(profile, x_c: float, z_c: float, x_dot: float, z_dot: float, s0: float | None = None):
    """Altitude, closest point, theta* and f for a vehicle at (x_c, z_c) moving at (x_dot, z_dot).

    Returns an :class:`AltimeterReading`.
    """
    s = closest_point(profile, x_c, z_c, s0)
    zs, dzs, d2zs = profile.z(s), profile.dz(s), profile.d2z(s)
    dist = math.hypot(x_c - s, z_c - zs)
    altitude = dist if zs >= z_c else -dist
    gp = 1.0 + dzs * dzs + (zs - z_c) * d2zs
    s_dot = (x_dot + dzs * z_dot) / gp if gp > 1e-12 else 0.0
    f = d2zs / (1.0 + dzs * dzs) * s_dot
    return AltimeterReading(
        altitude=altitude,
        closest_x=s,
        floor_z=profile.z(x_c),
        theta_star=-math.atan(dzs),
        f=f,
    )
