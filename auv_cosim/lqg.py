"""LQG/LTR design on the linearised model (paper Eqs. 17-24, Section 5.1).

Conventions of the paper: beta = K x_hat with K = -R_c^{-1} B^T P (Eq. 22),
observer gain M = S C^T R_o^{-1} (Eq. 24), state order (w, q, theta, k, x_f).
LQG/LTR weights: Q_c = c^T c with c the output row, R_c = sigma;
Q_o = B B^T + G G^T, R_o = kappa.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field, fields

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
class LoopMargins:
    """Stability margins of a loop broken at the plant input (the wing angle beta).

    With the paper's sign convention (beta = C(s) y, positive feedback), the
    loop transfer function in the usual negative-feedback convention is
    L(s) = -C(s) P(s): the closed loop is stable iff 1 + L(s) has no zeros in
    the closed right half-plane.  Gain margins are factors on |L| (1 = none),
    phase margins in degrees, frequencies in rad/s.
    """

    gain_margin: float  #: smallest factor > 1 on the loop gain that destabilises (inf if none)
    gain_margin_lower: float  #: largest factor < 1 on the loop gain that destabilises (0 if none)
    phase_margin_deg: float  #: smallest |phase change| at a gain crossover that destabilises
    gain_crossover_rad_s: float  #: frequency of the phase margin, |L| = 1 (nan if none)
    phase_crossover_rad_s: float  #: frequency of ``gain_margin``, arg L = -180 deg (nan if none)
    phase_crossover_lower_rad_s: float  #: frequency of ``gain_margin_lower`` (nan if none)
    disk_margin: float  #: balanced (skew 0) disk margin alpha = 1 / max |S - 1/2|
    disk_gain_margin: float  #: (2 + alpha) / (2 - alpha), a factor
    disk_phase_margin_deg: float  #: 2 atan(alpha / 2) in degrees
    modulus_margin: float  #: min |1 + L(j w)| = 1 / ||S||_inf
    closed_loop_stable: bool  #: all closed-loop poles in Re < 0

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


#: Default frequency grid (rad/s) for disk margins and sensitivity peaks.
DEFAULT_OMEGA = np.logspace(-5.0, 4.0, 4000)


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

    def controller(self):
        """The controller from y (m) to beta (rad), Eqs. (19)-(20), as a ``control.StateSpace``."""
        return observer_controller(self.model.A, self.model.B, self.model.C, self.K, self.M)

    def plant(self):
        """The design model from beta to y, Eqs. (15)-(16), as a ``control.StateSpace``."""
        return self.model.as_statespace()

    def separation_poles(self) -> np.ndarray:
        """Closed-loop poles by separation: eig(A + B K) then eig(A - M C) (1/s)."""
        A, B, C = self.model.A, self.model.B, self.model.C
        return np.concatenate([np.linalg.eigvals(A + B @ self.K), np.linalg.eigvals(A - self.M @ C)])

    def closed_loop_poles(self, plant=None) -> np.ndarray:
        """Poles of the loop closed around ``plant`` (default: the design model), sorted."""
        return closed_loop_poles(self.plant() if plant is None else plant, self.controller())

    def margins(self, plant=None, omega: np.ndarray | None = None) -> LoopMargins:
        """Margins at the plant input, see :class:`LoopMargins` (default plant: the design model)."""
        return loop_margins(self.plant() if plant is None else plant, self.controller(), omega)


def controller_model(vehicle: VehicleParams, params: DesignParams) -> LinearModel:
    """The linear model the controller is designed on (hydrodynamics scaled by ``hydro_scale``).

    Raises ``ValueError`` naming the first invalid vehicle or design parameter,
    before any Riccati equation is attempted.
    """
    vehicle.validate()
    params.validate()
    return linear_model(vehicle.with_scaled_hydrodynamics(params.hydro_scale), params.u0, params.disturbance)


def lqg_ltr_gains(
    A: np.ndarray, B: np.ndarray, G: np.ndarray, C: np.ndarray, R_c: float, R_o: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """LQG/LTR gains for x' = A x + B u + G xi, y = C x (Section 5.1, Eqs. 21-24).

    Weights: Q_c = C^T C, R_c (scalar); Q_o = B B^T + G G^T (input-noise LTR), R_o (scalar).

    Returns
    -------
    (K, M, P, S, Q_o)
        K = -R_c^{-1} B^T P (1 x n, u = K x_hat), M = S C^T R_o^{-1} (n x 1) and
        the stabilising solutions P, S of the AREs (21) and (23).

    Raises
    ------
    ValueError
        If R_c or R_o is not a finite number > 0, (A, B) is not stabilisable,
        (A, C) is not detectable, or a Riccati solution does not stabilise.
    """
    # scipy's Riccati solver, the one control.lqr / control.lqe call without slycot: python-control's import
    # (with matplotlib, 1-1.7 s) would be most of a controller FMU's instantiation, for two AREs.
    import scipy.linalg

    for name, value in (("R_c", R_c), ("R_o", R_o)):
        if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f"design parameter {name}={value!r} must be a finite number > 0")
    A, B, G, C = (np.asarray(m, dtype=float) for m in (A, B, G, C))
    _check_stabilisable(A, B)
    _check_detectable(A, C)
    Q_c = C.T @ C
    Q_o = B @ B.T + G @ G.T
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q_c, np.array([[float(R_c)]]))  # Eq. (21)
        S = scipy.linalg.solve_continuous_are(A.T, C.T, Q_o, np.array([[float(R_o)]]))  # Eq. (23), the dual
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"design refused: Riccati equation (21)/(23) has no stabilising solution ({exc})") from None
    K = -(B.T @ P) / float(R_c)  # the paper's beta = K x, K = -R_c^-1 B^T P
    M = (S @ C.T) / float(R_o)
    for what, closed in (("A + B K (Eq. 22)", A + B @ K), ("A - M C (Eq. 24)", A - M @ C)):
        worst = float(np.max(np.linalg.eigvals(closed).real))
        if not worst < 0.0:
            raise ValueError(f"design refused: {what} is not stable (largest real part {worst:.4g} 1/s)")
    return K, M, P, S, Q_o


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
    vehicle = vehicle or VehicleParams()
    params = params or DesignParams()
    key = (vehicle, params)
    cached = _DESIGNS.get(key)
    if cached is not None:
        _DESIGNS.move_to_end(key)
        return cached
    try:
        model = controller_model(vehicle, params)
        K, M, P, S, Q_o = lqg_ltr_gains(model.A, model.B, model.G, model.C, params.R_c, params.R_o)
    except ValueError as exc:  # numpy's LinAlgError too: a solver's words alone name no parameter
        message = str(exc)
        if message.startswith("design parameter"):
            raise
        values = ", ".join(f"{f.name}={getattr(params, f.name):g}" for f in fields(params))
        raise ValueError(f"{message} (design parameters {values})") from None
    design = LqgDesign(model=model, params=params, K=K, M=M, P=P, S=S, Q_o=Q_o, R_o=params.R_o)
    _freeze_arrays(design)
    _freeze_arrays(model)
    _DESIGNS[key] = design
    while len(_DESIGNS) > DESIGNS_KEPT:
        _DESIGNS.popitem(last=False)
    return design


#: Designs kept per process, by (vehicle, design parameters): a design is a pure function of them, and the
#: estimator and the controller of a run ask for the same one, again at each instantiation (two CAREs each,
#: 5-10 ms of a repeated run of the headline scenario).  Least recently used out.
DESIGNS_KEPT = 64
_DESIGNS: OrderedDict = OrderedDict()


def _freeze_arrays(record) -> None:
    """Make the numpy arrays of a (shared) dataclass read-only: a caller changing one in place would change
    every later run's design; numpy refuses the write instead."""
    for f in fields(record):
        value = getattr(record, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False


def observer_controller(A: np.ndarray, B: np.ndarray, C: np.ndarray, K: np.ndarray, M: np.ndarray):
    """Observer-based controller from y to u, Eqs. (19)-(20), as a ``control.StateSpace``.

    x_hat' = (A + B K - M C) x_hat + M y,  u = K x_hat  (no direct term).
    """
    import control

    return control.ss(A + B @ K - M @ C, M, K, np.zeros((K.shape[0], M.shape[1])))


def closed_loop_matrix(plant, controller) -> np.ndarray:
    """State matrix of plant (A, B, C, 0) and controller (A_c, B_c, C_c, D_c) with u = controller(y).

    Positive feedback as in the paper (beta = K x_hat): state (x, x_c),
    [[A + B D_c C, B C_c], [B_c C, A_c]].  The plant must have no direct term.
    """
    A, B, C = plant.A, plant.B, plant.C
    if np.any(np.asarray(plant.D) != 0.0):
        raise ValueError("closed_loop_matrix: the plant must be strictly proper (D = 0)")
    Ac, Bc, Cc, Dc = controller.A, controller.B, controller.C, controller.D
    return np.block([[A + B @ Dc @ C, B @ Cc], [Bc @ C, Ac]])


def closed_loop_poles(plant, controller) -> np.ndarray:
    """Eigenvalues (1/s) of :func:`closed_loop_matrix`, sorted by real then imaginary part."""
    poles = np.linalg.eigvals(closed_loop_matrix(plant, controller))
    return poles[np.lexsort((poles.imag, poles.real))]


def loop_transfer(plant, controller):
    """L(s) = -C(s) P(s): the loop broken at the plant input, negative-feedback convention."""
    return -(controller * plant)


def loop_margins(plant, controller, omega: np.ndarray | None = None) -> LoopMargins:
    """Gain, phase and disk margins at the plant input, see :class:`LoopMargins`.

    Classical margins from ``control.stability_margins`` (all crossings;
    crossings at w = 0 of integrators, where |L| is infinite, are ignored);
    the balanced disk margin from ``control.disk_margins`` on the grid
    ``omega`` (rad/s, default :data:`DEFAULT_OMEGA`).
    """
    import control

    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    L = loop_transfer(plant, controller)
    with np.errstate(over="ignore"):  # polynomial evaluation of high-order loops may overflow far out
        raw = control.stability_margins(L, returnall=True)
    gm, pm, _sm, w_pc, w_gc, _w_sm = (np.atleast_1d(np.asarray(v, dtype=float)) for v in raw)
    valid = np.isfinite(gm) & (gm > 0.0) & (w_pc > 0.0)
    gm, w_pc = gm[valid], w_pc[valid]
    upper, lower = gm > 1.0, gm < 1.0
    i_up = np.argmin(np.where(upper, gm, np.inf)) if upper.any() else None
    i_lo = np.argmax(np.where(lower, gm, -np.inf)) if lower.any() else None
    valid_pm = np.isfinite(pm)
    pm, w_gc = pm[valid_pm], w_gc[valid_pm]
    i_pm = int(np.argmin(np.abs(pm))) if pm.size else None

    response = L(1j * omega)
    one_plus_l = 1.0 + np.asarray(response).reshape(-1)
    modulus = float(np.min(np.abs(one_plus_l)))
    if hasattr(control, "disk_margins"):
        alpha = float(control.disk_margins(L, omega, skew=0.0)[0])
    else:
        alpha = float(1.0 / np.max(np.abs(1.0 / one_plus_l - 0.5)))
    disk_gain = (2.0 + alpha) / (2.0 - alpha) if alpha < 2.0 else math.inf
    stable = bool(np.all(closed_loop_poles(plant, controller).real < 0.0))
    return LoopMargins(
        gain_margin=float(gm[i_up]) if i_up is not None else math.inf,
        gain_margin_lower=float(gm[i_lo]) if i_lo is not None else 0.0,
        phase_margin_deg=float(abs(pm[i_pm])) if i_pm is not None else math.inf,
        gain_crossover_rad_s=float(w_gc[i_pm]) if i_pm is not None else math.nan,
        phase_crossover_rad_s=float(w_pc[i_up]) if i_up is not None else math.nan,
        phase_crossover_lower_rad_s=float(w_pc[i_lo]) if i_lo is not None else math.nan,
        disk_margin=alpha,
        disk_gain_margin=disk_gain,
        disk_phase_margin_deg=math.degrees(2.0 * math.atan(alpha / 2.0)),
        modulus_margin=modulus,
        closed_loop_stable=stable,
    )


def _pbh_defect(A: np.ndarray, B: np.ndarray, lam: complex) -> bool:
    """True if [A - lam I, B] loses rank (PBH test), relative to the size of A and B."""
    n = A.shape[0]
    sv = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
    scale = max(1.0, np.linalg.norm(A, 2), np.linalg.norm(B, 2))
    return sv[-1] <= 1e-9 * scale


def _check_stabilisable(A: np.ndarray, B: np.ndarray) -> None:
    """Every eigenvalue of A with Re >= 0 must be controllable from the input B."""
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-9 and _pbh_defect(A, B, lam):
            raise ValueError(
                f"design refused: (A, B) is not stabilisable: the mode at eigenvalue {lam:.4g} 1/s "
                "cannot be moved by the wing angle beta"
            )


def _check_detectable(A: np.ndarray, C: np.ndarray) -> None:
    """Every eigenvalue of A with Re >= 0 must be observable from the output C."""
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-9 and _pbh_defect(A.T, C.T, np.conj(lam)):
            raise ValueError(
                f"design refused: (A, C) is not detectable: the mode at eigenvalue {lam:.4g} 1/s "
                "is not seen by the measured output y"
            )
