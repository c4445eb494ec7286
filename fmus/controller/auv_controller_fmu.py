"""controller.fmu: LQ wing law beta = sat(K x_hat) (Eqs. 20-22) and the PI speed loop on nu.

A thin adapter over :class:`auv_cosim.controller.Controller` built by
:func:`auv_cosim.parameters.make_controller`.  ``output_feedback = 0``: state
feedback from an estimator's x_hat inputs; ``output_feedback = 1``: an
internal estimator (same code as estimator.fmu) driven by the measured
altitude deviation, so this FMU closes the loop on its own.  ``kind = nmpc``:
the receding-horizon law of :mod:`auv_cosim.nmpc` (needs CasADi, see
resources/requirements.txt); outputs ``solve_time`` and ``nmpc_fallbacks``,
and a fallback to the LQ law is logged as a warning (the first, then every
:data:`FALLBACK_LOG_EVERY`-th) with its reason.
"""

from pythonfmu.enums import Fmi2Status

from auv_fmu_adapter import ComponentSlave, hold_module_dict, tuple_getter

hold_module_dict(globals())  # pythonfmu 0.7.0 refcount bug, see auv_fmu_adapter.hold_module_dict

_STATE_INPUTS = ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat")
#: after the first fallback of the NMPC, every this many are logged
FALLBACK_LOG_EVERY = 100
_pick_state = tuple_getter(_STATE_INPUTS)


class AuvController(ComponentSlave):
    """LQG/LTR (or FW-LQG) wing-angle controller with a surge-speed loop."""

    component = "controller"
    description = "AUV bottom following: LQG/LTR wing law beta = sat(K x_hat) (Eqs. 20-22) and speed loop"
    inputs = (
        ("w_hat", "m/s", "estimated heave speed (state feedback)", 0.0),
        ("q_hat", "rad/s", "estimated pitch rate (state feedback)", 0.0),
        ("theta_hat", "rad", "estimated pitch relative to the floor (state feedback)", 0.0),
        ("k_hat", "m", "estimated altitude deviation (state feedback)", 0.0),
        ("x_f_hat", "1", "estimated disturbance-model state (state feedback)", 0.0),
        ("altitude_deviation", "m", "measured altitude deviation y - y_d (output feedback)", 0.0),
        ("u", "m/s", "measured surge speed", 2.0),
        ("altitude_valid", "1", "1: altitude_deviation is a new valid sample; 0: internal estimator predicts only", 1.0),
    )
    outputs = (
        ("beta", "rad", "wing angle command, saturated at beta_max", 0.0),
        ("nu", "rev/s", "propeller rate command", 0.0),
        ("beta_unsaturated", "rad", "wing angle K x_hat before saturation", 0.0),
        ("solve_time", "s", "wall time of the NMPC's solve in this step (0 for the LQ kinds)", 0.0),
        ("nmpc_fallbacks", "1", "NMPC steps that fell back to the LQ law so far", 0.0),
    )

    @classmethod
    def build(cls, lib, parameters):
        return lib.parameters.make_controller(parameters)

    def advance(self, step_size):
        values = self.values
        model = self.model
        fallbacks = model.nmpc_fallbacks
        model.step(step_size, values["u"], x_hat=_pick_state(values), y=values["altitude_deviation"],
                   valid=values["altitude_valid"] >= 0.5)
        if model.nmpc_fallbacks != fallbacks and (model.nmpc_fallbacks == 1
                                                   or model.nmpc_fallbacks % FALLBACK_LOG_EVERY == 0):
            self.log(f"{self.instance_name}: NMPC fell back to the LQ law ({model.nmpc.status}); "
                     f"{model.nmpc_fallbacks} fallback(s) so far", Fmi2Status.warning)

    @classmethod
    def outputs_of(cls, controller):
        return (controller.beta, controller.nu, controller.beta_unsaturated, controller.solve_time,
                float(controller.nmpc_fallbacks))
