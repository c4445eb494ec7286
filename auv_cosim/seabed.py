"""Seabed profiles z*(x) (m, positive down) with their first two derivatives.

Every profile offers ``z(x)``, ``dz(x)`` (dz*/dx) and ``d2z(x)`` (d^2 z*/dx^2)
on floats; the altimeter (:mod:`auv_cosim.altimeter`) needs nothing else.
``make_profile(kind, **params)`` builds one from the flat parameters an FMU
or an SSV file carries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PROFILE_KINDS = ("line", "parabola", "sinusoid", "csv", "random")


@dataclass(frozen=True)
class InclinedLine:
    """Inclined line z*(x) = z0 - tan(slope) x; a positive slope (rad) climbs (Figs. 3, 7)."""

    slope: float = 0.5
    z0: float = 0.0

    def z(self, x: float) -> float:
        return self.z0 - math.tan(self.slope) * x

    def dz(self, x: float) -> float:
        return -math.tan(self.slope)

    def d2z(self, x: float) -> float:
        return 0.0


@dataclass(frozen=True)
class Parabola:
    """Parabola z*(x) = z0 - curvature * x^2 / length_scale (Figs. 4, 8).

    The paper prints z* = -0.15 x*^2 + z0 with x* in an unstated length unit;
    x* = x / length_scale with length_scale = 100 m gives a floor that climbs
    to a 0.55 rad slope 200 m (100 s at 2 m/s) from its vertex at x = 0.
    Here written per metre: z = z0 - 0.15 L (x/L)^2 = z0 - 0.15 x^2 / L.
    """

    curvature: float = 0.15
    length_scale: float = 100.0
    z0: float = 0.0

    def z(self, x: float) -> float:
        return self.z0 - self.curvature * x * x / self.length_scale

    def dz(self, x: float) -> float:
        return -2.0 * self.curvature * x / self.length_scale

    def d2z(self, x: float) -> float:
        return -2.0 * self.curvature / self.length_scale


@dataclass(frozen=True)
class QuasiSinusoid:
    """Ascending 'quasi' sinusoid (Figs. 5, 9): a sine riding on a mean slope.

    z*(x) = z0 - tan(mean_slope) x - amplitude sin(2 pi x / (period u0)).
    The period is given in time at the nominal speed u0 (paper: about 100 s at
    2 m/s, 210 s at 1 m/s, 70 s at 3 m/s).  The paper prints no amplitude;
    the default 10 m with a 0.1 rad mean slope gives a steepest slope of about
    0.4 rad, close to the 0.5 rad of the line scenarios.
    """

    period: float = 100.0
    u0: float = 2.0
    amplitude: float = 10.0
    mean_slope: float = 0.1
    z0: float = 0.0

    @property
    def wavenumber(self) -> float:
        """Spatial angular frequency 2 pi / (period u0) (rad/m)."""
        return 2.0 * math.pi / (self.period * self.u0)

    def z(self, x: float) -> float:
        return self.z0 - math.tan(self.mean_slope) * x - self.amplitude * math.sin(self.wavenumber * x)

    def dz(self, x: float) -> float:
        k = self.wavenumber
        return -math.tan(self.mean_slope) - self.amplitude * k * math.cos(k * x)

    def d2z(self, x: float) -> float:
        k = self.wavenumber
        return self.amplitude * k * k * math.sin(k * x)


def make_profile(kind: str, **params):
    """Build a profile by kind name from flat keyword parameters.

    Unknown keywords are ignored so that one flat FMU parameter set can carry
    the parameters of every kind; a wrong kind raises ``ValueError``.
    """
    if kind == "line":
        return InclinedLine(slope=params.get("slope", 0.5), z0=params.get("z0", 0.0))
    if kind == "parabola":
        return Parabola(
            curvature=params.get("curvature", 0.15),
            length_scale=params.get("length_scale", 100.0),
            z0=params.get("z0", 0.0),
        )
    if kind == "sinusoid":
        return QuasiSinusoid(
            period=params.get("period", 100.0),
            u0=params.get("u0", 2.0),
            amplitude=params.get("amplitude", 10.0),
            mean_slope=params.get("mean_slope", 0.1),
            z0=params.get("z0", 0.0),
        )
    raise ValueError(f"seabed kind {kind!r} is not one of {', '.join(PROFILE_KINDS)}")
