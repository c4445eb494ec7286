"""The controller: LQ wing law beta = K x_hat (Eq. 20) with saturation, and the speed loop.

:class:`Controller` is what ``controller.fmu`` and the in-process reference
run both step.  Two modes:

* state feedback: beta = sat(K x_hat) from an external estimator's x_hat;
* output feedback: an internal :class:`~auv_cosim.estimation.StateEstimator`
  (same code as ``estimator.fmu``) driven by the measured altitude deviation
  and the applied beta, so the one unit closes the loop on its own.

``propeller_moment_model = 1`` (docs/modelling.md): the internal estimator's
model includes the propeller's pitch moment at the trim, and the LQ law holds
the trim (x_0, beta_0) of :func:`~auv_cosim.linearisation.propeller_moment_trim`,
beta = sat(beta_0 + K (x_hat - x_0)): without that term beta = K x_hat can
only balance the constant moment with a steady altitude offset, however well
x_hat is estimated.

``kind = nmpc`` replaces beta = sat(K x_hat) by the receding-horizon law of
:mod:`auv_cosim.nmpc` on the same x_hat; a step it cannot solve in time falls
back to the LQ law, saturated and rate-limited like the NMPC's own command,
and is counted in ``nmpc_fallbacks``.

The speed loop holds u near u0 (MODEL-NOTES: the paper gives no nu law):
nu = nu0 + k_p (u0 - u) + k_i int (u0 - u) dt, nu0 the surge trim of
:func:`~auv_cosim.vehicle.trim_propeller_rate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .estimation import EstimatorModelParams, StateEstimator
from .linear_model import propeller_moment_bias
from .lqg import DesignParams, lqg_ltr_design
from .vehicle import VehicleParams, saturate, trim_propeller_rate

CONTROLLER_KINDS = ("lqg_ltr", "fw_lqg", "nmpc")


def _s(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class SpeedLoopParams:
    """Proportional-integral surge-speed loop on the propeller rate."""

    k_p: float = _s(2.0, "rev/m", "proportional gain of the speed loop (rev/s per m/s)")
    k_i: float = _s(0.5, "rev/m.s", "integral gain of the speed loop (rev/s per m)")
    nu_max: float = _s(20.0, "rev/s", "propeller rate limit |nu| <= nu_max")

    def validate(self) -> None:
        for name in ("k_p", "k_i"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"speed-loop parameter {name}={value!r} must be >= 0")
        if not (math.isfinite(self.nu_max) and self.nu_max > 0.0):
            raise ValueError(f"speed-loop parameter nu_max={self.nu_max!r} must be > 0")


class SpeedLoop:
    """Discrete PI speed loop; hidden state: the error integral."""

    def __init__(self, vehicle: VehicleParams, u0: float, params: SpeedLoopParams):
        params.validate()
        self.params = params
        self.u0 = u0
        self.nu_trim = trim_propeller_rate(vehicle, u0)
        self.integral = 0.0
        self.nu = self.nu_trim

    def step(self, h: float, u: float) -> float:
        """Propeller rate (rev/s) after a step ``h`` with measured surge speed ``u`` (m/s)."""
        error = self.u0 - u
        self.integral += error * h
        p = self.params
        self.nu = saturate(self.nu_trim + p.k_p * error + p.k_i * self.integral, p.nu_max)
        return self.nu


class Controller:
    """Wing law and speed loop, stepped at the communication step."""

    def __init__(
        self,
        vehicle: VehicleParams,
        design: DesignParams,
        beta_max: float = math.radians(90.0),
        output_feedback: bool = False,
        estimator_mode: str = "linear",
        kind: str = "lqg_ltr",
        speed_loop: SpeedLoopParams | None = None,
        weights=None,
        gating=None,
        nmpc=None,
        estimator_model: EstimatorModelParams | None = None,
    ):
        """``nmpc``: :class:`~auv_cosim.nmpc.NmpcParams` of ``kind = nmpc``; ``estimator_model``: what the
        internal estimator's model contains (:class:`~auv_cosim.estimation.EstimatorModelParams`)."""
        if kind not in CONTROLLER_KINDS:
            raise ValueError(f"controller kind {kind!r} is not one of {', '.join(CONTROLLER_KINDS)}")
        if not (math.isfinite(beta_max) and beta_max > 0.0):
            raise ValueError(f"beta_max={beta_max!r} must be > 0 rad")
        estimator_model = estimator_model or EstimatorModelParams()
        estimator_model.validate()  # in state feedback too, where it is unused: a bad value is an error either way
        self.kind = kind
        self.beta_max = beta_max
        self.output_feedback = output_feedback or kind == "fw_lqg"
        self.design = lqg_ltr_design(vehicle, design)
        model_vehicle = vehicle.with_scaled_hydrodynamics(design.hydro_scale)
        self.estimator = None
        self.fw = None
        if kind == "fw_lqg":
            from .fwlqg import FwLqgController, fw_lqg_design

            self.fw = FwLqgController(fw_lqg_design(vehicle, design, weights))
        elif self.output_feedback:
            # the propeller's moment at the trim the speed loop holds (the unscaled vehicle's, docs/modelling.md)
            bias = propeller_moment_bias(vehicle, design.u0) if estimator_model.propeller_moment_model else None
            self.estimator = StateEstimator(
                model_vehicle, self.design.model, self.design.Q_o, self.design.R_o, estimator_mode, gating, bias
            )
        self.K = self.design.K.ravel().copy()
        self._K = tuple(self.K.tolist())  # for wing_angle's scalar sum
        self.speed = SpeedLoop(vehicle, design.u0, speed_loop or SpeedLoopParams())
        #: beta_0 - K x_0 of the propeller-moment trim (0: the paper's law beta = K x_hat)
        self.beta_offset = 0.0
        if estimator_model.propeller_moment_model and kind != "fw_lqg":
            from .linearisation import propeller_moment_trim

            # at the propeller rate the speed loop trims to (the unscaled vehicle's), as the estimator's bias
            x_0, beta_0 = propeller_moment_trim(model_vehicle, design.u0, self.speed.nu_trim)
            self.beta_offset = beta_0 - float(self.K @ x_0)
        self.beta = 0.0
        self.beta_unsaturated = 0.0
        #: NMPC: wall time of the last step's solve (s; 0 for the LQ kinds) and the steps that fell back so far
        self.solve_time = 0.0
        self.nmpc_fallbacks = 0
        self.nmpc = None
        if kind == "nmpc":
            from .nmpc import NmpcParams, NmpcWingLaw, terminal_weight

            from .linearisation import propeller_moment_trim

            nmpc = nmpc or NmpcParams()
            nmpc.validate()
            model = self.design.model
            # the trim its prediction needs against the propeller's moment, at the speed loop's propeller rate
            trim = propeller_moment_trim(model_vehicle, design.u0, self.speed.nu_trim)
            self.nmpc = NmpcWingLaw(model_vehicle, nmpc, beta_max, float(model.A[2, 4]), float(model.A[4, 4]),
                                    terminal_weight(model_vehicle, design.u0, design.disturbance, nmpc), trim)

    @property
    def nu(self) -> float:
        return self.speed.nu

    def wing_angle(self, x_hat) -> float:
        """beta = sat(K x_hat, beta_max) (Eq. 20) for a state estimate x_hat = (w, q, theta, k, x_f)
        (plus beta_0 - K x_0 with ``propeller_moment_model``).

        ``x_hat``: an array or a sequence of 5 floats (what controller.fmu's inputs give).
        """
        # Five products summed in Python floats: 0.15 us, against 0.75 us for an array and K.dot.
        k_w, k_q, k_theta, k_k, k_f = self._K
        w, q, theta, k, x_f = x_hat.tolist() if isinstance(x_hat, np.ndarray) else x_hat
        self.beta_unsaturated = k_w * w + k_q * q + k_theta * theta + k_k * k + k_f * x_f
        if self.beta_offset:  # skipped at 0, so that the paper's law keeps its exact floating-point sum
            self.beta_unsaturated += self.beta_offset
        self.beta = saturate(self.beta_unsaturated, self.beta_max)
        return self.beta

    def step(self, h: float, u: float, x_hat=None, y: float | None = None,
             valid: bool = True) -> tuple[float, float]:
        """One controller step; returns (beta [rad], nu [rev/s]).

        In state-feedback mode pass ``x_hat`` (array or 5 floats); in output-feedback mode pass the
        measured altitude deviation ``y`` (m); the internal estimator is fed the
        beta applied over the step just ended; ``valid`` False (no new valid
        altimeter sample) makes it predict without updating.
        """
        if self.nmpc is not None:
            return self._nmpc_step(h, u, x_hat, y, valid)
        if self.fw is not None:
            self.beta_unsaturated = self.fw.step(h, y, valid)
            self.beta = saturate(self.beta_unsaturated, self.beta_max)
        else:
            if self.estimator is not None:
                x_hat = self.estimator.step(h, self.beta, y, valid)
            self.wing_angle(x_hat)
        self.speed.step(h, u)
        return self.beta, self.speed.nu

    def _nmpc_step(self, h: float, u: float, x_hat, y, valid: bool) -> tuple[float, float]:
        """kind = nmpc: the NMPC's beta for the next step, or the LQ law's on a fallback (module docstring)."""
        if self.estimator is not None:
            x_hat = self.estimator.step(h, self.beta, y, valid)
        beta_prev = self.beta
        nu = self.speed.step(h, u)  # first: the prediction holds the nu of the coming step
        x = x_hat.tolist() if isinstance(x_hat, np.ndarray) else [float(v) for v in x_hat]
        law = self.nmpc
        beta = law.step(h, x, u, nu, beta_prev, law.c_f * x[4])
        self.solve_time = law.solve_time
        if beta is None:
            self.nmpc_fallbacks += 1
            self.wing_angle(x)  # beta_unsaturated = K x_hat
            rate = law.params.nmpc_beta_rate_max * h
            beta = saturate(min(beta_prev + rate, max(beta_prev - rate, self.beta_unsaturated)), self.beta_max)
            law.after_fallback(beta)
        else:
            self.beta_unsaturated = beta
        self.beta = beta
        return self.beta, nu

    def get_state(self) -> tuple:
        """Copy of the whole hidden state."""
        est = None if self.estimator is None else self.estimator.get_state()
        fw = None if self.fw is None else self.fw.get_state()
        nmpc = None if self.nmpc is None else (self.nmpc.get_state(), self.solve_time, self.nmpc_fallbacks)
        return (self.beta, self.beta_unsaturated, self.speed.integral, self.speed.nu, est, fw, nmpc)

    def set_state(self, state: tuple) -> None:
        self.beta, self.beta_unsaturated, self.speed.integral, self.speed.nu, est, fw, *rest = state
        if est is not None:
            self.estimator.set_state(est)
        if fw is not None:
            self.fw.set_state(fw)
        nmpc = rest[0] if rest else None
        if nmpc is not None:
            law_state, self.solve_time, self.nmpc_fallbacks = nmpc
            self.nmpc.set_state(law_state)
