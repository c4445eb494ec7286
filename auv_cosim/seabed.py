"""Seabed profiles z*(x) (m, positive down) with their first two derivatives.

Every profile offers, on floats,

* ``z(x)``, ``dz(x)`` (dz*/dx), ``d2z(x)`` (d^2 z*/dx^2),
* ``z_dz_d2z(x)``: the three at once (what the altimeter's hot path calls, so
  that the trigonometry or the spline interval search is done once),
* ``curvature_bound``: an upper bound of |z*''| over the whole line (1/m);
  the altimeter uses 1 / curvature_bound as the scale below which the
  closest floor point is unique,

and the inclined line also ``closest(x_c, z_c)``, its closed-form closest
point.  ``make_profile(kind, **params)`` builds one from the flat parameters
an FMU or an SSV file carries.  Hot-path methods are scalar ``math``: no
numpy or scipy call per evaluation.
"""

from __future__ import annotations

import csv
import math
import os
from bisect import bisect_right
from dataclasses import dataclass, field

PROFILE_KINDS = ("line", "parabola", "sinusoid", "csv", "random")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _check_slope(name: str, value: float) -> None:
    _require(math.isfinite(value) and abs(value) < 0.5 * math.pi,
             f"seabed parameter {name}={value!r} must be a slope angle in (-pi/2, pi/2) rad")


class _FromValueAndDerivatives:
    """z, dz and d2z of a profile whose ``z_dz_d2z`` computes the three together (one evaluation)."""

    def z(self, x: float) -> float:
        return self.z_dz_d2z(x)[0]

    def dz(self, x: float) -> float:
        return self.z_dz_d2z(x)[1]

    def d2z(self, x: float) -> float:
        return self.z_dz_d2z(x)[2]


@dataclass(frozen=True)
class InclinedLine:
    """Inclined line z*(x) = z0 - tan(slope) x; a positive slope (rad) climbs (Figs. 3, 7)."""

    slope: float = 0.5
    z0: float = 0.0

    def __post_init__(self):
        _check_slope("slope", self.slope)

    curvature_bound = 0.0

    def z(self, x: float) -> float:
        return self.z0 - math.tan(self.slope) * x

    def dz(self, x: float) -> float:
        return -math.tan(self.slope)

    def d2z(self, x: float) -> float:
        return 0.0

    def z_dz_d2z(self, x: float) -> tuple[float, float, float]:
        t = math.tan(self.slope)
        return self.z0 - t * x, -t, 0.0

    def closest(self, x_c: float, z_c: float) -> float:
        """Abscissa of the floor point closest to (x_c, z_c): (x_c + t (z0 - z_c)) / (1 + t^2), t = tan(slope)."""
        t = math.tan(self.slope)
        return (x_c + t * (self.z0 - z_c)) / (1.0 + t * t)


@dataclass(frozen=True)
class Parabola:
    """Parabola z*(x) = z0 - curvature * x^2 / length_scale (Figs. 4, 8).

    The paper prints z* = -0.15 x*^2 + z0 with x* in an unstated length unit;
    x* = x / length_scale with length_scale = 100 m gives a floor that climbs
    to a 0.54 rad slope 200 m (100 s at 2 m/s) from its vertex at x = 0.
    Here written per metre: z = z0 - 0.15 L (x/L)^2 = z0 - 0.15 x^2 / L.
    """

    curvature: float = 0.15
    length_scale: float = 100.0
    z0: float = 0.0

    def __post_init__(self):
        _require(math.isfinite(self.curvature), f"seabed parameter curvature={self.curvature!r} must be finite")
        _require(math.isfinite(self.length_scale) and self.length_scale > 0.0,
                 f"seabed parameter length_scale={self.length_scale!r} must be > 0 m")

    @property
    def curvature_bound(self) -> float:
        return abs(2.0 * self.curvature / self.length_scale)

    def z(self, x: float) -> float:
        return self.z0 - self.curvature * x * x / self.length_scale

    def dz(self, x: float) -> float:
        return -2.0 * self.curvature * x / self.length_scale

    def d2z(self, x: float) -> float:
        return -2.0 * self.curvature / self.length_scale

    def z_dz_d2z(self, x: float) -> tuple[float, float, float]:
        c, length = self.curvature, self.length_scale
        return self.z0 - c * x * x / length, -2.0 * c * x / length, -2.0 * c / length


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

    def __post_init__(self):
        for name in ("period", "u0"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0.0, f"seabed parameter {name}={value!r} must be > 0")
        _require(math.isfinite(self.amplitude), f"seabed parameter amplitude={self.amplitude!r} must be finite")
        _check_slope("mean_slope", self.mean_slope)

    @property
    def wavenumber(self) -> float:
        """Spatial angular frequency 2 pi / (period u0) (rad/m)."""
        return 2.0 * math.pi / (self.period * self.u0)

    @property
    def curvature_bound(self) -> float:
        return abs(self.amplitude) * self.wavenumber**2

    def z(self, x: float) -> float:
        return self.z0 - math.tan(self.mean_slope) * x - self.amplitude * math.sin(self.wavenumber * x)

    def dz(self, x: float) -> float:
        k = self.wavenumber
        return -math.tan(self.mean_slope) - self.amplitude * k * math.cos(k * x)

    def d2z(self, x: float) -> float:
        k = self.wavenumber
        return k * k * (self.amplitude * math.sin(k * x))

    def z_dz_d2z(self, x: float) -> tuple[float, float, float]:
        k = 2.0 * math.pi / (self.period * self.u0)
        t = math.tan(self.mean_slope)
        a_sin = self.amplitude * math.sin(k * x)
        return self.z0 - t * x - a_sin, -t - self.amplitude * k * math.cos(k * x), k * k * a_sin


@dataclass(frozen=True)
class RandomRoughFloor(_FromValueAndDerivatives):
    """Seeded band-limited random floor for Monte Carlo runs, optionally on a mean slope.

    z*(x) = z0 - tan(mean_slope) x + sum_i a_i sin(k_i x + phi_i), i = 1..components,

    with equal amplitudes a_i = rms sqrt(2 / components) (so the RMS height
    over x is ``rms``), phases phi_i uniform in [0, 2 pi) and wavenumbers k_i
    drawn uniformly in each of ``components`` equal sub-bands of
    [k_max / band, k_max], k_max = 2 pi / wavelength: ``wavelength`` (m) is the
    shortest wavelength, ``band * wavelength`` the longest.  All random draws
    come from ``numpy.random.default_rng(seed)`` at construction, so a seed
    names one floor.  z, dz, d2z are the analytic sums.
    """

    rms: float = 1.0
    wavelength: float = 50.0
    seed: int = 0
    mean_slope: float = 0.0
    z0: float = 0.0
    components: int = 32
    band: float = 8.0
    #: ((a_i, k_i, phi_i), ...), drawn in __post_init__.
    terms: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        import numpy as np

        _require(math.isfinite(self.rms) and self.rms >= 0.0, f"seabed parameter rms={self.rms!r} must be >= 0 m")
        _require(math.isfinite(self.wavelength) and self.wavelength > 0.0,
                 f"seabed parameter wavelength={self.wavelength!r} must be > 0 m")
        _require(isinstance(self.components, int) and self.components >= 1,
                 f"seabed parameter components={self.components!r} must be an integer >= 1")
        _require(math.isfinite(self.band) and self.band > 1.0, f"seabed parameter band={self.band!r} must be > 1")
        _check_slope("mean_slope", self.mean_slope)
        rng = np.random.default_rng(int(self.seed))
        n = self.components
        k_max = 2.0 * math.pi / self.wavelength
        k_min = k_max / self.band
        edges = np.linspace(k_min, k_max, n + 1)
        k = edges[:-1] + (edges[1:] - edges[:-1]) * rng.random(n)
        phi = 2.0 * math.pi * rng.random(n)
        a = self.rms * math.sqrt(2.0 / n)
        object.__setattr__(self, "terms", tuple((a, float(ki), float(pi)) for ki, pi in zip(k, phi)))

    @property
    def curvature_bound(self) -> float:
        return sum(abs(a) * k * k for a, k, _ in self.terms)

    def z_dz_d2z(self, x: float) -> tuple[float, float, float]:
        t = math.tan(self.mean_slope)
        z, dz, d2z = self.z0 - t * x, -t, 0.0
        sin, cos = math.sin, math.cos
        for a, k, phi in self.terms:
            arg = k * x + phi
            s, c = a * sin(arg), a * cos(arg)
            z += s
            dz += k * c
            d2z -= k * k * s
        return z, dz, d2z


def read_floor_csv(path: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Points (x, z) of a floor file: two comma-separated columns x (m), z (m, positive down).

    An optional first row of column names is skipped; blank rows and rows
    starting with ``#`` are ignored.  Raises ``ValueError`` naming the file
    (and the line) for a missing or empty file, a row that is not two
    numbers, fewer than 4 points or an x that does not strictly increase.
    """
    if not path:
        raise ValueError("seabed kind 'csv' needs csv_path, a file of x,z floor points")
    if not os.path.isfile(path):  # nor a FIFO or a device, which would block the reader or never end
        raise ValueError(f"seabed csv file {path!r} does not exist")
    xs: list[float] = []
    zs: list[float] = []
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"seabed csv file {path!r} cannot be read: {exc}") from None
    seen_row = False
    for line_no, row in enumerate(rows, start=1):
        cells = [cell.strip() for cell in row]
        if not any(cells) or cells[0].startswith("#"):
            continue
        first, seen_row = not seen_row, True
        if len(cells) != 2:
            raise ValueError(f"seabed csv file {path!r} line {line_no}: expected 2 columns x,z, got {len(cells)}")
        try:
            x, z = float(cells[0]), float(cells[1])
        except ValueError:
            if first:
                continue  # header row
            raise ValueError(f"seabed csv file {path!r} line {line_no}: {','.join(cells)!r} is not two numbers") from None
        if not (math.isfinite(x) and math.isfinite(z)):
            raise ValueError(f"seabed csv file {path!r} line {line_no}: x={x!r}, z={z!r} must be finite")
        if xs and x <= xs[-1]:
            raise ValueError(
                f"seabed csv file {path!r} line {line_no}: x={x!r} is not greater than the previous x={xs[-1]!r}"
                " (x must be strictly increasing)"
            )
        xs.append(x)
        zs.append(z)
    if not xs:
        raise ValueError(f"seabed csv file {path!r} contains no points")
    if len(xs) < 4:
        raise ValueError(f"seabed csv file {path!r} has {len(xs)} points; a cubic spline needs at least 4")
    return tuple(xs), tuple(zs)


@dataclass(frozen=True)
class SplineFloor(_FromValueAndDerivatives):
    """Floor through measured points: natural cubic spline, linear beyond the ends (C2 everywhere).

    The spline is ``scipy.interpolate.CubicSpline(x, z, bc_type="natural")``,
    built once; its piecewise-cubic coefficients are kept as plain floats and
    evaluated with ``bisect`` and Horner's rule.  The natural end condition
    (z'' = 0 at both ends) makes the straight continuation of the end slopes
    outside [x_0, x_n] twice continuously differentiable.
    """

    x: tuple
    z_points: tuple
    source: str = ""
    #: per interval (c3, c2, c1, c0): z = ((c3 t + c2) t + c1) t + c0, t = x - x_i.
    pieces: tuple = field(init=False, repr=False, compare=False)
    ends: tuple = field(init=False, repr=False, compare=False)
    #: max |z''| (1/m), computed once: the altimeter asks for it at every step, and a pass over the
    #: pieces made each step O(N) (a 1e5-point floor: 0.2 s a step)
    _curvature_bound: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        import numpy as np
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(np.asarray(self.x, float), np.asarray(self.z_points, float), bc_type="natural")
        c = spline.c
        object.__setattr__(self, "pieces", tuple(tuple(float(v) for v in c[:, i]) for i in range(c.shape[1])))
        x0, xn = float(self.x[0]), float(self.x[-1])
        object.__setattr__(
            self, "ends", (x0, float(self.z_points[0]), float(spline(x0, 1)), xn, float(self.z_points[-1]),
                           float(spline(xn, 1)))
        )
        # z'' is linear on each piece, so its extremes are at the knots.
        width = np.diff(np.asarray(self.x, float))
        bound = np.maximum(np.abs(2.0 * c[1]), np.abs(6.0 * c[0] * width + 2.0 * c[1]))
        object.__setattr__(self, "_curvature_bound", float(np.max(bound)))

    @classmethod
    def from_csv(cls, path: str) -> "SplineFloor":
        """The floor through the points of a file (see :func:`read_floor_csv`)."""
        xs, zs = read_floor_csv(path)
        return cls(x=xs, z_points=zs, source=path)

    @property
    def curvature_bound(self) -> float:
        return self._curvature_bound

    def z_dz_d2z(self, x: float) -> tuple[float, float, float]:
        x0, z0, dz0, xn, zn, dzn = self.ends
        if x <= x0:
            return z0 + dz0 * (x - x0), dz0, 0.0
        if x >= xn:
            return zn + dzn * (x - xn), dzn, 0.0
        i = bisect_right(self.x, x) - 1
        c3, c2, c1, c0 = self.pieces[i]
        t = x - self.x[i]
        return ((c3 * t + c2) * t + c1) * t + c0, (3.0 * c3 * t + 2.0 * c2) * t + c1, 6.0 * c3 * t + 2.0 * c2


def make_profile(kind: str, **params):
    """Build a profile by kind name from flat keyword parameters.

    Keys: line (slope, z0), parabola (curvature, length_scale, z0), sinusoid
    (period, u0, amplitude, mean_slope, z0), csv (csv_path), random (rms,
    wavelength, seed, mean_slope, z0).  Keywords a kind does not use are
    ignored so that one flat FMU parameter set can carry the parameters of
    every kind; a wrong kind or value raises ``ValueError``.
    """
    get = params.get
    if kind == "line":
        return InclinedLine(slope=get("slope", 0.5), z0=get("z0", 0.0))
    if kind == "parabola":
        return Parabola(curvature=get("curvature", 0.15), length_scale=get("length_scale", 100.0), z0=get("z0", 0.0))
    if kind == "sinusoid":
        return QuasiSinusoid(
            period=get("period", 100.0),
            u0=get("u0", 2.0),
            amplitude=get("amplitude", 10.0),
            mean_slope=get("mean_slope", 0.1),
            z0=get("z0", 0.0),
        )
    if kind == "csv":
        return SplineFloor.from_csv(get("csv_path", ""))
    if kind == "random":
        return RandomRoughFloor(
            rms=get("rms", 1.0),
            wavelength=get("wavelength", 50.0),
            seed=int(get("seed", 0)),
            mean_slope=get("mean_slope", 0.0),
            z0=get("z0", 0.0),
        )
    raise ValueError(f"seabed kind {kind!r} is not one of {', '.join(PROFILE_KINDS)}")
