"""Altimeter faults and the run-stopping checks (collision, NaN/Inf).

The paper's altimeter returns the exact orthogonal distance y at every
instant (Section 3.1).  A real echo sounder does not: it samples at its own
rate, loses the bottom (dropouts, range limit) and now and then reports a
spurious echo (outliers, e.g. multipath).  :class:`AltimeterFaults` models
these on top of the exact geometry of :mod:`auv_cosim.altimeter`; the
:class:`~auv_cosim.plant.Plant` applies it at each communication point and
flags each point with ``altitude_valid`` (1.0: a new, valid return; 0.0:
none, the held measurement is repeated).

Every fault is off by default, and the fault generator is separate from the
noise generator, so a run without faults is bit-identical to one made before
faults existed.  See ``docs/faults.md``.

The checks :func:`check_collision`, :func:`check_model_domain` and
:func:`check_finite` are called once per communication step by the reference
loop and by the master; they raise a :class:`RunStopped` subclass that the
command line turns into exit code 3 (collision) or 4 (divergence, including
leaving the model's domain u > 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

#: Tolerance (s) on times accumulated from communication steps, so that a
#: window starting at 20 s starts at the point t = 19.999999999996 too.
TIME_TOLERANCE = 1e-9


def _f(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class AltimeterFaultConfig:
    """Altimeter fault settings; :class:`~auv_cosim.plant.PlantConfig` inherits these fields.

    A value of 0 switches the corresponding fault off.
    """

    altimeter_sample_period: float = _f(
        0.0, "s", "altimeter sample period (sample and hold); 0: a new sample at every communication point")
    max_range: float = _f(0.0, "m", "altimeter maximum range, returns beyond it are invalid; 0: unlimited")
    dropout_rate: float = _f(0.0, "1/s", "random dropouts: onset rate (Poisson); 0: none")
    dropout_mean_duration: float = _f(1.0, "s", "random dropouts: mean duration (exponential)")
    dropout_start: float = _f(0.0, "s", "scheduled dropout window: start time")
    dropout_duration: float = _f(0.0, "s", "scheduled dropout window: duration; 0: no window")
    outlier_probability: float = _f(0.0, "1", "probability that a valid sample is an outlier")
    outlier_magnitude: float = _f(5.0, "m", "outlier size: the return is off by +-this (random sign)")
    fault_seed: int = _f(1, "1", "seed of the altimeter fault generator (separate from the noise seed)")

    def validate_faults(self) -> None:
        """Raise ``ValueError`` naming the first invalid fault parameter."""
        for name in ("altimeter_sample_period", "max_range", "dropout_rate", "dropout_start",
                     "dropout_duration", "outlier_magnitude"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"plant parameter {name}={value!r} must be >= 0 (0: off)")
        if not (math.isfinite(self.dropout_mean_duration) and self.dropout_mean_duration > 0.0):
            raise ValueError(f"plant parameter dropout_mean_duration={self.dropout_mean_duration!r} must be > 0 s")
        if not (0.0 <= self.outlier_probability <= 1.0):
            raise ValueError(f"plant parameter outlier_probability={self.outlier_probability!r} must be in [0, 1]")
        if not isinstance(self.fault_seed, int) or self.fault_seed < 0:
            raise ValueError(f"plant parameter fault_seed={self.fault_seed!r} must be an integer >= 0")


class AltimeterFaults:
    """State of the altimeter fault processes: sample clock, dropouts, outliers.

    Call :meth:`advance` once per communication step (it runs the random
    dropout process), then :meth:`is_sample_instant` and, at a sample
    instant, :meth:`corrupt`.  The generator draws only for the faults that
    are switched on: switching a second fault on shifts the first one's draws
    (one shared stream) but never the measurement noise (its own generator).
    """

    def __init__(self, config: AltimeterFaultConfig):
        self.config = config
        self.rng = np.random.default_rng(int(config.fault_seed))
        #: End (s) of the current random dropout; -inf when none is running.
        self.dropout_until = -math.inf
        #: Index of the last sample instant taken (-1: none yet).
        self.last_sample_index = -1
        c = config
        self._window = (c.dropout_start - TIME_TOLERANCE, c.dropout_start + c.dropout_duration - TIME_TOLERANCE)

    def advance(self, time: float, h: float) -> None:
        """Run the random dropout process over the step (time - h, time]; onset at ``time``."""
        c = self.config
        if c.dropout_rate > 0.0 and time >= self.dropout_until:
            if self.rng.random() < -math.expm1(-c.dropout_rate * h):
                self.dropout_until = time + self.rng.exponential(c.dropout_mean_duration)

    def is_sample_instant(self, time: float) -> bool:
        """True at the first communication point at or after each sample instant j * T_s."""
        period = self.config.altimeter_sample_period
        if period <= 0.0:
            return True
        index = math.floor(time / period + TIME_TOLERANCE)
        if index > self.last_sample_index:
            self.last_sample_index = index
            return True
        return False

    def in_dropout(self, time: float) -> bool:
        """True while a random dropout or the scheduled window [start, start + duration) runs."""
        lo, hi = self._window
        return time < self.dropout_until or lo <= time < hi

    def corrupt(self, time: float, altitude: float, measured: float) -> tuple[bool, float]:
        """(valid, measured return) at a sample instant.

        Parameters
        ----------
        time : s
        altitude : true altitude y (m), for the range limit
        measured : noisy return y + noise (m)
        """
        c = self.config
        if self.in_dropout(time) or (c.max_range > 0.0 and altitude > c.max_range):
            return False, measured
        if c.outlier_probability > 0.0 and self.rng.random() < c.outlier_probability:
            spike = c.outlier_magnitude if self.rng.random() < 0.5 else -c.outlier_magnitude
            measured = measured + spike
        return True, measured

    def get_state(self) -> tuple:
        return (self.rng.bit_generator.state, self.dropout_until, self.last_sample_index)

    def set_state(self, saved: tuple) -> None:
        rng_state, self.dropout_until, self.last_sample_index = saved
        self.rng.bit_generator.state = rng_state


class RunStopped(Exception):
    """A run stopped early; the results up to ``time`` are valid and kept."""

    def __init__(self, message: str, time: float | None):
        super().__init__(message)
        self.time = time
        #: Filled by the caller that collected the results so far (e.g. run_reference).
        self.results = None


class CollisionDetected(RunStopped):
    """The clearance (true altitude) reached zero."""

    def __init__(self, time: float | None, x: float, altitude: float):
        at = "" if time is None else f"at t={time:.6g} s, "
        super().__init__(f"collision: the vehicle touched the floor {at}x={x:.6g} m (altitude {altitude:.6g} m)",
                         time)
        self.x = x
        self.altitude = altitude


class NonFiniteSignal(RunStopped):
    """A signal became NaN or Inf."""

    def __init__(self, component: str, variable: str, value: float, time: float | None):
        at = "" if time is None else f" at t={time:.6g} s"
        super().__init__(f"divergence: {component}.{variable} = {float(value)!r}{at}", time)
        self.component = component
        self.variable = variable
        self.value = value


class ModelDomainExit(RunStopped):
    """The vehicle left the domain where the model of Section 2 holds (u > 0)."""

    def __init__(self, time: float | None, u: float):
        at = "" if time is None else f" at t={time:.6g} s"
        super().__init__(
            f"divergence: surge speed u={u:.6g} m/s <= 0{at}; the vehicle model holds for u > 0 only "
            "(Section 2: the drag u D_h of Eq. 1 and J_p = u/|nu D_p| of Eq. 5)",
            time,
        )
        self.u = u


def check_model_domain(time: float | None, u: float) -> None:
    """Raise :class:`ModelDomainExit` when the surge speed ``u`` (m/s) is <= 0.

    With u <= 0 the drag term u D_h of Eq. (1) feeds energy in and the run
    blows up to NaN a second or so later; stopping here names the cause.
    """
    if u <= 0.0:
        raise ModelDomainExit(time, u)


def check_collision(time: float | None, x: float, altitude: float) -> None:
    """Raise :class:`CollisionDetected` when the true altitude ``altitude`` (m) is <= 0."""
    if altitude <= 0.0:
        raise CollisionDetected(time, x, altitude)


def check_finite(component: str | Mapping, names, values, time: float | None = None) -> None:
    """Raise :class:`NonFiniteSignal` naming the first NaN or Inf among ``values``.

    Parameters
    ----------
    component : the component's name, or a mapping variable name -> component name
    names, values : sequences of equal length (floats)
    time : s, for the message

    One ``sum`` on the fast path: a sum of finite numbers is finite unless it
    overflows, and an overflow alone finds no culprit and passes.
    """
    if math.isfinite(sum(values)):
        return
    for name, value in zip(names, values):
        if not math.isfinite(value):
            owner = component if isinstance(component, str) else component.get(name, "?")
            raise NonFiniteSignal(owner, name, value, time)
