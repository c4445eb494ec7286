"""plant.fmu: the nonlinear AUV over a seabed with an altimeter (paper Eqs. 1-7, 11; Section 3).

A thin adapter over :class:`auv_cosim.plant.Plant`: parameters are
``SCHEMAS["plant"]``, inputs beta (rad) and nu (rev/s) held over the step,
outputs the measured altitude deviation and the true states.  The vehicle is
integrated with RK4 on the fixed internal step ``internal_step`` whatever the
communication step.
"""

from auv_fmu_adapter import ComponentSlave, hold_module_dict

hold_module_dict(globals())  # pythonfmu 0.7.0 refcount bug, see auv_fmu_adapter.hold_module_dict


class AuvPlant(ComponentSlave):
    """Nonlinear vertical-plane AUV, seabed profile and altimeter."""

    component = "plant"
    description = "AUV bottom following: nonlinear vehicle (Eqs. 1-7) over a seabed with an altimeter (Section 3)"
    inputs = (
        ("beta", "rad", "wing angle beta (saturated at beta_max inside)", 0.0),
        ("nu", "rev/s", "propeller rotation rate nu (start: surge trim at the default u0)", 0.0),
    )
    outputs = (
        ("altitude_deviation", "m", "measured altitude deviation y - y_d (altimeter, with noise)", 0.0),
        ("altitude", "m", "true altitude y (signed orthogonal distance to the floor)", 0.0),
        ("altitude_error", "m", "true altitude deviation y - y_d", 0.0),
        ("u", "m/s", "surge speed", 0.0),
        ("w", "m/s", "heave speed", 0.0),
        ("q", "rad/s", "pitch rate", 0.0),
        ("x_c", "m", "x position of the reference point C (earth frame)", 0.0),
        ("z_c", "m", "depth of the reference point C (positive down)", 0.0),
        ("theta_c", "rad", "pitch angle theta_c", 0.0),
        ("theta", "rad", "pitch relative to the floor theta_c - theta*", 0.0),
        ("theta_star", "rad", "floor slope angle theta* at the closest point", 0.0),
        ("f", "rad/s", "disturbance f = -d theta*/dt", 0.0),
        ("floor_z", "m", "floor depth at the closest point", 0.0),
        ("altitude_valid", "1", "1 when altitude_deviation is a new valid altimeter sample, 0 when held", 0.0),
    )

    @classmethod
    def build(cls, lib, parameters):
        return lib.parameters.make_plant(parameters)

    @classmethod
    def start_values(cls, lib):
        values = super().start_values(lib)
        defaults = lib.parameters.defaults("plant")
        vehicle = lib.parameters.make_plant(defaults).vehicle
        values["nu"] = lib.vehicle.trim_propeller_rate(vehicle, defaults["u0"])
        return values

    def advance(self, step_size):
        self.model.step(step_size, self.values["beta"], self.values["nu"])

    @classmethod
    def outputs_of(cls, plant):
        return (
            plant.altitude_deviation,
            plant.altitude,
            plant.altitude - plant.config.y_d,  # altitude_error
            plant.u,
            plant.w,
            plant.q,
            plant.x_c,
            plant.z_c,
            plant.theta_c,
            plant.theta,
            plant.theta_star,
            plant.f,
            plant.floor_z,
            plant.altitude_valid,
        )
