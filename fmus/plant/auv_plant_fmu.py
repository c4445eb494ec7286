"""plant.fmu: the nonlinear AUV over a seabed with an altimeter (paper Eqs. 1-7, 11; Section 3).

A thin adapter over :class:`auv_cosim.plant.Plant`: parameters are
``SCHEMAS["plant"]``, inputs beta (rad) and nu (rev/s) held over the step,
outputs the measured altitude deviation and the true states.  The vehicle is
integrated with RK4 on the fixed internal step ``internal_step`` whatever the
communication step.
"""

from auv_fmu_adapter import ComponentSlave

from auv_cosim.parameters import make_plant
from auv_cosim.vehicle import VehicleParams, trim_propeller_rate

_TRIM_NU = trim_propeller_rate(VehicleParams(), 2.0)


class AuvPlant(ComponentSlave):
    """Nonlinear vertical-plane AUV, seabed profile and altimeter."""

    component = "plant"
    description = "AUV bottom following: nonlinear vehicle (Eqs. 1-7) over a seabed with an altimeter (Section 3)"
    inputs = (
        ("beta", "rad", "wing angle beta (saturated at beta_max inside)", 0.0),
        ("nu", "rev/s", "propeller rotation rate nu", _TRIM_NU),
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
    )

    @classmethod
    def build(cls, parameters):
        return make_plant(parameters)

    def advance(self, step_size):
        self.model.step(step_size, self.values["beta"], self.values["nu"])

    @classmethod
    def read_outputs(cls, plant, parameters):
        return {
            "altitude_deviation": plant.altitude_deviation,
            "altitude": plant.altitude,
            "altitude_error": plant.altitude - plant.config.y_d,
            "u": plant.u,
            "w": plant.w,
            "q": plant.q,
            "x_c": plant.x_c,
            "z_c": plant.z_c,
            "theta_c": plant.theta_c,
            "theta": plant.theta,
            "theta_star": plant.theta_star,
            "f": plant.f,
            "floor_z": plant.floor_z,
        }
