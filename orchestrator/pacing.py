"""Real-time pacing of the master's loop: macro steps against the wall clock, for rigs.

``auv-cosim simulate ... --real-time [FACTOR]`` starts macro step k (simulated
time t_k = k h) at wall time t_0 + k h / FACTOR, so FACTOR = 1 is real time,
2 twice as fast, 0.5 half as fast.  The schedule is absolute: a step that
finishes late (an *overrun*: its end after the next step's start) does not
shift the steps after it; they start at once until the loop is back on the
schedule, as a rig's fixed-rate task does.  Nothing is skipped or dropped.

The first macro step runs before the schedule starts (step 1 starts at its
end): in FMI 2.0 co-simulation an FMU learns the communication step only at
its first ``fmi2DoStep``, so that step designs the estimator's and the
controller's sampled filters for h (about 50 ms in the pythonfmu FMUs, 0.1 ms
in the native ones).  A rig does that step during its start-up; its wall time
is reported apart.

Waiting is a sleep to about :data:`SPIN_S` before the start, then a short
spin on the monotonic clock (``time.perf_counter``), so that a step starts
within microseconds of its time rather than the scheduler's sleep
granularity (typically 50-100 us on Linux, ~1 ms or more elsewhere).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

#: s before a step's start at which the pacer stops sleeping and spins on the clock
SPIN_S = 0.0005


def check_factor(factor) -> float:
    """The real-time factor as a float, or ValueError naming the value and what is allowed."""
    try:
        value = float(factor)
    except (TypeError, ValueError):
        raise ValueError(f"real-time factor {factor!r} is not a number (1.0 = real time)") from None
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"real-time factor {factor!r} must be a finite number > 0 (1.0 = real time)")
    return value


@dataclass(frozen=True)
class PacingReport:
    """How a paced run kept to its schedule.

    ``lateness`` of a step is the wall time of its end minus its deadline
    (the next step's scheduled start): negative when it finished in time.
    """

    factor: float  #: real-time factor (1.0 = real time)
    steps: int  #: macro steps paced
    overruns: int  #: steps that ended after their deadline
    worst_lateness_s: float  #: s, the largest lateness (negative: every step ended before its deadline)
    worst_step_s: float  #: s, the longest macro step's own wall time (the work, without the wait)
    worst_start_delay_s: float  #: s, the latest start after its scheduled time (the wake-up jitter, or catching up)
    budget_s: float  #: s, wall time per macro step, h / factor
    first_step_s: float  #: s, the first macro step's wall time: it runs before the schedule starts

    def summary_line(self) -> str:
        """One line for the CLI's summary."""
        ms = 1e3
        head = (f"real time x{self.factor:g}: {self.steps} steps of {ms * self.budget_s:.3g} ms wall after the "
                f"first ({ms * self.first_step_s:.3g} ms), {self.overruns} overrun{'' if self.overruns == 1 else 's'}")
        if self.overruns:
            return f"{head}, worst {ms * self.worst_lateness_s:.3f} ms late; longest step {ms * self.worst_step_s:.3f} ms"
        return (f"{head}; every step ended at least {-ms * self.worst_lateness_s:.3f} ms before its deadline "
                f"(longest step {ms * self.worst_step_s:.3f} ms, latest start {ms * self.worst_start_delay_s:.3f} ms "
                f"after its time)")


class RealTimePacer:
    """Start macro step k at ``t_0 + k h / factor`` of the monotonic clock and record each step's lateness.

    Use: ``wait(k)`` before stepping from t_k, ``finished(k)`` after; ``report()`` at the end.  The first
    step is not paced; the schedule starts at its end.
    """

    def __init__(self, factor: float, step_size: float, clock=time.perf_counter, sleep=time.sleep):
        self.factor = check_factor(factor)
        self.budget = float(step_size) / self.factor
        self._clock, self._sleep = clock, sleep
        self._origin = None
        self._started = 0.0
        self.steps = 0
        self.overruns = 0
        self.worst_lateness = -math.inf
        self.worst_step = 0.0
        self.worst_start_delay = 0.0
        self._first_done = False
        #: s, the first macro step's wall time (before the schedule starts)
        self.first_step = 0.0

    def start_time(self, k: int) -> float:
        """Scheduled wall time (clock seconds) of step k's start."""
        return self._origin + k * self.budget

    def wait(self, k: int) -> None:
        """Block until step k's scheduled start (at once when it is already past).

        The first step is not paced: the schedule starts at its end (see :attr:`first_step`).
        """
        if self._origin is None:
            if not self._first_done:
                self._started = self._clock()
                return
            self._origin = self._clock() - k * self.budget
        target = self.start_time(k)
        remaining = target - self._clock()
        if remaining > SPIN_S:
            self._sleep(remaining - SPIN_S)
        while self._clock() < target:
            pass
        self._started = self._clock()
        self.worst_start_delay = max(self.worst_start_delay, self._started - target)

    def finished(self, k: int) -> None:
        """Record the end of the macro step from t_k (its deadline: step k + 1's start)."""
        now = self._clock()
        if not self._first_done:
            self._first_done = True
            self.first_step = now - self._started
            return
        lateness = now - self.start_time(k + 1)
        self.steps += 1
        if lateness > 0.0:
            self.overruns += 1
        self.worst_lateness = max(self.worst_lateness, lateness)
        self.worst_step = max(self.worst_step, now - self._started)

    def report(self) -> PacingReport:
        return PacingReport(self.factor, self.steps, self.overruns,
                            self.worst_lateness if self.steps else 0.0, self.worst_step, self.worst_start_delay,
                            self.budget, self.first_step)
