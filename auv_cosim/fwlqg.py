"""Frequency-weighted LQG (paper Section 5.3, Appendix B, Eqs. 29-38).

Criterion (31): J_FW = E[(F1 y)^2 + lambda (F2 beta)^2] with F1 low-pass and F2
high-pass, both stable and stably invertible.  By Eq. (34) the optimal
controller is C_FW = F3 C_bar with F3 = F2^{-1} F1 and C_bar the LQG controller
of the weighted problem: plant P_bar = P F3, disturbance F1 H, criterion (29).

Reading used here (docs/design.md): the disturbance xi of Eq. (15) enters the
5-state model through theta (x_f), not at the output as Eq. (36) prints it;
because the filters are SISO, F1 H = H F1 is realised by F1 filtering xi
before it enters the model.  Augmented state (x3 [F3], x [w, q, theta, k, x_f],
x1 [F1 on xi]):

    x3' = A3 x3 + B3 u_bar
    x'  = A x + B (C3 x3 + D3 u_bar) + G (C1 x1 + D1 xi)
    x1' = A1 x1 + B1 xi
    y   = C x

C_bar is the LQG/LTR controller of this model (Q_c = C_bar^T C_bar,
R_c = lambda; Q_o = B_bar B_bar^T + G_bar G_bar^T, R_o) and the controller
applied to the plant is C_bar followed by F3 (Eqs. 37-38).  With unit weights
(k = 1, a = b) the filters have no state and C_FW is the LQG/LTR controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .estimation import SampledFilter, sampled_filter, zoh_input_matrix
from .linear_model import LinearModel
from .step_cache import StepCache, same_step
from .lqg import DesignParams, LoopMargins, closed_loop_poles, controller_model, lqg_ltr_gains, loop_margins
from .vehicle import VehicleParams


def _w(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class FrequencyWeights:
    """First-order lead-lag weights F(s) = k (1 + s/a) / (1 + s/b) (caption of Figure 6).

    F1 weights the output (low-pass: a > b), F2 the wing angle (high-pass: a < b).
    """

    fw_k1: float = _w(1.0, "1", "F1 gain k")
    fw_a1: float = _w(1.0, "rad/s", "F1 zero a")
    fw_b1: float = _w(0.01, "rad/s", "F1 pole b")
    fw_k2: float = _w(1.0, "1", "F2 gain k")
    fw_a2: float = _w(0.01, "rad/s", "F2 zero a")
    fw_b2: float = _w(1.0, "rad/s", "F2 pole b")

    def validate(self) -> None:
        for name in ("fw_k1", "fw_a1", "fw_b1", "fw_k2", "fw_a2", "fw_b2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"frequency-weight parameter {name}={value!r} must be > 0")

    @classmethod
    def from_corner(cls, corner_rad_s: float, ratio: float) -> "FrequencyWeights":
        """F1 low-pass and F2 high-pass with the same corner and pass/stop gain ratio (Figure 6).

        F1 = (1 + s/(r w_c)) / (1 + s/w_c): gain 1 below w_c, 1/r above r w_c;
        F2 = (1 + s/w_c) / (1 + s/(r w_c)): gain 1 below w_c, r above r w_c.
        ``from_corner(0.01, 100)`` gives the defaults; ratio 1 gives unit weights.
        """
        for name, value in (("corner_rad_s", corner_rad_s), ("ratio", ratio)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"frequency-weight {name}={value!r} must be > 0")
        return cls(
            fw_k1=1.0, fw_a1=ratio * corner_rad_s, fw_b1=corner_rad_s,
            fw_k2=1.0, fw_a2=corner_rad_s, fw_b2=ratio * corner_rad_s,
        )  # fmt: skip


class Filter(NamedTuple):
    """A SISO filter's state-space matrices (A, B, C, D) as numpy arrays; ``control.ss(*f)`` for python-control.

    The design and the runtime need only the matrices, so a controller FMU host
    needs no python-control (docs/fmus.md); the analysis builds
    ``control.StateSpace`` objects from them.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def nstates(self) -> int:
        return int(self.A.shape[0])


def lead_lag(k: float, a: float, b: float) -> Filter:
    """F(s) = k (1 + s/a) / (1 + s/b) as a :class:`Filter`.

    One state (A = -b, B = 1, C = k (b/a)(a - b), D = k b/a) when a != b; a
    static gain k with no state when a == b (the filter would be 1 anyway).
    """
    for name, value in (("k", k), ("a", a), ("b", b)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"lead-lag parameter {name}={value!r} must be > 0")
    if a == b:
        return Filter(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(k)]]))
    k, a, b = float(k), float(a), float(b)
    return Filter(np.array([[-b]]), np.array([[1.0]]), np.array([[k * (b / a) * (a - b)]]), np.array([[k * b / a]]))


def series(first: Filter, second: Filter) -> Filter:
    """``second`` after ``first`` (y = second(first(u))), state (x_first, x_second): ``control.series``'s realisation.

    A = [[A1, 0], [B2 C1, A2]], B = [B1; B2 D1], C = [D2 C1, C2], D = D2 D1.
    """
    n1, n2 = first.nstates, second.nstates
    A = np.block([[first.A, np.zeros((n1, n2))], [second.B @ first.C, second.A]])
    B = np.vstack([first.B, second.B @ first.D])
    C = np.hstack([second.D @ first.C, second.C])
    return Filter(A, B, C, second.D @ first.D)


def weight_filters(weights: FrequencyWeights) -> tuple[Filter, Filter]:
    """(F1, F3 = F2^{-1} F1) (F2^{-1} = lead_lag(1/k2, b2, a2))."""
    weights.validate()
    f1 = lead_lag(weights.fw_k1, weights.fw_a1, weights.fw_b1)
    f2_inv = lead_lag(1.0 / weights.fw_k2, weights.fw_b2, weights.fw_a2)
    return f1, series(f1, f2_inv)


@dataclass(frozen=True)
class FwLqgDesign:
    """Result of :func:`fw_lqg_design`: the augmented model of Eq. (36) (as read here) and its gains.

    Augmented state x_bar = (x3 [n3], x [5], x1 [n1]); u_bar = K_bar x_bar_hat.
    """

    model: LinearModel  #: the 5-state design model P (with hydro_scale)
    params: DesignParams
    weights: FrequencyWeights
    F1: Filter  #: F1 (``control.ss(*F1)`` for python-control)
    F3: Filter  #: F3 = F2^{-1} F1
    A_bar: np.ndarray
    B_bar: np.ndarray  #: input u_bar
    G_bar: np.ndarray  #: disturbance xi
    C_bar: np.ndarray  #: output y = k
    K_bar: np.ndarray  #: 1 x n_bar, u_bar = K_bar x_bar_hat (Eq. 35)
    M_bar: np.ndarray  #: n_bar x 1 filter gain
    Q_o: np.ndarray  #: B_bar B_bar^T + G_bar G_bar^T
    R_o: float

    @property
    def n3(self) -> int:
        return self.F3.nstates

    @property
    def n1(self) -> int:
        return self.F1.nstates

    def weighted_controller(self):
        """C_bar, from y to u_bar (Eqs. 19-20 on the augmented model)."""
        import control

        A, B, C, K, M = self.A_bar, self.B_bar, self.C_bar, self.K_bar, self.M_bar
        return control.ss(A + B @ K - M @ C, M, K, np.zeros((1, 1)))

    def controller(self):
        """C_FW = F3 C_bar from y (m) to beta (rad), Eq. (38), as a ``control.StateSpace``.

        State (x_bar_hat, x3_tilde): x3_tilde' = A3 x3_tilde + B3 K_bar x_bar_hat,
        beta = C3 x3_tilde + D3 K_bar x_bar_hat.
        """
        import control

        A3, B3, C3, D3 = self.F3
        A, B, C, K, M = self.A_bar, self.B_bar, self.C_bar, self.K_bar, self.M_bar
        n, n3 = A.shape[0], self.n3
        a = np.block([[A + B @ K - M @ C, np.zeros((n, n3))], [B3 @ K, A3]])
        b = np.vstack([M, np.zeros((n3, 1))])
        c = np.hstack([D3 @ K, C3])
        return control.ss(a, b, c, np.zeros((1, 1)))

    def plant(self):
        """The 5-state design model from beta to y."""
        return self.model.as_statespace()

    def closed_loop_poles(self, plant=None) -> np.ndarray:
        return closed_loop_poles(self.plant() if plant is None else plant, self.controller())

    def margins(self, plant=None, omega: np.ndarray | None = None) -> LoopMargins:
        return loop_margins(self.plant() if plant is None else plant, self.controller(), omega)


def augmented_model(model: LinearModel, f1: Filter, f3: Filter) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A_bar, B_bar, G_bar, C_bar) for x_bar = (x3, x, x1), see the module docstring."""
    A3, B3, C3, D3 = f3
    A1, B1, C1, D1 = f1
    A, B, G, C = model.A, model.B, model.G, model.C
    n3, n, n1 = A3.shape[0], A.shape[0], A1.shape[0]
    A_bar = np.block(
        [
            [A3, np.zeros((n3, n)), np.zeros((n3, n1))],
            [B @ C3, A, G @ C1],
            [np.zeros((n1, n3)), np.zeros((n1, n)), A1],
        ]
    )
    B_bar = np.vstack([B3, B @ D3, np.zeros((n1, 1))])
    G_bar = np.vstack([np.zeros((n3, 1)), G @ D1, B1])
    C_bar = np.hstack([np.zeros((1, n3)), C, np.zeros((1, n1))])
    return A_bar, B_bar, G_bar, C_bar


def fw_lqg_design(
    vehicle: VehicleParams | None = None, params: DesignParams | None = None, weights: FrequencyWeights | None = None
) -> FwLqgDesign:
    """Frequency-weighted LQG/LTR controller, Eq. (34): C_FW = F2^{-1} F1 C_LQ(P F2^{-1} F1, F1 H, lambda).

    lambda = R_c, R_o as in :class:`~auv_cosim.lqg.DesignParams`; the model P
    uses ``hydro_scale`` like the LQG/LTR design.

    Raises
    ------
    ValueError
        On a non-positive weight or filter parameter, or a design the Riccati
        equations cannot stabilise.
    """
    vehicle = vehicle or VehicleParams()
    params = params or DesignParams()
    weights = weights or FrequencyWeights()
    model = controller_model(vehicle, params)
    f1, f3 = weight_filters(weights)
    A_bar, B_bar, G_bar, C_bar = augmented_model(model, f1, f3)
    K, M, _P, _S, Q_o = lqg_ltr_gains(A_bar, B_bar, G_bar, C_bar, params.R_c, params.R_o)
    return FwLqgDesign(
        model=model, params=params, weights=weights, F1=f1, F3=f3,
        A_bar=A_bar, B_bar=B_bar, G_bar=G_bar, C_bar=C_bar, K_bar=K, M_bar=M, Q_o=Q_o, R_o=params.R_o,
    )  # fmt: skip


@dataclass(frozen=True)
class _AugmentedModel:
    """The A, B, C that :func:`~auv_cosim.estimation.sampled_filter` needs."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray


class FwLqgController:
    """Discrete-time runtime of C_FW at a communication step h (same scheme as the estimators).

    Each step: the sampled Kalman filter of the augmented model (Van Loan Q_d,
    R_d = R_o / h, current-estimator form) predicts over h with the previous
    u_bar held and updates with the newest y; u_bar = K_bar x_bar_hat; the
    series filter F3 (exact ZOH discretisation) advances over the step just
    ended with the previous u_bar held, and beta = C3 x3_tilde + D3 u_bar.
    Hidden state: (x_bar_hat, x3_tilde, u_bar), see :meth:`get_state`.
    """

    def __init__(self, design: FwLqgDesign):
        self.design = design
        self._model = _AugmentedModel(design.A_bar, design.B_bar, design.C_bar)
        self._k = design.K_bar.ravel().copy()
        self._c_out = design.C_bar.ravel().copy()
        f3 = design.F3
        self._a3 = f3.A
        self._b3 = f3.B
        self._c3 = f3.C.ravel()
        self._d3 = float(f3.D[0, 0])
        #: (sampled filter, Phi3, Gamma3) per step, a few kept (see auv_cosim.step_cache); the first step's
        #: filter is scipy's, the others solved by doubling (as StateEstimator.nominal_step)
        self.nominal_step = math.nan
        self._steps = StepCache(self._discretise)
        self.x_hat = np.zeros(design.A_bar.shape[0])
        self.x3 = np.zeros(self._a3.shape[0])
        self.u_bar = 0.0
        self.innovation = 0.0

    def discretisation(self, h: float) -> tuple[SampledFilter, np.ndarray, np.ndarray]:
        """(sampled filter, Phi3, Gamma3) for step ``h`` (s), computed for a new step, the last few kept."""
        if self.nominal_step != self.nominal_step:  # NaN: the first step is the nominal one
            self.nominal_step = float(h)
        return self._steps(h)

    def _discretise(self, h: float) -> tuple[SampledFilter, np.ndarray, np.ndarray]:
        import scipy.linalg

        doubling = round(h, 12) != round(self.nominal_step, 12)
        filt = sampled_filter(self._model, self.design.Q_o, self.design.R_o, h, doubling=doubling)
        return filt, scipy.linalg.expm(self._a3 * h), zoh_input_matrix(self._a3, self._b3, h).ravel()

    def step(self, h: float, y: float, valid: bool = True) -> float:
        """Advance one step of ``h`` (s) with the newest measured deviation ``y`` (m); beta (rad, unsaturated).

        ``valid`` False (no new valid altimeter sample): predict only, ``y`` is ignored.
        """
        filt, phi3, gamma3 = self.discretisation(h)
        prior = filt.Phi @ self.x_hat + filt.Gamma * self.u_bar
        if valid:
            self.innovation = y - float(self._c_out @ prior)
            self.x_hat = prior + filt.L * self.innovation
        else:
            self.innovation = 0.0
            self.x_hat = prior
        self.x3 = phi3 @ self.x3 + gamma3 * self.u_bar
        self.u_bar = float(self._k @ self.x_hat)
        return self.wing_angle()

    def wing_angle(self) -> float:
        """beta = C3 x3_tilde + D3 u_bar (rad, unsaturated) for the current hidden state (Eq. 37)."""
        return float(self._c3 @ self.x3) + self._d3 * self.u_bar

    def get_state(self) -> tuple:
        """Copy of the whole hidden state (for fmi2GetFMUstate)."""
        return (self.x_hat.copy(), self.x3.copy(), self.u_bar, self.innovation, self.nominal_step)

    def set_state(self, state: tuple) -> None:
        """Restore :meth:`get_state`'s tuple (its first four items alone keep the nominal step)."""
        x_hat, x3, u_bar, innovation, *nominal = state
        if np.shape(x_hat) != self.x_hat.shape or np.shape(x3) != self.x3.shape:
            raise ValueError(f"FW-LQG state: x_bar_hat must have {len(self.x_hat)} values and x3 {len(self.x3)}")
        self.x_hat = np.array(x_hat, dtype=float)
        self.x3 = np.array(x3, dtype=float)
        self.u_bar = float(u_bar)
        self.innovation = float(innovation)
        if nominal and not same_step(nominal[0], self.nominal_step):
            self.nominal_step = float(nominal[0])
            self._steps = StepCache(self._discretise)  # its entries were designed for another nominal step
