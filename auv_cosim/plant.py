"""The plant: nonlinear vehicle over a seabed with an altimeter, stepped at a communication step.

:class:`Plant` is what ``plant.fmu`` and the in-process reference run both
step: it holds the vehicle state, the last closest floor point (the warm start
of the altimeter search), the noise generator and the altimeter fault state
(:mod:`auv_cosim.faults`), and integrates Eqs. (1)-(2) with RK4 on a fixed
internal step independent of the communication step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .altimeter import altimeter_reading
from .faults import AltimeterFaultConfig, AltimeterFaults
from .seabed import make_profile
from .vehicle import VehicleDynamics, VehicleParams, saturate


def _c(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class _PlantCoreConfig:
    """Initial condition, floor, altimeter noise and integration settings."""

    u0: float = _c(2.0, "m/s", "initial surge speed u(0)")
    theta_c0: float = _c(0.0, "rad", "initial pitch angle theta_c(0)")
    y_d: float = _c(10.0, "m", "desired altitude y_d above the floor")
    altitude_offset: float = _c(0.0, "m", "initial altitude deviation y(0) - y_d")
    noise_std: float = _c(0.0, "m", "altimeter noise standard deviation")
    seed: int = _c(0, "1", "seed of the altimeter noise generator")
    internal_step: float = _c(0.05, "s", "fixed RK4 step of the vehicle integration")  # docs/modelling.md
    seabed_kind: str = _c("line", "", "floor profile: line, parabola, sinusoid, csv, random")
    slope: float = _c(0.5, "rad", "line: slope angle (positive climbs)")
    curvature: float = _c(0.15, "1", "parabola: coefficient of z = z0 - c x^2 / L")
    length_scale: float = _c(100.0, "m", "parabola: length unit L of the printed x*")
    period: float = _c(100.0, "s", "sinusoid: period in time at speed u0")
    amplitude: float = _c(10.0, "m", "sinusoid: amplitude")
    mean_slope: float = _c(0.1, "rad", "sinusoid: mean slope angle (positive climbs)")
    z0: float = _c(0.0, "m", "floor depth offset at x = 0")
    csv_path: str = _c("", "", "csv: path of a file of (x, z) floor points")
    rough_rms: float = _c(1.0, "m", "random: RMS height of the rough floor")
    rough_wavelength: float = _c(50.0, "m", "random: shortest wavelength of the rough floor")
    rough_seed: int = _c(0, "1", "random: seed of the rough floor")


@dataclass(frozen=True)
class PlantConfig(AltimeterFaultConfig, _PlantCoreConfig):
    """Initial condition, floor, altimeter and integration settings of the plant.

    The fields of :class:`_PlantCoreConfig` come first, then the altimeter
    fault fields of :class:`~auv_cosim.faults.AltimeterFaultConfig`
    (dataclass fields follow the reversed MRO), so the flat plant schema keeps
    its order and gains the fault parameters at its end.
    """

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid plant parameter."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"plant parameter {f.name}={value!r} must be finite")
        for name in ("u0", "y_d", "internal_step"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"plant parameter {name}={getattr(self, name)!r} must be > 0")
        if self.noise_std < 0.0:
            raise ValueError(f"plant parameter noise_std={self.noise_std!r} must be >= 0")
        for name in ("seed", "rough_seed"):
            if getattr(self, name) < 0:
                raise ValueError(f"plant parameter {name}={getattr(self, name)!r} must be >= 0")
        self.validate_faults()

    def profile(self):
        """The seabed profile this configuration describes."""
        return make_profile(
            self.seabed_kind,
            slope=self.slope,
            curvature=self.curvature,
            length_scale=self.length_scale,
            period=self.period,
            u0=self.u0,
            amplitude=self.amplitude,
            mean_slope=self.mean_slope,
            z0=self.z0,
            csv_path=self.csv_path,
            rms=self.rough_rms,
            wavelength=self.rough_wavelength,
            seed=self.rough_seed,
        )


class Plant:
    """Vehicle + floor + altimeter, advanced by :meth:`step`.

    Output attributes after construction and after each step: ``u, w, q,
    x_c, z_c, theta_c`` (true state), ``altitude`` (true y, m),
    ``altitude_deviation`` (measured y - y_d, what the controller sees; held
    from the last valid return when there is no new one, 0 before the first
    valid return), ``altitude_valid``
    (1.0: a new valid return at this point, 0.0: none), ``theta``
    (= theta_c - theta*), ``theta_star``, ``f``, ``floor_z``.
    """

    def __init__(self, vehicle: VehicleParams, config: PlantConfig):
        config.validate()
        self.vehicle = vehicle
        self.config = config
        self.dynamics = VehicleDynamics(vehicle)
        self.profile = config.profile()
        self.rng = np.random.default_rng(int(config.seed))
        self.faults = AltimeterFaults(config)
        self.time = 0.0
        self.closest_x: float | None = None
        self.state = self._initial_state()
        self.altitude_deviation = 0.0
        self.altitude_valid = 0.0
        self._observe()
        self._measure()

    def _initial_state(self) -> tuple:
        """Vehicle at x = 0, placed at altitude y_d + altitude_offset above the floor."""
        from .roots import brentq  # scipy's brentq, iterate for iterate, without importing scipy.optimize

        cfg = self.config
        target = cfg.y_d + cfg.altitude_offset
        z_floor = self.profile.z(0.0)

        def altitude_error(z_c):
            return altimeter_reading(self.profile, 0.0, z_c, 0.0, 0.0).altitude - target

        span = abs(target) + 1.0
        while altitude_error(z_floor - span) * altitude_error(z_floor + span) > 0.0:
            span *= 2.0
            if span > 1e6:
                raise ValueError(f"cannot place the vehicle at altitude {target} m above the floor")
        z_c = brentq(altitude_error, z_floor - span, z_floor + span, xtol=1e-12)
        return (cfg.u0, 0.0, 0.0, 0.0, float(z_c), cfg.theta_c0)

    def _observe(self) -> None:
        """Exact geometry outputs of the current state (no noise, no faults)."""
        u, w, q, x_c, z_c, th = self.state
        st, ct = math.sin(th), math.cos(th)
        reading = altimeter_reading(self.profile, x_c, z_c, u * ct + w * st, -u * st + w * ct, self.closest_x)
        self.closest_x = reading.closest_x
        self.altitude = reading.altitude
        self.theta_star = reading.theta_star
        self.f = reading.f
        self.floor_z = reading.floor_z
        self.theta = th - reading.theta_star
        self.u, self.w, self.q, self.x_c, self.z_c, self.theta_c = self.state

    def _measure(self) -> None:
        """The altimeter return at this communication point: noise, then faults (docs/faults.md)."""
        faults = self.faults
        if not faults.is_sample_instant(self.time):
            self.altitude_valid = 0.0  # sample and hold: no new return between sample instants
            return
        cfg = self.config
        noise = cfg.noise_std * self.rng.standard_normal() if cfg.noise_std > 0.0 else 0.0
        valid, measured = faults.corrupt(self.time, self.altitude, self.altitude + noise)
        if valid:
            self.altitude_deviation = measured - cfg.y_d
            self.altitude_valid = 1.0
        else:
            self.altitude_valid = 0.0

    def step(self, h: float, beta: float, nu: float) -> None:
        """Integrate over one communication step ``h`` (s) with beta (rad) and nu (rev/s) held."""
        if not (math.isfinite(beta) and math.isfinite(nu)):
            raise ValueError(f"plant input not finite: beta={beta!r}, nu={nu!r}")
        beta = saturate(beta, self.vehicle.beta_max)
        self.state = self.dynamics.integrate(self.state, beta, nu, h, self.config.internal_step)
        self.time += h
        self.faults.advance(self.time, h)
        self._observe()
        self._measure()

    def get_state(self) -> tuple:
        """Copy of the whole hidden state (vehicle state, warm start, RNGs, fault state, measurement)."""
        return (self.state, self.closest_x, self.time, self.rng.bit_generator.state, self.altitude_deviation,
                self.altitude_valid, self.faults.get_state())

    def set_state(self, saved: tuple) -> None:
        (self.state, self.closest_x, self.time, rng_state, self.altitude_deviation, self.altitude_valid,
         fault_state) = saved
        self.rng.bit_generator.state = rng_state
        self.faults.set_state(fault_state)
        # The geometry is a function of the state; the measurement is restored as saved.
        self._observe()
