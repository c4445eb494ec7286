"""doStep throughput of plant.fmu, estimator.fmu and controller.fmu driven from fmpy, and the FMI call overhead.

For each FMU: steps per second of ``fmi2DoStep`` alone, of one master step
(set the inputs, doStep, get the outputs a master reads), and of the same
component stepped directly in Python (``auv_cosim``), so that the difference
is what the FMI wrapper costs.  Next to them a trivial pythonfmu FMU (one Real
in, one Real out, ``y = u``) gives the cost of one FMI call through pythonfmu:
fmi2SetReal, fmi2GetReal and fmi2DoStep on a slave that does nothing.

    python benchmarks/fmu_throughput.py [--steps 2000] [--calls 20000] [--fmu-dir build/fmus]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from auv_cosim.parameters import make_controller, make_estimator, make_plant  # noqa: E402

STEP = 0.05

TRIVIAL_SOURCE = textwrap.dedent('''\
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
    from pythonfmu.enums import Fmi2Initial


    class TrivialEcho(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = 0.0
            self.y = 0.0
            self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
            self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.exact))

        def do_step(self, t, h):
            self.y = self.u
            return True
    ''')

#: component -> (inputs set each step with their values, outputs read each step)
MASTER_IO = {
    "plant": ({"beta": 0.01, "nu": 5.45}, ("altitude_deviation", "altitude", "u", "w", "q", "theta_c", "theta",
                                            "theta_star", "f", "x_c", "z_c", "floor_z", "altitude_error")),
    "estimator": ({"altitude_deviation": 0.1, "beta": 0.01}, ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat",
                                                              "f_hat")),
    "controller": ({"w_hat": 0.0, "q_hat": 0.0, "theta_hat": 0.0, "k_hat": 0.1, "x_f_hat": 0.0,
                    "altitude_deviation": 0.1, "u": 2.0}, ("beta", "nu")),
}


class Instance:
    def __init__(self, fmu: Path, name: str):
        self.description = read_model_description(str(fmu))
        self.unzip_dir = extract(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.fmu = FMU2Slave(guid=self.description.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzip_dir, ignore_errors=True)


def rate(count: int, seconds: float) -> float:
    return count / seconds if seconds > 0 else float("inf")


def time_fmu(fmu: Path, component: str, steps: int) -> tuple[float, float]:
    """(doStep-only steps/s, master steps/s with the inputs set and outputs read)."""
    inputs, outputs = MASTER_IO[component]
    instance = Instance(fmu, component)
    try:
        do_step = instance.fmu.doStep
        do_step(0.0, STEP)  # the first step computes the sampled filter for this h
        t = STEP
        start = time.perf_counter()
        for _ in range(steps):
            do_step(t, STEP)
            t += STEP
        only_step = time.perf_counter() - start
        in_vrs = [instance.vr[n] for n in inputs]
        in_values = list(inputs.values())
        out_vrs = [instance.vr[n] for n in outputs]
        start = time.perf_counter()
        for _ in range(steps):
            instance.fmu.setReal(in_vrs, in_values)
            do_step(t, STEP)
            instance.fmu.getReal(out_vrs)
            t += STEP
        master = time.perf_counter() - start
    finally:
        instance.close()
    return rate(steps, only_step), rate(steps, master)


def time_library(component: str, steps: int) -> float:
    """Steps/s of the same component stepped directly in Python."""
    inputs, _ = MASTER_IO[component]
    if component == "plant":
        plant = make_plant({})
        step = lambda: plant.step(STEP, inputs["beta"], inputs["nu"])  # noqa: E731
    elif component == "estimator":
        estimator = make_estimator({})
        step = lambda: estimator.step(STEP, inputs["beta"], inputs["altitude_deviation"])  # noqa: E731
    else:
        import numpy as np

        controller = make_controller({})
        x_hat = np.array([0.0, 0.0, 0.0, 0.1, 0.0])
        step = lambda: controller.step(STEP, 2.0, x_hat=x_hat, y=0.1)  # noqa: E731
    step()  # the first step computes the sampled filter for this h
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return rate(steps, time.perf_counter() - start)


def time_trivial(fmu: Path, calls: int) -> dict[str, float]:
    """Microseconds per FMI call on the trivial FMU."""
    instance = Instance(fmu, "trivial")
    u, y = [instance.vr["u"]], [instance.vr["y"]]
    result = {}
    try:
        for name, call in (("fmi2SetReal (1 value)", lambda: instance.fmu.setReal(u, [1.0])),
                           ("fmi2GetReal (1 value)", lambda: instance.fmu.getReal(y)),
                           ("fmi2DoStep", lambda: instance.fmu.doStep(0.0, STEP))):
            start = time.perf_counter()
            for _ in range(calls):
                call()
            result[name] = (time.perf_counter() - start) / calls * 1e6
        start = time.perf_counter()
        for _ in range(calls):
            pass
        result["(empty Python loop)"] = (time.perf_counter() - start) / calls * 1e6
    finally:
        instance.close()
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="doStep calls per measurement (default 2000)")
    parser.add_argument("--calls", type=int, default=20000, help="calls per trivial-FMU measurement (default 20000)")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="directory with plant.fmu, estimator.fmu, controller.fmu (default: build them afresh)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fmu_throughput_") as tmp:
        tmp = Path(tmp)
        if args.fmu_dir is None:
            from orchestrator.fmu_build import build_fmus

            fmus = build_fmus(tmp / "fmus")
        else:
            fmus = {c: args.fmu_dir / f"{c}.fmu" for c in MASTER_IO}
        from pythonfmu.builder import FmuBuilder

        source = tmp / "trivial_echo_fmu.py"
        source.write_text(TRIVIAL_SOURCE)
        trivial = FmuBuilder.build_FMU(source, dest=tmp / "trivial")

        print(f"doStep throughput driven from fmpy, h = {STEP} s, {args.steps} steps each (default parameters)")
        print(f"{'FMU':<12}{'doStep only':>16}{'set+doStep+get':>18}{'library in Python':>20}{'FMI cost/step':>16}")
        for component, fmu in fmus.items():
            only_step, master = time_fmu(fmu, component, args.steps)
            library = time_library(component, args.steps)
            overhead_us = (1.0 / master - 1.0 / library) * 1e6
            print(f"{component:<12}{only_step:>12.0f} /s {master:>14.0f} /s {library:>16.0f} /s {overhead_us:>12.0f} us")
        print(f"\nFMI call cost through pythonfmu (trivial FMU, one Real in and one out), {args.calls} calls each")
        for name, micros in time_trivial(trivial, args.calls).items():
            print(f"  {name:<24}{micros:8.2f} us/call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
