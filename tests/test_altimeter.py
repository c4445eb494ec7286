"""Altimeter (Section 3.1): closest point, signed altitude, theta* and f = -d theta*/dt."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from auv_cosim.altimeter import altimeter_reading, closest_point
from auv_cosim.seabed import InclinedLine, Parabola, QuasiSinusoid, RandomRoughFloor, SplineFloor

_rng = np.random.default_rng(11)
_KNOTS = np.arange(-400.0, 401.0, 8.0)
_DEPTHS = 15.0 * np.sin(_KNOTS / 30.0) + _rng.normal(0.0, 1.0, _KNOTS.size) - 0.1 * _KNOTS

PROFILES = {
    "parabola": Parabola(),
    "tight_parabola": Parabola(curvature=0.5, length_scale=1.0, z0=2.0),
    "sinusoid": QuasiSinusoid(),
    "random": RandomRoughFloor(rms=3.0, wavelength=20.0, seed=5, mean_slope=0.1),
    "csv": SplineFloor(x=tuple(_KNOTS), z_points=tuple(_DEPTHS)),
}


def floor_depth(name, x):
    """z*(x) on an array, written independently of auv_cosim.seabed."""
    if name == "parabola":
        return -0.15 * x**2 / 100.0
    if name == "tight_parabola":
        return 2.0 - 0.5 * x**2
    if name == "sinusoid":
        return -math.tan(0.1) * x - 10.0 * np.sin(2 * np.pi * x / 200.0)
    if name == "random":
        p = PROFILES["random"]
        return -math.tan(0.1) * x + sum(a * np.sin(k * x + phi) for a, k, phi in p.terms)
    spline = CubicSpline(_KNOTS, _DEPTHS, bc_type="natural")
    inside = np.clip(x, _KNOTS[0], _KNOTS[-1])
    return spline(inside) + spline(inside, 1) * (x - inside)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(PROFILES)), x_c=st.floats(-300.0, 300.0), height=st.floats(-60.0, 60.0),
       warm=st.one_of(st.none(), st.floats(-30.0, 30.0)))
def test_altitude_is_never_longer_than_the_distance_to_any_floor_point(name, x_c, height, warm):
    profile = PROFILES[name]
    z_c = profile.z(x_c) - height
    s0 = None if warm is None else x_c + warm
    reading = altimeter_reading(profile, x_c, z_c, 1.0, 0.0, s0)
    # Every floor point within the vertical distance |height| of x_c, densely, plus random ones.
    reach = abs(height) + 1e-6
    xs = np.concatenate([np.linspace(x_c - reach, x_c + reach, 40001),
                         np.random.default_rng(0).uniform(x_c - 3 * reach - 10, x_c + 3 * reach + 10, 2000)])
    distances = np.hypot(xs - x_c, floor_depth(name, xs) - z_c)
    assert abs(reading.altitude) <= distances.min() + 1e-9
    # The reading is a point of the floor, on the side the sign says.
    assert abs(reading.altitude) == pytest.approx(
        math.hypot(reading.closest_x - x_c, profile.z(reading.closest_x) - z_c), abs=1e-12)
    if abs(height) > 1e-6:
        assert math.copysign(1.0, reading.altitude) == math.copysign(1.0, height)


@pytest.mark.parametrize("slope", [0.5, -0.3, 0.0])
def test_line_closed_form(slope):
    line = InclinedLine(slope=slope, z0=3.0)
    x_c, z_c = 12.0, line.z(12.0) - 10.0
    # foot of the perpendicular: P0 + ((P - P0) . d) d along d = (cos a, -sin a)
    d = np.array([math.cos(slope), -math.sin(slope)])
    p0, p = np.array([0.0, 3.0]), np.array([x_c, z_c])
    foot = p0 + ((p - p0) @ d) * d
    reading = altimeter_reading(line, x_c, z_c, 2.0, -0.5)
    assert reading.closest_x == pytest.approx(foot[0], abs=1e-12)
    assert reading.altitude == pytest.approx(10.0 * math.cos(slope), rel=1e-13)
    assert reading.theta_star == pytest.approx(slope, abs=1e-15)
    assert reading.f == 0.0 and reading.floor_z == pytest.approx(line.z(12.0))
    below = altimeter_reading(line, x_c, line.z(12.0) + 4.0, 0.0, 0.0)
    assert below.altitude == pytest.approx(-4.0 * math.cos(slope), rel=1e-13)


def parabola_feet(p: Parabola, x_c, z_c):
    """Stationary points of the distance to z = z0 - a s^2: 2 a^2 s^3 + (1 - 2 a (z0 - z_c)) s - x_c = 0."""
    a = p.curvature / p.length_scale
    roots = np.roots([2 * a * a, 0.0, 1.0 - 2 * a * (p.z0 - z_c), -x_c])
    return roots[abs(roots.imag) < 1e-9].real


@pytest.mark.parametrize("x_c,height", [(0.0, 10.0), (150.0, 10.0), (-80.0, 25.0), (40.0, -8.0)])
def test_parabola_closed_form(x_c, height):
    p = Parabola()
    z_c = p.z(x_c) - height
    feet = parabola_feet(p, x_c, z_c)
    best = min(feet, key=lambda s: math.hypot(s - x_c, p.z(s) - z_c))
    reading = altimeter_reading(p, x_c, z_c, 0.0, 0.0)
    assert reading.closest_x == pytest.approx(best, abs=1e-9)
    assert reading.theta_star == pytest.approx(math.atan(2 * 0.15 / 100 * best), abs=1e-12)


def test_closer_branch_wins_over_the_warm_start():
    """Inside a tight bowl beyond its centre of curvature the distance has two minima; the
    warm start on the far wall must not keep the reading there."""
    p = PROFILES["tight_parabola"]
    x_c, z_c = 0.3, -5.0
    feet = [s for s in parabola_feet(p, x_c, z_c)]
    best = min(feet, key=lambda s: math.hypot(s - x_c, p.z(s) - z_c))
    assert best > 0.0 and any(s < -1.0 for s in feet)
    s = closest_point(p, x_c, z_c, s0=-2.3)
    assert s == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize("name", ["parabola", "sinusoid", "random", "csv"])
def test_f_is_minus_the_time_derivative_of_theta_star(name):
    profile = PROFILES[name]

    def position(t):
        x = 20.0 + 2.0 * t
        return x, profile.z(x) - 8.0 + 1.5 * math.sin(0.7 * t)

    def velocity(t, h=1e-5):
        (xa, za), (xb, zb) = position(t - h), position(t + h)
        return (xb - xa) / (2 * h), (zb - za) / (2 * h)

    s = None
    for t in np.linspace(0.0, 30.0, 7):
        x, z = position(t)
        now = altimeter_reading(profile, x, z, *velocity(t), s)
        s = now.closest_x
        readings = [altimeter_reading(profile, *position(tt), 0.0, 0.0, s) for tt in (t - 1e-4, t + 1e-4)]
        numerical = -(readings[1].theta_star - readings[0].theta_star) / 2e-4
        assert now.f == pytest.approx(numerical, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("profile", [QuasiSinusoid(), RandomRoughFloor()])
def test_closest_point_moves_continuously_along_a_floor_flatter_than_the_altitude(profile):
    """Smallest radius of curvature above the altitude (101 m, 21 m against 10 m): no jumps."""
    assert 1.0 / profile.curvature_bound > 20.0
    s, last = None, None
    for x_c in np.arange(0.0, 400.0, 0.1):
        s = closest_point(profile, x_c, profile.z(x_c) - 10.0, s)
        if last is not None:
            assert 0.0 < s - last < 0.2
        last = s


def test_closest_point_jumps_only_where_two_branches_are_equally_close():
    """Over a floor rougher than the altitude the closest point can jump (its definition, not
    the search): then the branch it leaves is, within one 0.1 m move, as close as the new one."""
    profile = PROFILES["random"]
    s, last, jumps = None, None, 0
    for x_c in np.arange(0.0, 120.0, 0.1):
        z_c = profile.z(x_c) - 5.0
        s = closest_point(profile, x_c, z_c, s)
        if last is not None and abs(s - last) > 1.0:
            jumps += 1
            old_branch = closest_point(profile, x_c - 0.1, profile.z(x_c - 0.1) - 5.0, last)
            before = math.hypot(old_branch - (x_c - 0.1), profile.z(old_branch) - (profile.z(x_c - 0.1) - 5.0))
            new_then = closest_point(profile, x_c - 0.1, profile.z(x_c - 0.1) - 5.0, s)
            after = math.hypot(new_then - (x_c - 0.1), profile.z(new_then) - (profile.z(x_c - 0.1) - 5.0))
            assert abs(before - after) < 0.1
        last = s
    assert jumps >= 1
