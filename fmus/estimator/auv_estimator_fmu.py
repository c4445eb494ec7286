"""estimator.fmu: sampled Kalman filter / paper EKF / full EKF of x = (w, q, theta, k, x_f) (Eqs. 19, 23-28).

A thin adapter over :class:`auv_cosim.estimation.StateEstimator` built by
:func:`auv_cosim.parameters.make_estimator`: each step predicts over the
communication step with the applied beta held and updates with the measured
altitude deviation at the end of the step.
"""

from auv_fmu_adapter import ComponentSlave, hold_module_dict

hold_module_dict(globals())  # pythonfmu 0.7.0 refcount bug, see auv_fmu_adapter.hold_module_dict


class AuvEstimator(ComponentSlave):
    """State estimator of the linearised AUV model (linear KF, paper EKF or full EKF)."""

    component = "estimator"
    description = "AUV bottom following: state estimator x_hat = (w, q, theta, k, x_f) (Eqs. 19, 23-28)"
    inputs = (
        ("altitude_deviation", "m", "measured altitude deviation y - y_d", 0.0),
        ("beta", "rad", "wing angle beta applied over the step", 0.0),
        ("altitude_valid", "1", "1: altitude_deviation is a new valid sample (update); 0: predict only", 1.0),
    )
    outputs = (
        ("w_hat", "m/s", "estimated heave speed", 0.0),
        ("q_hat", "rad/s", "estimated pitch rate", 0.0),
        ("theta_hat", "rad", "estimated pitch relative to the floor", 0.0),
        ("k_hat", "m", "estimated altitude deviation", 0.0),
        ("x_f_hat", "1", "estimated disturbance-model state", 0.0),
        ("f_hat", "rad/s", "estimated disturbance f_hat = C_f x_f_hat", 0.0),
        ("innovation", "m", "measurement minus predicted k of the last update", 0.0),
        # Innovation gate (docs/faults.md); counts as Reals like every output of the adapter.
        ("normalised_innovation", "1", "innovation / sqrt(S) of the last valid sample (0 without one)", 0.0),
        ("rejected_count", "1", "samples rejected by the innovation gate so far", 0.0),
        ("invalid_count", "1", "steps without a valid altimeter sample so far", 0.0),
    )

    @classmethod
    def build(cls, lib, parameters):
        return lib.parameters.make_estimator(parameters)

    def advance(self, step_size):
        values = self.values
        self.model.step(step_size, values["beta"], values["altitude_deviation"], values["altitude_valid"] >= 0.5)

    @classmethod
    def outputs_of(cls, estimator):
        return (
            *estimator.x_hat.tolist(),  # w_hat, q_hat, theta_hat, k_hat, x_f_hat as Python floats, one call
            estimator.f_hat,
            estimator.innovation,
            estimator.normalised_innovation,
            float(estimator.rejected_count),
            float(estimator.invalid_count),
        )
