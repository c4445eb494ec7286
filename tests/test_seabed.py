"""Seabed profiles: derivatives, the CSV spline against scipy, file errors, the random floor."""

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from auv_cosim.seabed import PROFILE_KINDS, RandomRoughFloor, SplineFloor, make_profile

XS = np.linspace(-150.0, 350.0, 37)


@pytest.fixture
def floor_csv(tmp_path):
    """A 30-point floor file with a header: z = 20 sin(x / 40) - 0.2 x + noise, x from 0 to 290 m."""
    rng = np.random.default_rng(3)
    x = np.arange(30) * 10.0
    z = 20.0 * np.sin(x / 40.0) - 0.2 * x + rng.normal(0.0, 0.5, x.size)
    path = tmp_path / "floor.csv"
    path.write_text("x,z\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x, z)))
    return path, x, z


def all_profiles(csv_path):
    return [make_profile(kind, csv_path=str(csv_path), seed=4) for kind in PROFILE_KINDS]


def test_derivatives_are_those_of_z(floor_csv):
    path, _, _ = floor_csv
    h = 1e-4
    for profile in all_profiles(path):
        for x in XS:
            z, dz, d2z = profile.z_dz_d2z(x)
            assert (z, dz, d2z) == (profile.z(x), profile.dz(x), profile.d2z(x))
            assert dz == pytest.approx((profile.z(x + h) - profile.z(x - h)) / (2 * h), rel=1e-6, abs=1e-8)
            assert d2z == pytest.approx((profile.dz(x + h) - profile.dz(x - h)) / (2 * h), rel=1e-5, abs=1e-6)  # spline knots: z''' jumps
            assert abs(d2z) <= profile.curvature_bound * (1 + 1e-12)


def test_spline_hot_path_equals_scipy_cubic_spline(floor_csv):
    path, x, z = floor_csv
    floor = make_profile("csv", csv_path=str(path))
    reference = CubicSpline(x, z, bc_type="natural")
    rng = np.random.default_rng(0)
    for xq in np.concatenate([rng.uniform(x[0], x[-1], 500), x]):
        got = floor.z_dz_d2z(float(xq))
        want = (reference(xq), reference(xq, 1), reference(xq, 2))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * (1 + abs(want[0])))


def test_spline_continues_straight_and_twice_differentiable_beyond_the_points(floor_csv):
    path, x, z = floor_csv
    floor = make_profile("csv", csv_path=str(path))
    reference = CubicSpline(x, z, bc_type="natural")
    for end, outward in ((x[0], -1.0), (x[-1], 1.0)):
        slope = float(reference(end, 1))
        for d in (1e-9, 5.0, 100.0):
            xq = end + outward * d
            zq, dzq, d2zq = floor.z_dz_d2z(xq)
            assert zq == pytest.approx(float(reference(end)) + slope * outward * d, abs=1e-9)
            assert dzq == pytest.approx(slope, abs=1e-9) and d2zq == 0.0
        # natural end condition: z'' -> 0 from the inside as well
        assert abs(floor.d2z(end - outward * 1e-9)) < 1e-9
    # the file is read once: the profile holds floats, not the file
    path.unlink()
    assert floor.z(100.0) == pytest.approx(float(reference(100.0)), abs=1e-12)


def test_header_is_optional_and_blank_and_comment_rows_are_skipped(tmp_path, floor_csv):
    path, x, z = floor_csv
    bare = tmp_path / "bare.csv"
    bare.write_text("# survey 12\n\n" + "".join(f" {float(a)!r} , {float(b)!r}\n" for a, b in zip(x, z)))
    a, b = make_profile("csv", csv_path=str(path)), make_profile("csv", csv_path=str(bare))
    assert a.pieces == b.pieces


@pytest.mark.parametrize("content,message", [
    (None, "does not exist"),
    ("", "contains no points"),
    ("x,z\n", "contains no points"),
    ("0,0\n1,1\n2,0\n", "has 3 points; a cubic spline needs at least 4"),
    ("x,z\n0,0\n1,1\n2,deep\n3,0\n", "line 4: '2,deep' is not two numbers"),
    ("0,0\n1,1\n1,0\n3,0\n", "line 3: x=1.0 is not greater than the previous x=1.0"),
    ("0,0\n2,1\n1,0\n3,0\n", "line 3: x=1.0 is not greater than the previous x=2.0"),
    ("0,0,0\n1,1,1\n2,0,0\n3,0,0\n", "line 1: expected 2 columns x,z, got 3"),
    ("0,0\n1,nan\n2,0\n3,0\n", "line 2: x=1.0, z=nan must be finite"),
])
def test_bad_floor_files_give_one_clear_error_naming_the_file(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ValueError) as err:
        make_profile("csv", csv_path=str(path))
    assert str(path) in str(err.value) and message in str(err.value)
    assert "\n" not in str(err.value)


def test_csv_kind_without_a_path_is_refused():
    with pytest.raises(ValueError, match="csv_path"):
        make_profile("csv", csv_path="")


def test_random_floor_is_seeded_band_limited_and_has_the_rms_height():
    floor = RandomRoughFloor(rms=1.5, wavelength=40.0, seed=7)
    again = RandomRoughFloor(rms=1.5, wavelength=40.0, seed=7)
    other = RandomRoughFloor(rms=1.5, wavelength=40.0, seed=8)
    assert floor.z(123.4) == again.z(123.4) and floor.z(123.4) != other.z(123.4)
    # Independent of the sum: sample it and look at it with an FFT.
    dx, n = 1.0, 2**15
    x = np.arange(n) * dx
    z = np.array([floor.z(v) for v in x])
    np.testing.assert_allclose(z[::97], sum(a * np.sin(k * x[::97] + phi) for a, k, phi in floor.terms), atol=1e-9)
    assert np.sqrt(np.mean(z**2)) == pytest.approx(1.5, rel=0.05)
    spectrum = np.abs(np.fft.rfft(z * np.hanning(n))) ** 2
    k = 2 * np.pi * np.fft.rfftfreq(n, dx)
    k_max = 2 * np.pi / 40.0
    assert spectrum[k > 1.1 * k_max].sum() < 1e-6 * spectrum.sum()
    assert spectrum[k < 0.9 * k_max / 8].sum() < 1e-3 * spectrum.sum()
    # the analytic slope integrates back to z
    assert floor.z(60.0) - floor.z(10.0) == pytest.approx(
        np.trapezoid([floor.dz(v) for v in np.linspace(10, 60, 20001)], dx=50 / 20000), abs=1e-6)


def test_random_floor_rides_on_a_mean_slope():
    flat = make_profile("random", rms=1.0, wavelength=50.0, seed=2, mean_slope=0.0)
    sloped = make_profile("random", rms=1.0, wavelength=50.0, seed=2, mean_slope=0.2, z0=3.0)
    for x in (-40.0, 0.0, 77.0):
        assert sloped.z(x) == pytest.approx(flat.z(x) + 3.0 - math.tan(0.2) * x, abs=1e-12)
        assert sloped.dz(x) == pytest.approx(flat.dz(x) - math.tan(0.2), abs=1e-12)


def test_documented_readings_of_the_paper_profiles():
    parabola = make_profile("parabola")
    # z* = -0.15 x*^2 with x* = x / 100 m, z* in the same unit: 0.54 rad slope at 200 m.
    assert parabola.z(200.0) == pytest.approx(-0.15 * 100.0 * 2.0**2)
    assert -math.atan(parabola.dz(200.0)) == pytest.approx(0.540, abs=1e-3)
    sinusoid = make_profile("sinusoid", u0=2.0, period=100.0)
    # wavelength = period * u0 = 200 m on a 0.1 rad mean slope, 10 m amplitude
    assert sinusoid.z(237.0) - sinusoid.z(37.0) == pytest.approx(-200.0 * math.tan(0.1), abs=1e-9)
    steepest = max(-math.atan(sinusoid.dz(x)) for x in np.linspace(0, 200, 2001))
    assert steepest == pytest.approx(math.atan(math.tan(0.1) + 10.0 * 2 * math.pi / 200.0), abs=1e-6)
    assert steepest == pytest.approx(0.393, abs=1e-3)
    line = make_profile("line", slope=0.5, z0=4.0)
    assert line.z(10.0) == pytest.approx(4.0 - 10.0 * math.tan(0.5))


def test_make_profile_ignores_keys_of_other_kinds_and_refuses_bad_values():
    flat = dict(slope=0.3, curvature=0.1, length_scale=50.0, period=80.0, u0=2.5, amplitude=5.0, mean_slope=0.05,
                z0=1.0, csv_path="", rms=0.5, wavelength=30.0, seed=1)
    for kind in ("line", "parabola", "sinusoid", "random"):
        make_profile(kind, **flat)
    assert make_profile("line", **flat).slope == 0.3
    with pytest.raises(ValueError, match="seabed kind 'plane'"):
        make_profile("plane")
    for kind, bad in (("line", {"slope": math.pi / 2}), ("parabola", {"length_scale": 0.0}),
                      ("sinusoid", {"period": -1.0}), ("random", {"wavelength": 0.0}), ("random", {"rms": -1.0})):
        with pytest.raises(ValueError, match=next(iter(bad))):
            make_profile(kind, **bad)


def test_spline_floor_can_be_built_from_points():
    floor = SplineFloor(x=(0.0, 1.0, 2.0, 3.0), z_points=(0.0, 1.0, 0.0, 1.0))
    assert floor.z(2.0) == pytest.approx(0.0, abs=1e-15)
