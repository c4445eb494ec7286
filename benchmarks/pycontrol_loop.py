"""The closed loop as a python-control user would write it: ``nlsys`` + ``interconnect`` + ``input_output_response``.

Plant: one ``control.nlsys`` for vehicle + floor + altimeter whose right-hand
side is :meth:`auv_cosim.vehicle.VehicleDynamics.derivatives` (Eqs. 1-2) and
whose output is :func:`auv_cosim.altimeter.altimeter_reading` (Section 3.1).
Controller: the continuous LQG/LTR controller of Eqs. (19)-(20) from
:meth:`auv_cosim.lqg.LqgDesign.controller` (y -> beta) and the PI speed loop
as an LTI system.  Both are continuous: this is the continuous-time loop the
sampled co-simulation approximates, integrated by ``solve_ivp`` (RK45, the
python-control default) with outputs at the communication points.

Only the benchmark uses this; it is a baseline for cost, not a simulation path.
"""

from __future__ import annotations

import math
import time

import numpy as np

from auv_cosim.altimeter import altimeter_reading
from auv_cosim.parameters import coerce, make_controller, make_plant


def build_loop(plant_values: dict, controller_values: dict):
    """(interconnected ``control`` system, initial state) of the continuous closed loop."""
    import control

    plant = make_plant(plant_values)
    controller = make_controller(controller_values)  # its design and speed-loop trim
    dynamics, profile, y_d = plant.dynamics, plant.profile, plant.config.y_d
    beta_max = plant.vehicle.beta_max
    speed = controller.speed
    u0, nu_trim = speed.u0, speed.nu_trim

    def vehicle_rhs(t, x, u, params):
        beta = max(-beta_max, min(beta_max, u[0]))
        return np.array(dynamics.derivatives(tuple(x), beta, nu_trim + u[1]))

    def vehicle_output(t, x, u, params):
        su, w, _q, x_c, z_c, th = x
        st, ct = math.sin(th), math.cos(th)
        reading = altimeter_reading(profile, x_c, z_c, su * ct + w * st, -su * st + w * ct)
        return np.array([reading.altitude - y_d, su - u0])

    vehicle = control.nlsys(vehicle_rhs, vehicle_output, inputs=["beta", "dnu"], outputs=["y", "du"],
                            states=["u", "w", "q", "x_c", "z_c", "theta_c"], name="vehicle")
    wing_law = controller.design.controller()  # x_hat' = (A+BK-MC) x_hat + M y, beta = K x_hat
    wing_law = control.ss(wing_law.A, wing_law.B, wing_law.C, wing_law.D, inputs=["y"], outputs=["beta"],
                          name="lqg")
    p = speed.params
    speed_loop = control.ss([[0.0]], [[1.0]], [[-p.k_i]], [[-p.k_p]], inputs=["du"], outputs=["dnu"], name="speed")
    loop = control.interconnect([vehicle, wing_law, speed_loop], inplist=[], outlist=["y", "beta", "du"],
                                name="closed_loop")
    x0 = np.concatenate([np.array(plant.state), np.zeros(wing_law.nstates + 1)])
    return loop, x0


def run(plant_values: dict, controller_values: dict, stop_time: float = 100.0, step: float = 0.05) -> dict:
    """Integrate the loop; returns wall time (s), steps and the response's max |y - y_d| (m)."""
    import control

    build_started = time.perf_counter()
    loop, x0 = build_loop(coerce("plant", plant_values), coerce("controller", controller_values))
    n = int(round(stop_time / step))
    t_eval = np.linspace(0.0, n * step, n + 1)
    started, cpu_started = time.perf_counter(), time.process_time()
    response = control.input_output_response(loop, t_eval, 0.0, X0=x0)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    y = np.asarray(response.outputs)[0]
    return {"wall_s": wall, "cpu_s": cpu, "build_s": started - build_started, "steps": n,
            "max_abs_altitude_error": float(np.max(np.abs(y))), "final_altitude_error": float(y[-1])}


def main(argv=None) -> int:
    """``python benchmarks/pycontrol_loop.py [SCENARIO]``: the script a python-control user runs for the
    headline loop (fig07's vehicle, floor and design; default 100 s, 0.05 s output points), one summary line.
    The ``cli`` part of run_benchmarks.py times this whole process against ``auv-cosim simulate``."""
    import argparse

    from auv_cosim.scenarios import load_scenario

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", nargs="?", default="fig07")
    parser.add_argument("--stop-time", type=float, default=100.0)
    parser.add_argument("--step", type=float, default=0.05)
    args = parser.parse_args(argv)
    _description, values = load_scenario(args.scenario)
    r = run(values["plant"], values["controller"], args.stop_time, args.step)
    print(f"{args.scenario} with python-control: {r['steps']} output steps, input_output_response "
          f"{r['wall_s']:.2f} s, max |altitude error| {r['max_abs_altitude_error']:.4f} m")
    return 0


if __name__ == "__main__":
    import os
    import sys

    for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # as auv-cosim sets them
        os.environ.setdefault(_variable, "1")
    sys.exit(main())
