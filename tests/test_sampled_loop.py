"""The sampled loop at communication step h stays close to the continuous design (item 8).

Loop: the LINEAR plant x' = A x + B beta (Eqs. 15-16) advanced exactly over each
step with beta held (ZOH); at the end of the step y = C x is sampled, the
estimator (``StateEstimator`` mode 'linear': sampled Kalman filter, Van Loan
Q_d, R_d = R_o / h, current-estimator form) is updated with it and the newest
beta = K x_hat is applied over the next step.  Reference: the continuous
closed loop of Eqs. (17)-(20), x' = A x + B K x_hat,
x_hat' = (A + B K - M C) x_hat + M C x, advanced with its exact matrix
exponential.  Response to an initial altitude offset k(0) = 1 m, x_hat(0) = 0.

Measures and bounds (h = 0.01, 0.02, 0.05 s):

* output: max_t |y_sampled - y_cont| <= 5 % of max_t |y_cont| (LQG/LTR, 40 s);
  <= 8 % for the FW-LQG runtime (200 s; its loop is slower and less damped);
* poles: the eigenvalues z of the sampled loop's one-step map, taken from the
  runtime code itself (stepping basis vectors), give s = log(z) / h; for
  LQG/LTR each is within 0.8 h (relative, h in s: 4 % at 0.05 s) of its
  continuous pole (optimal one-to-one matching), and the errors shrink about
  linearly with h;
* FW-LQG: with the default weights the loop has a 4.3 deg phase margin, so the
  half-step delay of the held beta moves some of its poles by up to ~40 % at
  h = 0.05 s; the sampled poles are within 5 % of those of the continuous loop
  with that delay h/2 (3rd-order Pade) in series, which shows the runtime adds
  no other timing error.
"""

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from auv_cosim.estimation import StateEstimator, zoh_input_matrix
from auv_cosim.fwlqg import FwLqgController, fw_lqg_design
from auv_cosim.lqg import closed_loop_matrix, lqg_ltr_design
from auv_cosim.vehicle import VehicleParams

STEPS = (0.01, 0.02, 0.05)
X0 = np.array([0.0, 0.0, 0.0, 1.0, 0.0])  # k(0) = 1 m


@pytest.fixture(scope="module")
def lqg():
    return lqg_ltr_design()


@pytest.fixture(scope="module")
def fw():
    return fw_lqg_design()


def continuous_output(a_cl: np.ndarray, h: float, n: int) -> np.ndarray:
    """y(t_j), t_j = j h, of the continuous closed loop (plant state first) from (X0, 0)."""
    step = scipy.linalg.expm(a_cl * h)
    z = np.concatenate([X0, np.zeros(a_cl.shape[0] - 5)])
    out = np.empty(n + 1)
    out[0] = z[3]
    for j in range(1, n + 1):
        z = step @ z
        out[j] = z[3]
    return out


class LinearPlant:
    """x' = A x + B beta over a step h, beta held (exact ZOH)."""

    def __init__(self, model, h):
        self.phi = scipy.linalg.expm(model.A * h)
        self.gamma = zoh_input_matrix(model.A, model.B, h).ravel()

    def step(self, x, beta):
        return self.phi @ x + self.gamma * beta


def lqg_loop_step(design, plant, h):
    """One loop step as a function of (x, x_hat) -> (x, x_hat), through the runtime StateEstimator."""
    estimator = StateEstimator(VehicleParams(), design.model, design.Q_o, design.R_o, "linear")
    k = design.K.ravel()

    def step(x, x_hat):
        estimator.x_hat = x_hat.copy()
        beta = float(k @ x_hat)
        x = plant.step(x, beta)
        return x, estimator.step(h, beta, float(x[3])).copy()

    return step


def fw_loop_step(design, plant, h):
    """One loop step as a function of (x, (x_bar_hat, x3_tilde)) through the runtime FwLqgController."""
    runtime = FwLqgController(design)
    n_bar = design.A_bar.shape[0]
    k = design.K_bar.ravel()

    def step(x, ctrl):
        x_hat, x3 = ctrl[:n_bar], ctrl[n_bar:]
        u_bar = float(k @ x_hat)
        runtime.set_state((x_hat, x3, u_bar, 0.0))
        beta = runtime.wing_angle()  # the beta the runtime applied at this state
        x = plant.step(x, beta)
        runtime.step(h, float(x[3]))
        return x, np.concatenate([runtime.x_hat, runtime.x3])

    return step


def simulate(step, n_ctrl, n):
    x, ctrl = X0.copy(), np.zeros(n_ctrl)
    out = np.empty(n + 1)
    out[0] = x[3]
    for j in range(1, n + 1):
        x, ctrl = step(x, ctrl)
        out[j] = x[3]
    return out


def one_step_map(step, n_ctrl):
    """The loop is linear: its one-step matrix, column by column, from the runtime code."""
    n = 5 + n_ctrl
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        x, ctrl = step(e[:5], e[5:])
        cols.append(np.concatenate([x, ctrl]))
    return np.array(cols).T


def pole_errors(a_step, h, continuous):
    s = np.log(np.linalg.eigvals(a_step).astype(complex)) / h
    cost = np.abs(s[:, None] - continuous[None, :]) / np.abs(continuous[None, :])
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    return cost[rows, cols]


def test_sampled_lqg_loop_tracks_the_continuous_design(lqg):
    a_cl = np.block([[lqg.model.A, lqg.model.B @ lqg.K],
                     [lqg.M @ lqg.model.C, lqg.model.A + lqg.model.B @ lqg.K - lqg.M @ lqg.model.C]])
    continuous_poles = np.linalg.eigvals(a_cl)
    output_err, pole_err = [], []
    for h in STEPS:
        n = int(round(40.0 / h))
        y_cont = continuous_output(a_cl, h, n)
        step = lqg_loop_step(lqg, LinearPlant(lqg.model, h), h)
        y_samp = simulate(step, 5, n)
        output_err.append(np.max(np.abs(y_samp - y_cont)) / np.max(np.abs(y_cont)))
        pole_err.append(np.max(pole_errors(one_step_map(step, 5), h, continuous_poles)))
        assert output_err[-1] <= 0.05, (h, output_err[-1])
        assert pole_err[-1] <= 0.8 * h, (h, pole_err[-1])
    assert 2.5 < output_err[-1] / output_err[0] < 8.0  # first order in h
    assert 2.5 < pole_err[-1] / pole_err[0] < 8.0


def test_sampled_fw_lqg_loop_tracks_the_continuous_design(fw):
    import control

    a_cl = closed_loop_matrix(fw.plant(), fw.controller())
    n_ctrl = fw.A_bar.shape[0] + fw.n3
    output_err = []
    for h in (0.02, 0.05):
        n = int(round(200.0 / h))
        y_cont = continuous_output(a_cl, h, n)
        step = fw_loop_step(fw, LinearPlant(fw.model, h), h)
        y_samp = simulate(step, n_ctrl, n)
        output_err.append(np.max(np.abs(y_samp - y_cont)) / np.max(np.abs(y_cont)))
        assert output_err[-1] <= 0.08, (h, output_err[-1])
        delay = control.tf2ss(*control.pade(h / 2.0, 3))
        delayed_poles = np.linalg.eigvals(closed_loop_matrix(fw.plant(), control.series(fw.controller(), delay)))
        errors = pole_errors(one_step_map(step, n_ctrl), h, delayed_poles)
        assert np.max(errors) <= 0.05, (h, np.max(errors))
    assert output_err[1] > output_err[0]
