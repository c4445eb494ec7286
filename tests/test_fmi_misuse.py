"""FMI misuse of every FMI 2.0 FMU of the project: the three pythonfmu FMUs and the three native ones.

What a careless or hostile host does, and what FMI 2.0 asks in return (tests/test_native_fmi_misuse.py
checks the native controller's FMI 3.0 build as well): Error (or NULL from instantiation) with a logged
message, status Error and category logStatusError, whose text names the problem; never Fatal, nothing
crashes, and after fmi2Reset a fresh run gives the library's outputs again (make_plant, make_estimator,
make_controller: 0 difference for the pythonfmu FMUs, which run that very code, 1e-12 for the native).

Misuse: unknown value references; the wrong type's setter or getter; setting an output; a fixed
parameter in Step Mode; doStep before initialisation, after terminate, in the Error state;
exitInitializationMode without enter; a time jump; NaN inputs; bad step sizes; a wrong GUID and Model
Exchange instantiation; garbage, truncated, corrupted and foreign bytes to fmi2DeSerializeFMUstate, and
a pickled payload that would run code (it must not run); a state pointer of another instance.
Declared and true: outputs are initial="calculated" and follow the parameters in Initialization Mode;
each output declares its (empty) dependencies.  FMU states restore bit for bit, also serialised, also
another instance's with other parameters.
"""

from __future__ import annotations

import math
import pickle
import re
import struct
import zipfile
import zlib
from ctypes import byref
from xml.etree import ElementTree

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

from auv_cosim.parameters import make_controller, make_estimator, make_plant
from native_helpers import FMI_ERROR, CheckedCalls

H, RUN_STEPS = 0.05, 30


# ---- the three components: a short run with varying inputs, and the library's outputs for it ---------------

def _plant_inputs(k):
    return {"beta": 0.05 * math.sin(0.2 * k), "nu": 5.4 + 0.1 * math.cos(0.1 * k)}


def _estimator_inputs(k):
    return {"altitude_deviation": math.exp(-0.05 * k) * math.cos(0.2 * k), "beta": 0.02 * math.sin(0.3 * k),
            "altitude_valid": 1.0}


def _controller_inputs(k):
    return {"altitude_deviation": math.exp(-0.05 * k) * math.cos(0.2 * k), "u": 2.0 + 0.01 * math.sin(0.1 * k),
            "altitude_valid": 1.0}


def _plant_reference(parameters, steps, sizes):
    plant = make_plant(parameters)
    rows = []
    for k in range(steps):
        i = _plant_inputs(k)
        plant.step(sizes[k], i["beta"], i["nu"])
        rows.append((plant.altitude, plant.u, plant.w, plant.q, plant.theta))
    return rows


def _estimator_reference(parameters, steps, sizes):
    estimator = make_estimator(parameters)
    rows = []
    for k in range(steps):
        i = _estimator_inputs(k)
        rows.append(tuple(estimator.step(sizes[k], i["beta"], i["altitude_deviation"], True).tolist()))
    return rows


def _controller_reference(parameters, steps, sizes):
    controller = make_controller(parameters)
    rows = []
    for k in range(steps):
        i = _controller_inputs(k)
        controller.step(sizes[k], i["u"], y=i["altitude_deviation"])
        rows.append((controller.beta, controller.nu, controller.beta_unsaturated))
    return rows


COMPONENTS = {
    # inputs(k), compared outputs, parameters of a run, the library's outputs, another parameter set
    "plant": (_plant_inputs, ("altitude", "u", "w", "q", "theta"), {}, _plant_reference,
              {"altitude_offset": 2.0, "slope": 0.3}),
    "estimator": (_estimator_inputs, ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat"), {"mode": "full_ekf"},
                  _estimator_reference, {"mode": "full_ekf", "R_c": 3.0}),
    "controller": (_controller_inputs, ("beta", "nu", "beta_unsaturated"), {"output_feedback": 1},
                   _controller_reference, {"output_feedback": 1, "R_c": 3.0, "estimator_mode": "full_ekf"}),
}
TOLERANCE = {"pythonfmu": 0.0, "native": 1e-12}


#: instance name -> messages list; fmpy's addLoggerProxy keeps one Python logger per process (the one
#: registered last), so every instance gets the same callback, which routes by instance name
_MESSAGES: dict = {}
_NAMES = iter(range(10**9))


def _route(_env, name, status, category, message):
    _MESSAGES.setdefault(name.decode(), []).append((status, category.decode(), message.decode()))


_LOGGER = fmi2CallbackLoggerTYPE(_route)


class Instance(CheckedCalls):
    """One FMI 2.0 co-simulation instance through fmpy, with the messages it logged."""

    def __init__(self, path, unzip_dir, guid=None, name="probe"):
        name = f"{name}-{next(_NAMES)}"  # unique: messages are routed by instance name
        self.description = read_model_description(str(path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.vr = {name: v.valueReference for name, v in self.variables.items()}
        self.messages: list[tuple[int, str, str]] = _MESSAGES.setdefault(name, [])
        self.guid = guid or self.description.guid
        self.slave = FMU2Slave(guid=self.guid, unzipDirectory=unzip_dir, instanceName=name,
                               modelIdentifier=self.description.coSimulation.modelIdentifier)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = _LOGGER
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self.callbacks))
        self.instantiated = False

    def instantiate(self):
        self.slave.instantiate(callbacks=self.callbacks, loggingOn=True)
        self.instantiated = True
        return self

    def enter(self):
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()

    def set_parameters(self, parameters):
        for name, value in parameters.items():
            v = self.variables[name]
            if v.type == "String":
                self.slave.setString([v.valueReference], [value])
            elif v.type == "Integer":
                self.slave.setInteger([v.valueReference], [int(value)])
            else:
                self.slave.setReal([v.valueReference], [float(value)])

    def start(self, parameters):
        self.enter()
        self.set_parameters(parameters)
        self.slave.exitInitializationMode()

    def run(self, component, steps, first=0, t=0.0, sizes=None):
        inputs, outputs = COMPONENTS[component][0], COMPONENTS[component][1]
        rows = []
        for i in range(steps):
            values = inputs(first + i)
            self.slave.setReal([self.vr[n] for n in values], list(values.values()))
            h = sizes[i] if sizes else H
            self.slave.doStep(t, h)
            t += h
            rows.append(tuple(self.slave.getReal([self.vr[n] for n in outputs])))
        return rows

    def free(self):
        if self.instantiated:
            self.slave.freeInstance()
            self.instantiated = False


def _worst(got, expected) -> float:
    return max(max(abs(a - b) for a, b in zip(g, e)) for g, e in zip(got, expected))


def check_fresh_run(fmu: Instance, component: str, build: str, parameters=None) -> None:
    """reset, then a whole run from the start: the library's outputs."""
    assert fmu.status(fmu.slave.reset) == 0, fmu.messages[-3:]
    parameters = COMPONENTS[component][2] if parameters is None else parameters
    fmu.start(parameters)
    got = fmu.run(component, RUN_STEPS)
    expected = COMPONENTS[component][3](parameters, RUN_STEPS, [H] * RUN_STEPS)
    assert _worst(got, expected) <= TOLERANCE[build]


# ---- fixtures -------------------------------------------------------------------------------------------

CASES = [(build, component) for build in ("pythonfmu", "native") for component in COMPONENTS]


@pytest.fixture(scope="module")
def unzipped(built_fmus, native_fmus, tmp_path_factory):
    """{(build, component): (fmu path, unzip directory)}."""
    out = {}
    for build, component in CASES:
        path = built_fmus[component] if build == "pythonfmu" else native_fmus.get(component)
        if path is not None:
            out[(build, component)] = (path, extract(str(path), str(tmp_path_factory.mktemp(f"{build}_{component}"))))
    return out


@pytest.fixture(params=CASES, ids=[f"{b}-{c}" for b, c in CASES])
def case(request, unzipped):
    if request.param not in unzipped:
        pytest.skip(f"no {request.param[0]} {request.param[1]}.fmu")
    return request.param


@pytest.fixture
def make(unzipped, case):
    """make(guid=None, instantiate=True, name=...) -> Instance of this case's FMU; freed at the end."""
    made = []

    def factory(guid=None, instantiate=True, name="probe"):
        fmu = Instance(*unzipped[case], guid=guid, name=name)
        made.append(fmu)
        return fmu.instantiate() if instantiate else fmu

    yield factory
    for fmu in made:
        fmu.free()


@pytest.fixture
def stepping(make, case):
    fmu = make()
    fmu.start(COMPONENTS[case[1]][2])
    fmu.run(case[1], 1)
    return fmu


def _first(fmu, type_, causality):
    return next(v for v in fmu.description.modelVariables if v.type == type_ and v.causality == causality)


# ---- misuse: variables ------------------------------------------------------------------------------------

def test_unknown_value_reference(stepping, case):
    fmu = stepping
    fmu.refused(fmu.slave.getReal, [99999], pattern=r"fmi2GetReal: unknown value reference 99999")
    check_fresh_run(fmu, *case[::-1])
    fmu.refused(fmu.slave.setReal, [12345], [1.0], pattern=r"fmi2SetReal: unknown value reference 12345")
    check_fresh_run(fmu, *case[::-1])


def test_wrong_type_setter_and_getter(stepping, case):
    fmu = stepping
    real, integer = _first(fmu, "Real", "parameter"), _first(fmu, "Integer", "parameter")
    fmu.refused(fmu.slave.setInteger, [real.valueReference], [3],
                pattern=rf"fmi2SetInteger: variable {real.name} \(value reference {real.valueReference}\) is of type "
                        r"Real")
    check_fresh_run(fmu, *case[::-1])
    fmu.refused(fmu.slave.getString, [integer.valueReference],
                pattern=rf"fmi2GetString: variable {integer.name} \(value reference {integer.valueReference}\) is of "
                        r"type Integer")
    check_fresh_run(fmu, *case[::-1])


def test_setting_an_output(stepping, case):
    fmu = stepping
    output = COMPONENTS[case[1]][1][0]
    fmu.refused(fmu.slave.setReal, [fmu.vr[output]], [0.1],
                pattern=rf"variable {output} is an output and cannot be set")
    check_fresh_run(fmu, *case[::-1])


def test_setting_a_fixed_parameter_in_step_mode(stepping, case):
    fmu = stepping
    real = _first(fmu, "Real", "parameter")
    before = fmu.slave.getReal([real.valueReference])
    fmu.refused(fmu.slave.setReal, [real.valueReference], [before[0] * 2 + 1],
                pattern=rf"fixed parameter {real.name} cannot be set in state Step Mode")
    assert fmu.slave.getReal([real.valueReference]) == before  # unchanged, and getters answer after the Error
    check_fresh_run(fmu, *case[::-1])


# ---- misuse: calls out of sequence --------------------------------------------------------------------------

def test_do_step_before_exit_initialization_mode(make, case):
    fmu = make()
    fmu.refused(fmu.slave.doStep, 0.0, H, pattern=r"fmi2DoStep may not be called in state Instantiated")
    check_fresh_run(fmu, *case[::-1])
    fmu.slave.reset()
    fmu.enter()
    fmu.refused(fmu.slave.doStep, 0.0, H, pattern=r"fmi2DoStep may not be called in state Initialization Mode")
    check_fresh_run(fmu, *case[::-1])


def test_do_step_after_terminate_and_exit_without_enter(make, stepping, case):
    fmu = stepping
    fmu.slave.terminate()
    fmu.refused(fmu.slave.doStep, H, H, pattern=r"fmi2DoStep may not be called in state Terminated")
    check_fresh_run(fmu, *case[::-1])
    other = make(name="other")
    other.refused(other.slave.exitInitializationMode,
                  pattern=r"fmi2ExitInitializationMode may not be called in state Instantiated")
    check_fresh_run(other, *case[::-1])


def test_after_an_error_the_instance_refuses_to_step_until_reset(stepping, case):
    fmu = stepping
    fmu.refused(fmu.slave.getReal, [99999], pattern=r"unknown value reference")
    fmu.refused(fmu.slave.doStep, H, H, pattern=r"fmi2DoStep may not be called in state Error")
    check_fresh_run(fmu, *case[::-1])


def test_time_jump_and_bad_steps(stepping, case):
    fmu = stepping
    fmu.refused(fmu.slave.doStep, 1.0, H, pattern=r"fmi2DoStep: communication point 1 s is not the FMU's time 0\.05")
    check_fresh_run(fmu, *case[::-1])
    for h, shown in ((math.nan, "-?nan"), (0.0, "0"), (-H, r"-0\.05\d*")):
        t = RUN_STEPS * H  # where the fresh run before ended
        fmu.refused(fmu.slave.doStep, t, h, pattern=rf"fmi2DoStep: communication step {shown} s must be finite and > 0")
        check_fresh_run(fmu, *case[::-1])


def test_non_finite_input(stepping, case):
    fmu = stepping
    name = next(iter(COMPONENTS[case[1]][0](0)))
    fmu.slave.setReal([fmu.vr[name]], [math.nan])  # setting is allowed; stepping with it is not
    fmu.refused(fmu.slave.doStep, H, H, pattern=rf"input {name}=-?nan is not a finite number")
    check_fresh_run(fmu, *case[::-1])


# ---- misuse: instantiation -------------------------------------------------------------------------------

def test_wrong_guid_and_model_exchange_give_null_with_a_message(make, case):
    fmu = make(guid="{00000000-0000-0000-0000-000000000000}", instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate()
    assert fmu.messages and fmu.messages[-1][0] == FMI_ERROR, fmu.messages
    assert re.search(r"fmi2Instantiate: GUID \{0+-0+-0+-0+-0+\} is not this FMU's", fmu.messages[-1][2])
    me = make(instantiate=False)
    component = me.slave.fmi2Instantiate(me.slave.instanceName.encode(), 0, me.guid.encode(), b"file:///nonexistent",
                                         byref(me.callbacks), 0, 0)
    assert not component
    assert re.search(r"fmi2Instantiate: \w+ is a co-simulation FMU only \(fmuType 0 refused\)", me.messages[-1][2])
    check_fresh_run(make(), *case[::-1])  # the right GUID still instantiates


# ---- misuse: FMU states ----------------------------------------------------------------------------------

def test_deserialize_garbage_wrong_size_corrupt_and_foreign_bytes(stepping, case, unzipped):
    fmu = stepping
    state = fmu.slave.getFMUState()
    data = bytes(fmu.slave.serializeFMUState(state))
    fmu.slave.freeFMUState(state)
    size = len(data)
    cases = [
        (b"\xab" * size, r"not a serialised state of this FMU \(bad magic or byte order\)"),
        (data[:-1], rf"{size - 1} bytes given"),
        (data + b"\0" * 8, rf"{size + 8} bytes given"),
        (b"", r"0 bytes given"),
        (data[:96] + b"\xff" * (size - 96), r"corrupt state"),
    ]
    for blob, pattern in cases:
        fmu.refused(fmu.slave.deserializeFMUState, blob, pattern=pattern)
        check_fresh_run(fmu, *case[::-1])
    # another component's state, and the other build's
    for other in ({"plant": "estimator", "estimator": "controller", "controller": "plant"}[case[1]],):
        donor = Instance(*unzipped[(case[0], other)], name="donor").instantiate()
        try:
            donor.start(COMPONENTS[other][2])
            foreign = bytes(donor.slave.serializeFMUState(donor.slave.getFMUState()))
        finally:
            donor.free()
        fmu.refused(fmu.slave.deserializeFMUState, foreign, pattern=r"(?i)(another FMU|of this FMU)")
        check_fresh_run(fmu, *case[::-1])


def test_a_pickled_state_is_never_unpickled(stepping, case, tmp_path):
    if case[0] != "pythonfmu":
        pytest.skip("the native FMUs never had pickle")
    fmu = stepping
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    payload = pickle.dumps({"model": Evil()}, protocol=pickle.HIGHEST_PROTOCOL)
    guid = fmu.guid.encode()
    for blob in (payload,  # the old format: bare pickle bytes
                 struct.pack("<8sIIQ48sIid", b"AUVPYST\x00", 1, 0x01020304, 88 + len(payload), guid,
                             zlib.crc32(payload), 3, H) + payload):  # a valid header around a pickle
        fmu.refused(fmu.slave.deserializeFMUState, blob, pattern=r"(?i)state")
        assert not marker.exists(), "the host's bytes ran code in the FMU"
        check_fresh_run(fmu, *case[::-1])


def test_state_of_another_instance_is_refused(make, case):
    a, b = make(name="a"), make(name="b")
    for fmu in (a, b):
        fmu.start(COMPONENTS[case[1]][2])
    state = a.slave.getFMUState()
    b.refused(b.slave.setFMUState, state, pattern=r"fmi2SetFMUstate: not a state of this instance")
    a.slave.freeFMUState(state)
    check_fresh_run(b, *case[::-1])


M_STEPS = [H * (1.0 + 0.2 * math.sin(0.7 * i)) for i in range(20)]


def test_state_restore_repeats_the_steps_bit_for_bit_also_serialised(make, case):
    component = case[1]
    fmu = make()
    fmu.start(COMPONENTS[component][2])
    fmu.run(component, 10)
    t = 10 * H
    state = fmu.slave.getFMUState()
    first = fmu.run(component, len(M_STEPS), first=10, t=t, sizes=M_STEPS)
    fmu.slave.setFMUState(state)
    assert fmu.run(component, len(M_STEPS), first=10, t=t, sizes=M_STEPS) == first
    data = bytes(fmu.slave.serializeFMUState(state))
    restored = fmu.slave.deserializeFMUState(data)
    assert bytes(fmu.slave.serializeFMUState(restored)) == data
    fmu.slave.setFMUState(restored)
    assert fmu.run(component, len(M_STEPS), first=10, t=t, sizes=M_STEPS) == first
    expected = COMPONENTS[component][3](COMPONENTS[component][2], 10 + len(M_STEPS), [H] * 10 + M_STEPS)[10:]
    assert _worst(first, expected) <= TOLERANCE[case[0]]
    fmu.slave.freeFMUState(state)
    fmu.slave.freeFMUState(restored)


def test_state_of_an_instance_with_other_parameters_restores_them(make, case):
    component = case[1]
    theirs = COMPONENTS[component][4]
    donor = make(name="donor")
    donor.start(theirs)
    donor.run(component, 10)
    data = bytes(donor.slave.serializeFMUState(donor.slave.getFMUState()))
    continued = donor.run(component, len(M_STEPS), first=10, t=10 * H, sizes=M_STEPS)
    fmu = make(name="receiver")
    fmu.start(COMPONENTS[component][2])
    fmu.run(component, 10)
    fmu.slave.setFMUState(fmu.slave.deserializeFMUState(data))
    got = fmu.run(component, len(M_STEPS), first=10, t=10 * H, sizes=M_STEPS)
    assert got == continued  # the donor's behaviour, bit for bit
    expected = COMPONENTS[component][3](theirs, 10 + len(M_STEPS), [H] * 10 + M_STEPS)[10:]
    assert _worst(got, expected) <= TOLERANCE[case[0]]


# ---- declared and true: outputs ---------------------------------------------------------------------------

def test_outputs_are_calculated_from_the_parameters_and_declare_their_dependencies(make, case, unzipped):
    component = case[1]
    fmu = make()
    outputs = [v for v in fmu.description.modelVariables if v.causality == "output"]
    assert outputs and all(v.initial == "calculated" and v.start is None for v in outputs)
    assert {u.variable.name for u in fmu.description.initialUnknowns} == {v.name for v in outputs}
    with zipfile.ZipFile(unzipped[case][0]) as archive:  # fmpy reads a missing dependencies as an empty one
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    declared = [u.get("dependencies") for u in root.findall("ModelStructure/Outputs/Unknown")]
    assert declared == [""] * len(outputs)  # no direct feedthrough: outputs change in doStep only
    parameters = COMPONENTS[component][4]
    fmu.enter()
    fmu.set_parameters(parameters)
    names = [v.name for v in outputs]
    got = fmu.slave.getReal([fmu.vr[n] for n in names])
    library = {"plant": make_plant, "estimator": make_estimator, "controller": make_controller}[component](parameters)
    expected = {"plant": lambda p: {"altitude": p.altitude, "u": p.u, "theta": p.theta},
                "estimator": lambda e: dict(zip(("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat"), e.x_hat)),
                "controller": lambda c: {"beta": c.beta, "nu": c.nu}}[component](library)
    for name, value in expected.items():
        assert got[names.index(name)] == pytest.approx(value, rel=0, abs=TOLERANCE[case[0]] + 1e-15), name
    fmu.slave.exitInitializationMode()
    assert fmu.slave.getReal([fmu.vr[n] for n in names]) == got  # the outputs initialisation ends with


# ---- two builds of one FMU in one process ---------------------------------------------------------------

def test_two_builds_of_controller_fmu_in_one_process_each_run_their_own_code(built_fmus, tmp_path, monkeypatch):
    """pythonfmu imports the script (and it the adapter) by module name once per process: the module names
    carry a digest of the build's code, so a second, different controller.fmu runs its own code."""
    import orchestrator.fmu_build as fmu_build

    source = fmu_build.FMU_SCRIPTS["controller"].read_text()
    other_script = tmp_path / "src" / "auv_controller_fmu.py"
    other_script.parent.mkdir()
    other_script.write_text(source + """

_outputs_of = AuvController.outputs_of.__func__


def _shifted(cls, controller):  # another build: nu one higher
    values = _outputs_of(cls, controller)
    return (values[0], values[1] + 1.0) + tuple(values[2:])


AuvController.outputs_of = classmethod(_shifted)
""")
    monkeypatch.setitem(fmu_build.FMU_SCRIPTS, "controller", other_script)
    other = fmu_build.build_fmu("controller", tmp_path / "other")
    names = {}
    for label, path in (("this", built_fmus["controller"]), ("other", other)):
        with zipfile.ZipFile(path) as archive:
            names[label] = archive.read("resources/slavemodule.txt").decode().strip()
    assert names["this"] != names["other"] and names["this"].startswith("auv_controller_fmu_")
    first = Instance(built_fmus["controller"], extract(str(built_fmus["controller"]), str(tmp_path / "a")),
                     name="first").instantiate()
    second = Instance(other, extract(str(other), str(tmp_path / "b")), name="second").instantiate()
    try:
        for fmu in (first, second):
            fmu.start(COMPONENTS["controller"][2])
        a, b = first.run("controller", 5), second.run("controller", 5)
    finally:
        first.free()
        second.free()
    assert [row[1] + 1.0 for row in a] == [row[1] for row in b]  # the second build's own nu
    assert [row[0] for row in a] == [row[0] for row in b]
