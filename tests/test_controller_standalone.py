"""controller.fmu alone (output feedback) closes the loop in libcosim around a plant FMU that is not the project's.

The plant is written here with pythonfmu, independently of auv_cosim: the
linear model of Eqs. (15)-(16) for x = (w, q, theta, k) over a floor of
constant slope (f = 0, so x_f stays 0), integrated with its own RK4, with the
matrices' numbers written into its source.  It starts 1 m above the desired
altitude and pitched 0.2 rad away from the floor slope.  The only connections
are plant.altitude_deviation -> controller.altitude_deviation, plant.u ->
controller.u and controller.beta -> plant.beta.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
from fmpy import read_model_description

from auv_cosim.linear_model import linear_model
from auv_cosim.vehicle import VehicleParams

STEP, STOP = 0.05, 60.0
K0, THETA0 = 1.0, -0.2


def _plant_source(A: np.ndarray, B: np.ndarray) -> str:
    a = [[float(v) for v in row] for row in A[:4, :4]]
    b = [float(v) for v in B[:4, 0]]
    return textwrap.dedent(f'''\
        """Linear AUV heave/pitch/altitude model x' = A x + B beta, y = k (Eqs. 15-16, constant floor slope)."""
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
        from pythonfmu.enums import Fmi2Initial

        A = {a!r}
        B = {b!r}


        class LinearFloorPlant(Fmi2Slave):
            description = "linear AUV model over an inclined floor, for testing controllers"

            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.x = [0.0, 0.0, {THETA0!r}, {K0!r}]
                self.beta = 0.0
                self.altitude_deviation = self.x[3]
                self.u = 2.0
                self.register_variable(Real("beta", causality=Fmi2Causality.input,
                                            variability=Fmi2Variability.continuous))
                self.register_variable(Real("altitude_deviation", causality=Fmi2Causality.output,
                                            variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact))
                self.register_variable(Real("u", causality=Fmi2Causality.output,
                                            variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact))

            def rhs(self, x):
                return [sum(A[i][j] * x[j] for j in range(4)) + B[i] * self.beta for i in range(4)]

            def do_step(self, t, h):
                n = max(1, int(round(h / 0.005)))
                dt = h / n
                x = self.x
                for _ in range(n):
                    k1 = self.rhs(x)
                    k2 = self.rhs([x[i] + 0.5 * dt * k1[i] for i in range(4)])
                    k3 = self.rhs([x[i] + 0.5 * dt * k2[i] for i in range(4)])
                    k4 = self.rhs([x[i] + dt * k3[i] for i in range(4)])
                    x = [x[i] + dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
                self.x = x
                self.altitude_deviation = x[3]
                return True
        ''')


@pytest.fixture(scope="module")
def linear_plant_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder

    model = linear_model(VehicleParams(), 2.0)
    src = tmp_path_factory.mktemp("linear_plant_src") / "linear_floor_plant_fmu.py"
    src.write_text(_plant_source(model.A, model.B))
    return FmuBuilder.build_FMU(src, dest=tmp_path_factory.mktemp("linear_plant"))


@pytest.mark.slow
def test_controller_fmu_alone_holds_altitude_over_a_third_party_plant(built_fmus, linear_plant_fmu):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(int(round(STEP * 1e9)))
    plant = execution.add_local_slave(CosimLocalSlave(fmu_path=str(linear_plant_fmu), instance_name="plant"))
    controller = execution.add_local_slave(CosimLocalSlave(fmu_path=str(built_fmus["controller"]),
                                                           instance_name="controller"))
    pv = {v.name: v.valueReference for v in read_model_description(str(linear_plant_fmu)).modelVariables}
    cv = {v.name: v.valueReference for v in read_model_description(str(built_fmus["controller"])).modelVariables}
    assert execution.integer_initial_value(controller, cv["output_feedback"], 1)
    execution.connect_real_variables(plant, pv["altitude_deviation"], controller, cv["altitude_deviation"])
    execution.connect_real_variables(plant, pv["u"], controller, cv["u"])
    execution.connect_real_variables(controller, cv["beta"], plant, pv["beta"])
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    k, beta = [], []
    for _ in range(int(round(STOP / STEP))):
        assert execution.step(), execution.status()
        k.append(observer.last_real_values(plant, [pv["altitude_deviation"]])[0])
        beta.append(observer.last_real_values(controller, [cv["beta"]])[0])
    k, beta = np.array(k), np.array(beta)
    t = STEP * np.arange(1, len(k) + 1)
    assert np.all(np.isfinite(k)) and np.all(np.isfinite(beta))
    # Stable and holding altitude: the 1 m offset and the pitch error decay, the
    # wing settles, and the last 20 s stay within 2 cm of the desired altitude.
    assert np.abs(k).max() < 3.0
    assert np.abs(k[t > 40.0]).max() < 0.02
    assert np.abs(beta[t > 40.0]).max() < 0.01
    assert np.abs(k[t > 50.0]).max() < np.abs(k[(t > 10.0) & (t < 20.0)]).max()


@pytest.mark.parametrize("kind", ["lqg_ltr", "fw_lqg"])
def test_controller_fmu_needs_neither_python_control_nor_matplotlib(built_fmus, kind):
    # A host of controller.fmu needs numpy and scipy only: python-control (which imports
    # matplotlib.pyplot) took 1-1.7 s of every instantiation for two Riccati equations.
    import subprocess
    import sys
    from pathlib import Path

    script = textwrap.dedent(f"""\
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from fmu_helpers import FmuInstance
        controller = FmuInstance({str(built_fmus["controller"])!r}, "controller", {{"kind": {kind!r}}})
        controller.fmu.doStep(0.0, 0.05)
        assert abs(controller.get("beta")[0]) < 1.0
        controller.close()
        print(sorted(name for name in ("control", "matplotlib") if name in sys.modules))
        """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
