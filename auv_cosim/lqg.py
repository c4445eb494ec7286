"""LQG/LTR design on the linearised model (paper Eqs. 17-24, Section 5.1).

Conventions of the paper: beta = K x_hat with K = -R_c^{-1} B^T P (Eq. 22),
observer gain M = S C^T R_o^{-1} (Eq. 24), state order (w, q, theta, k, x_f).
LQG/LTR weights: Q_c = c^T c with c the output row, R_c = sigma;
Q_o = B B^T + G G^T, R_o = kappa.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .linear_model import DisturbanceModel, LinearModel, linear_model
from .vehicle import VehicleParams


def _d(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class DesignParams:
    """Design parameters of the LQG/LTR controller (the figure captions' values)."""

    u0: float = _d(2.0, "m/s", "nominal surge speed u0 of the linearisation")
    R_c: float = _d(30.0, "1", "control weight R_c = sigma (Eq. 21)")
    R_o: float = _d(0.1, "m2", "measurement-noise weight R_o = kappa (Eq. 23)")
    A_d: float = _d(-0.1, "1/s", "disturbance-model pole A_f (Eq. 14)")
    G_d: float = _d(5.0, "1", "disturbance-model input gain B_f (Eq. 14)")
    hydro_scale: float = _d(1.0, "1", "factor on the controller's D_h coefficients (Figs. 32-33: 0.5)")

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid design parameter."""
        for name in ("u0", "R_c", "R_o", "G_d", "hydro_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"design parameter {name}={value!r} must be a finite number > 0")
        if not (math.isfinite(self.A_d) and self.A_d < 0.0):
            raise ValueError(f"design parameter A_d={self.A_d!r} must be < 0 (stable disturbance model)")

    @property
    def disturbance(self) -> DisturbanceModel:
        return DisturbanceModel(A_f=self.A_d, B_f=self.G_d)


@dataclass(frozen=True)
class LqgDesign:
    """Result of :func:`lqg_ltr_design`."""

    model: LinearModel
    params: DesignParams
    K: np.ndarray  #: state-feedback gain, beta = K x_hat (1 x 5)
    M: np.ndarray  #: observer gain (5 x 1)
    P: np.ndarray  #: control Riccati solution (Eq. 21)
    S: np.ndarray  #: filter Riccati solution (Eq. 23)
    Q_o: np.ndarray  #: process-noise intensity used for the filter
    R_o: float  #: measurement-noise intensity used for the filter


def controller_model(vehicle: VehicleParams, params: DesignParams) -> LinearModel:
    """The linear model the controller is designed on (hydrodynamics scaled by ``hydro_scale``)."""
    params.validate()
    return linear_model(vehicle.with_scaled_hydrodynamics(params.hydro_scale), params.u0, params.disturbance)


def lqg_ltr_design(vehicle: VehicleParams | None = None, params: DesignParams | None = None) -> LqgDesign:
    """LQG/LTR controller of Section 5.1 for the linearised AUV.

    Parameters
    ----------
    vehicle : vehicle coefficients (Appendix A defaults if None)
    params : design parameters (the Figures 3-9 values if None)

    Returns
    -------
    LqgDesign
        Gains in the paper's convention: beta = K x_hat, K = -R_c^{-1} B^T P.

    Raises
    ------
    ValueError
        If a weight is not positive or the model is not stabilisable/detectable.
    """
    import control

    vehicle = vehicle or VehicleParams()
    params = params or DesignParams()
    model = controller_model(vehicle, params)
    A, B, G, C = model.A, model.B, model.G, model.C
    _check_stabilisable(A, B, "(A, B)")
    _check_stabilisable(A.T, C.T, "(A, C) detectable")
    Q_c = C.T @ C
    R_c = np.array([[params.R_c]])
    try:
        K_lqr, P, _ = control.lqr(A, B, Q_c, R_c)
    except Exception as exc:  # python-control raises several types
        raise ValueError(f"LQ design failed: {exc}") from None
    Q_o = B @ B.T + G @ G.T
    try:
        M, S, _ = control.lqe(A, np.eye(5), C, Q_o, np.array([[params.R_o]]))
    except Exception as exc:
        raise ValueError(f"Kalman filter design failed: {exc}") from None
    # python-control returns u = -K x; the paper writes beta = K x with K = -R^-1 B'P.
    K = -np.asarray(K_lqr)
    return LqgDesign(
        model=model, params=params, K=K, M=np.asarray(M), P=np.asarray(P), S=np.asarray(S), Q_o=Q_o, R_o=params.R_o
    )


def _check_stabilisable(A: np.ndarray, B: np.ndarray, what: str) -> None:
    """PBH test: every eigenvalue with Re >= 0 must be controllable through B."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-9:
            rank = np.linalg.matrix_rank(np.hstack([A - lam * np.eye(n), B]), tol=1e-9)
            if rank < n:
                raise ValueError(f"design refused: {what} is not stabilisable at eigenvalue {lam:.4g}")
