"""The recorded signals of the closed loop: names, units, descriptions.

A module of constants only (no numpy, no numba): the master, the system FMU
and the CLI read these names without importing the physics
(:mod:`auv_cosim.closed_loop` re-exports them).
"""

#: Recorded signals: (column, unit, description); the CSV and the master use these names.
SIGNALS = (
    ("x_c", "m", "vehicle x position"),
    ("z_c", "m", "vehicle depth (positive down)"),
    ("floor_z", "m", "floor depth under the vehicle"),
    ("altitude", "m", "true altitude y (signed orthogonal distance to the floor)"),
    ("altitude_error", "m", "true altitude deviation y - y_d"),
    ("altitude_deviation", "m", "measured altitude deviation (controller input)"),
    ("beta", "rad", "applied wing angle"),
    ("nu", "rev/s", "propeller rate"),
    ("u", "m/s", "surge speed"),
    ("w", "m/s", "heave speed"),
    ("q", "rad/s", "pitch rate"),
    ("theta_c", "rad", "pitch angle"),
    ("theta", "rad", "pitch relative to the floor theta_c - theta*"),
    ("theta_star", "rad", "floor slope angle at the closest point"),
    ("f", "rad/s", "disturbance f = -d theta*/dt"),
    ("w_hat", "m/s", "estimated heave speed"),
    ("q_hat", "rad/s", "estimated pitch rate"),
    ("theta_hat", "rad", "estimated relative pitch"),
    ("k_hat", "m", "estimated altitude deviation"),
    ("x_f_hat", "1", "estimated disturbance-model state"),
    ("f_hat", "rad/s", "estimated disturbance"),
    ("solve_time", "s", "controller: wall time of the NMPC's solve in this step (0 for the LQ kinds)"),
    ("nmpc_fallbacks", "1", "controller: NMPC steps that fell back to the LQ law so far"),
)
SIGNAL_NAMES = tuple(name for name, _u, _d in SIGNALS)

PLANT_SIGNALS = ("x_c", "z_c", "floor_z", "altitude", "altitude_deviation", "u", "w", "q", "theta_c", "theta",
                 "theta_star", "f")
