"""FMI misuse of the real native controller FMUs, FMI 2.0 and FMI 3.0, through fmpy (FMU2Slave, FMU3Slave).

Every misuse must give Error (or NULL from instantiation) together with a logged message, status Error
and category logStatusError, whose text names the problem; nothing may crash.  After the Error,
fmi2Reset / fmi3Reset makes the instance usable again: a fresh run (output_feedback = 1, 50 steps of
0.05 s with the inputs y_k = exp(-0.05 k) cos(0.2 k), u_k = 2 + 0.01 sin(0.1 k)) gives the library's
outputs (make_controller, within 1e-12).

Misuse: unknown value reference; the wrong type's setter or getter (setInteger on a Real, getString on
an Integer); setting an output; setting a fixed parameter in Step Mode; calls out of sequence (doStep in
Instantiated and in Initialization Mode, doStep after terminate, exitInitializationMode without enter,
doStep once the instance is in the Error state); a time jump in doStep; NaN and Inf inputs; a NaN, zero
or negative step; a String longer than the capacity; garbage bytes, a wrong size, a corrupt payload and
another build's state to DeSerializeFMUstate; a wrong GUID / instantiation token and Model Exchange
instantiation (NULL, with the message).  Bad parameters (R_c = -1, kind = "bogus", estimator_mode = "x",
output_feedback = 2, u0 = 0) give Error at exitInitializationMode, the message naming the parameter.

FMU state: get a state after N steps, step M more, set the state, step the same M again: the same
outputs bit for bit (LQG/LTR with the linear and the full EKF, FW-LQG; the M steps of varying length);
serialise / deserialise round trip: the same bytes and the same steps; a state serialised by an instance
with other parameters restores those parameters and their behaviour in another instance (the library's
outputs for those parameters); more than 8 states held at once is an Error, freeing one makes room.
"""

from __future__ import annotations

import math
import re
from ctypes import byref

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback
from fmpy.logging import addLoggerProxy

from auv_cosim.parameters import make_controller
from native_helpers import FMI_ERROR, CheckedCalls

STEP, RUN_STEPS = 0.05, 50
TOLERANCE = 1e-12
MAX_STATES = 8
VERSIONS = (2, 3)


def inputs(k: int) -> tuple[float, float]:
    return math.exp(-0.05 * k) * math.cos(0.2 * k), 2.0 + 0.01 * math.sin(0.1 * k)


_REFERENCE = {}


def reference(parameters: dict, steps: int = RUN_STEPS, step_sizes=None) -> list[tuple[float, float]]:
    """(beta, nu) of make_controller(parameters) after each step, with the inputs above."""
    key = (tuple(sorted(parameters.items())), steps, tuple(step_sizes or ()))
    if key not in _REFERENCE:
        controller = make_controller(parameters)
        rows = []
        for k in range(steps):
            y, u = inputs(k)
            rows.append(controller.step(step_sizes[k] if step_sizes else STEP, u, y=y))
        _REFERENCE[key] = rows
    return _REFERENCE[key]


class Native(CheckedCalls):
    """One instance of a native controller FMU (FMI 2.0 or 3.0) through fmpy, with the messages it logged.

    The type-generic names (set_real, get_int, ...) call the version's functions; ``status(...)``
    returns a call's fmiStatus instead of raising.
    """

    def __init__(self, fmu, unzip_dir: str, version: int, guid: str | None = None, name: str = "controller"):
        self.description = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.version = version
        self.messages: list[tuple[int, str, str]] = []
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.guid = guid or self.description.guid
        self.slave = cls(guid=self.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=name)
        if version == 2:
            def log2(_env, _name, status, category, message):
                self.messages.append((status, category.decode(), message.decode()))

            self.callbacks = fmi2CallbackFunctions()
            self.callbacks.logger = fmi2CallbackLoggerTYPE(log2)
            self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(self.callbacks))  # formats the variadic message in C
        else:
            def log3(_env, status, category, message):
                self.messages.append((status, category.decode(), message.decode()))

            self.log3 = log3
        self.instantiated = False

    # ---- life cycle ----------------------------------------------------------------------------------
    def instantiate(self):
        if self.version == 2:
            self.slave.instantiate(callbacks=self.callbacks)
        else:
            self.slave.instantiate(logMessage=self.log3)
        self.instantiated = True
        return self

    def enter(self):
        if self.version == 2:
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
        else:
            self.slave.enterInitializationMode(startTime=0.0)

    def set_parameters(self, parameters: dict):
        for name, value in parameters.items():
            if isinstance(value, str):
                self.slave.setString([self.vr[name]], [value])
            elif isinstance(value, int):
                self.set_int([name], [value])
            else:
                self.set_real([name], [value])

    def start(self, parameters: dict):
        """Instantiated (or just reset) -> Step Mode at t = 0 with the parameters."""
        self.enter()
        self.set_parameters(parameters)
        self.slave.exitInitializationMode()

    def run(self, steps: int, first: int = 0, t: float = 0.0, step_sizes=None) -> list[tuple[float, float, float]]:
        """(beta, nu, beta_unsaturated) after each of `steps` steps from step index `first` at time t."""
        rows = []
        for i in range(steps):
            k = first + i
            h = step_sizes[i] if step_sizes else STEP
            self.set_real(["altitude_deviation", "u"], list(inputs(k)))
            self.slave.doStep(t, h)
            t += h
            rows.append(tuple(self.get_real(["beta", "nu", "beta_unsaturated"])))
        return rows

    def free(self):
        if self.instantiated:
            self.slave.freeInstance()
            self.instantiated = False

    # ---- variables -----------------------------------------------------------------------------------
    def _vrs(self, names):
        return [self.vr[n] if isinstance(n, str) else n for n in names]

    def set_real(self, names, values):
        (self.slave.setReal if self.version == 2 else self.slave.setFloat64)(self._vrs(names), values)

    def get_real(self, names):
        return (self.slave.getReal if self.version == 2 else self.slave.getFloat64)(self._vrs(names))

    def set_int(self, names, values):
        (self.slave.setInteger if self.version == 2 else self.slave.setInt32)(self._vrs(names), values)

    def get_int(self, names):
        return (self.slave.getInteger if self.version == 2 else self.slave.getInt32)(self._vrs(names))

    def get_string(self, names):
        values = self.slave.getString(self._vrs(names))  # FMU2Slave: bytes, FMU3Slave: str
        return [v.decode() if isinstance(v, bytes) else v for v in values]

    def set_string(self, names, values):
        self.slave.setString(self._vrs(names), values)

    def do_step(self, t, h):
        self.slave.doStep(t, h)

    # ---- FMU state -----------------------------------------------------------------------------------
    def get_state(self):
        return self.slave.getFMUState()

    def set_state(self, state):
        self.slave.setFMUState(state)

    def free_state(self, state):
        self.slave.freeFMUState(state)

    def serialize(self, state) -> bytes:
        return self.slave.serializeFMUState(state)

    def deserialize(self, data: bytes):
        return self.slave.deserializeFMUState(data)

    # ---- checking ------------------------------------------------------------------------------------
    def fn(self, fmi2_name: str, fmi3_name: str) -> str:
        return fmi2_name if self.version == 2 else fmi3_name


def check_fresh_run(fmu: Native, parameters=None) -> None:
    """reset, then a whole run from the start: the library's outputs."""
    assert fmu.status(fmu.slave.reset) == 0
    parameters = parameters or {"output_feedback": 1}
    fmu.start(parameters)
    got = fmu.run(RUN_STEPS)
    expected = reference(parameters)
    worst = max(max(abs(g[0] - e[0]), abs(g[1] - e[1])) for g, e in zip(got, expected))
    assert worst <= TOLERANCE, f"after the reset the run is {worst:.3g} off the library"


# ---- fixtures ------------------------------------------------------------------------------------------

FMU_KEYS = {2: "controller", 3: "controller_fmi3"}


@pytest.fixture(scope="module")
def unzipped(native_fmus, tmp_path_factory):
    """{FMI version: (fmu path, unzip dir)}."""
    out = {}
    for version, key in FMU_KEYS.items():
        path = native_fmus[key]
        out[version] = (path, extract(str(path), str(tmp_path_factory.mktemp(f"native_fmi{version}"))))
    return out


@pytest.fixture(params=VERSIONS, ids=lambda v: f"fmi{v}")
def version(request):
    return request.param


@pytest.fixture
def make(unzipped, version):
    """make(guid=None, instantiate=True) -> Native of this test's FMI version; freed at the end."""
    made = []

    def factory(guid=None, instantiate=True, name="controller"):
        path, unzip_dir = unzipped[version]
        fmu = Native(path, unzip_dir, version, guid=guid, name=name)
        made.append(fmu)
        return fmu.instantiate() if instantiate else fmu

    yield factory
    for fmu in made:
        fmu.free()


@pytest.fixture
def stepping(make):
    """An instance in Step Mode (output_feedback = 1) after one step."""
    fmu = make()
    fmu.start({"output_feedback": 1})
    fmu.run(1)
    return fmu


# ---- misuse: variables ----------------------------------------------------------------------------------

def test_unknown_value_reference(stepping):
    fmu = stepping
    fmu.refused(fmu.get_real, [999], pattern=r"Get(Real|Float64): unknown value reference 999")
    check_fresh_run(fmu)
    fmu.refused(fmu.set_real, [12345], [1.0], pattern=r"Set(Real|Float64): unknown value reference 12345")
    check_fresh_run(fmu)


def test_wrong_type_setter_and_getter(stepping):
    fmu = stepping
    real = fmu.fn("Real", "Float64")
    integer = fmu.fn("Integer", "Int32")
    fmu.refused(fmu.set_int, ["R_c"], [3],
                pattern=rf"{fmu.fn('fmi2SetInteger', 'fmi3SetInt32')}: variable R_c \(value reference "
                        rf"{fmu.vr['R_c']}\) is of type {real}")
    check_fresh_run(fmu)
    fmu.refused(fmu.get_string, ["output_feedback"],
                pattern=rf"fmi{fmu.version}GetString: variable output_feedback \(value reference "
                        rf"{fmu.vr['output_feedback']}\) is of type {integer}")
    check_fresh_run(fmu)


def test_setting_an_output(stepping):
    fmu = stepping
    fmu.refused(fmu.set_real, ["beta"], [0.1], pattern=r"variable beta is an output and cannot be set")
    check_fresh_run(fmu)


def test_setting_a_fixed_parameter_in_step_mode(stepping):
    fmu = stepping
    fmu.refused(fmu.set_real, ["R_c"], [3.0], pattern=r"fixed parameter R_c cannot be set in state Step Mode")
    assert fmu.get_real(["R_c"]) == [30.0]  # unchanged (and the getters still answer after the Error)
    check_fresh_run(fmu)


def test_string_longer_than_the_capacity(make):
    fmu = make()
    fmu.enter()
    assert fmu.status(fmu.set_string, ["kind"], ["k" * 63]) == 0  # the longest that fits
    assert fmu.get_string(["kind"]) == ["k" * 63]
    fmu.refused(fmu.set_string, ["kind"], ["lqg_ltr" + "x" * 93],
                pattern=r"value of kind is 100 characters long; at most 63 are allowed")
    check_fresh_run(fmu)


# ---- misuse: calls out of sequence --------------------------------------------------------------------

def test_do_step_before_exit_initialization_mode(make):
    fmu = make()
    do_step = fmu.fn("fmi2DoStep", "fmi3DoStep")
    fmu.refused(fmu.do_step, 0.0, STEP, pattern=rf"{do_step} may not be called in state Instantiated")
    check_fresh_run(fmu)
    fmu.slave.reset()
    fmu.enter()
    fmu.refused(fmu.do_step, 0.0, STEP, pattern=rf"{do_step} may not be called in state Initialization Mode")
    check_fresh_run(fmu)


def test_do_step_after_terminate(stepping):
    fmu = stepping
    fmu.slave.terminate()
    fmu.refused(fmu.do_step, STEP, STEP,
                pattern=rf"{fmu.fn('fmi2DoStep', 'fmi3DoStep')} may not be called in state Terminated")
    check_fresh_run(fmu)


def test_exit_initialization_mode_without_enter(make):
    fmu = make()
    fmu.refused(fmu.slave.exitInitializationMode,
                pattern=rf"fmi{fmu.version}ExitInitializationMode may not be called in state Instantiated")
    check_fresh_run(fmu)


def test_after_an_error_the_instance_refuses_to_step_until_reset(stepping):
    fmu = stepping
    fmu.refused(fmu.set_real, ["beta"], [0.1], pattern=r"beta is an output")
    fmu.refused(fmu.do_step, STEP, STEP, pattern=r"DoStep may not be called in state Error")
    check_fresh_run(fmu)


# ---- misuse: doStep arguments and inputs --------------------------------------------------------------

def test_time_jump_in_do_step(stepping):
    fmu = stepping
    fmu.refused(fmu.do_step, 1.0, STEP,
                pattern=r"DoStep: communication point 1 s is not the FMU's time 0\.05\d* s")
    check_fresh_run(fmu)


@pytest.mark.parametrize("name, value, shown", [("altitude_deviation", math.nan, "-?nan"), ("u", math.inf, "inf"),
                                                ("altitude_deviation", -math.inf, "-inf")])
def test_non_finite_input(stepping, name, value, shown):
    fmu = stepping
    fmu.set_real([name], [value])  # setting is allowed; stepping with it is not
    fmu.refused(fmu.do_step, STEP, STEP, pattern=rf"input {name}={shown} is not a finite number")
    check_fresh_run(fmu)


@pytest.mark.parametrize("h", [math.nan, 0.0, -STEP], ids=["nan", "zero", "negative"])
def test_bad_step_size(stepping, h):
    fmu = stepping
    shown = {0.0: "0", -STEP: r"-0\.05\d*"}.get(h, "-?nan")
    fmu.refused(fmu.do_step, STEP, h, pattern=rf"DoStep: communication step {shown} s must be finite and > 0")
    check_fresh_run(fmu)


# ---- misuse: instantiation ------------------------------------------------------------------------------

def test_wrong_guid_or_token_gives_null(make):
    fmu = make(guid="{00000000-0000-0000-0000-000000000000}", instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate()
    assert fmu.messages and fmu.messages[-1][0] == FMI_ERROR, fmu.messages
    pattern = (r"GUID \{0+-0+-0+-0+-0+\} is not this FMU's" if fmu.version == 2
               else r"the instantiationToken is not this binary's")
    assert re.search(pattern, fmu.messages[-1][2]), fmu.messages[-1]
    good = make()  # the right one still instantiates
    check_fresh_run(good)


def test_model_exchange_instantiation_gives_null(make):
    fmu = make(instantiate=False)
    s = fmu.slave
    if fmu.version == 2:
        component = s.fmi2Instantiate(b"me", 0, fmu.guid.encode(), b"file:///nonexistent", byref(fmu.callbacks),
                                      0, 0)
        pattern = r"fmi2Instantiate: auv_controller is a co-simulation FMU only \(fmuType 0 refused\)"
    else:
        callback = fmi3LogMessageCallback(fmu.log3)
        component = s.fmi3InstantiateModelExchange(b"me", fmu.guid.encode(), b"/nonexistent/", False, False, None,
                                                   callback)
        pattern = r"fmi3InstantiateModelExchange: co-simulation only"
    assert not component
    assert fmu.messages and fmu.messages[-1][0] == FMI_ERROR and re.search(pattern, fmu.messages[-1][2]), fmu.messages


# ---- misuse: deserialisation ------------------------------------------------------------------------------

def test_deserialize_garbage_wrong_size_corrupt_payload(stepping):
    fmu = stepping
    state = fmu.get_state()
    data = fmu.serialize(state)
    fmu.free_state(state)
    size = len(data)
    cases = [
        (b"\xab" * size, r"not a serialised state of this FMU \(bad magic or byte order\)"),
        (data[:-1], rf"{size - 1} bytes given, a state of this FMU is {size} bytes"),
        (data + b"\0" * 8, rf"{size + 8} bytes given, a state of this FMU is {size} bytes"),
        (b"", rf"0 bytes given, a state of this FMU is {size} bytes"),
        (data[:96] + b"\xff" * (size - 96), r"corrupt state \(the hidden state fails its checks\)"),
        (data[:80] + b"\x00" * 8 + data[88:], None),  # time 0 is fine: accepted
        (data[:80] + bytes.fromhex("000000000000f87f") + data[88:], r"corrupt state \(time nan"),
    ]
    for blob, pattern in cases:
        if pattern is None:
            restored = fmu.deserialize(blob)
            fmu.free_state(restored)
            continue
        fmu.refused(fmu.deserialize, blob, pattern=pattern)
        check_fresh_run(fmu)
    assert fmu.status(fmu.get_state) == 0  # the pool did not lose a copy to the refusals (8 remain)


def test_deserialize_the_other_fmi_versions_state(unzipped, version, make):
    other = 5 - version
    path, unzip_dir = unzipped[other]
    donor = Native(path, unzip_dir, other, name="donor").instantiate()
    try:
        donor.start({"output_feedback": 1})
        donor.run(3)
        data = donor.serialize(donor.get_state())
    finally:
        donor.free()
    fmu = make()
    fmu.refused(fmu.deserialize, data, pattern=r"(?i)deserializeFMUState: the state is of another FMU \(token \{")
    check_fresh_run(fmu)


# ---- bad parameters ------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, value, pattern", [
    ("R_c", -1.0, r"R_c=-1 must be a finite number > 0"),
    ("kind", "bogus", r"kind 'bogus' is not one of lqg_ltr, fw_lqg"),
    # the native text says "estimator mode 'x'" where make_controller says "estimator_mode='x'"
    ("estimator_mode", "x", r"estimator[ _]mode\W+x\W+is not one of linear, paper_ekf, full_ekf"),
    ("output_feedback", 2, r"output_feedback=2 must be 0 or 1"),
    ("u0", 0.0, r"u0=0 must be a finite number > 0"),
])
def test_bad_parameter_is_refused_at_exit_initialization_mode(make, name, value, pattern):
    fmu = make()
    fmu.enter()
    fmu.set_parameters({name: value})  # accepted while initialising: the design checks it
    fmu.refused(fmu.slave.exitInitializationMode, pattern=r"invalid parameter: .*" + pattern)
    with pytest.raises(ValueError):  # the library refuses it too
        make_controller({"output_feedback": 1, name: value})
    check_fresh_run(fmu)


# ---- FMU state ----------------------------------------------------------------------------------------

STATE_CASES = {
    "lqg_ltr linear": {"output_feedback": 1},
    "lqg_ltr full_ekf": {"output_feedback": 1, "estimator_mode": "full_ekf"},
    "fw_lqg": {"output_feedback": 1, "kind": "fw_lqg"},
}
N_BEFORE, M_AFTER = 40, 30
#: the M steps after the state: of varying length (new filter designs, then cached ones)
M_STEPS = [STEP * (1.0 + 0.2 * math.sin(0.7 * i)) for i in range(M_AFTER)]


@pytest.mark.parametrize("case", list(STATE_CASES))
def test_state_restore_repeats_the_steps_bit_for_bit(make, case):
    fmu = make()
    fmu.start(STATE_CASES[case])
    fmu.run(N_BEFORE)
    t = N_BEFORE * STEP
    state = fmu.get_state()
    first = fmu.run(M_AFTER, first=N_BEFORE, t=t, step_sizes=M_STEPS)
    fmu.set_state(state)
    again = fmu.run(M_AFTER, first=N_BEFORE, t=t, step_sizes=M_STEPS)
    assert again == first  # bit for bit
    # serialise / deserialise: the same bytes back, and the same steps from the restored copy
    data = fmu.serialize(state)
    restored = fmu.deserialize(data)
    assert fmu.serialize(restored) == data
    fmu.set_state(restored)
    assert fmu.run(M_AFTER, first=N_BEFORE, t=t, step_sizes=M_STEPS) == first
    # and the whole is the library's
    expected = reference(STATE_CASES[case], N_BEFORE + M_AFTER, [STEP] * N_BEFORE + M_STEPS)[N_BEFORE:]
    worst = max(max(abs(g[0] - e[0]), abs(g[1] - e[1])) for g, e in zip(first, expected))
    assert worst <= TOLERANCE, f"{case}: {worst:.3g} off the library"
    fmu.free_state(state)
    fmu.free_state(restored)


def test_state_of_an_instance_with_other_parameters_restores_them(make):
    theirs = {"output_feedback": 1, "R_c": 3.0, "estimator_mode": "full_ekf"}
    donor = make(name="donor")
    donor.start(theirs)
    donor.run(N_BEFORE)
    data = donor.serialize(donor.get_state())
    t = N_BEFORE * STEP
    donor_continued = donor.run(M_AFTER, first=N_BEFORE, t=t, step_sizes=M_STEPS)

    fmu = make(name="receiver")
    fmu.start({"output_feedback": 1})  # the defaults: R_c = 30, linear estimator
    own = fmu.run(N_BEFORE)  # its filter cache holds its own design for STEP
    state = fmu.deserialize(data)
    fmu.set_state(state)
    assert fmu.get_real(["R_c"]) == [3.0]
    assert fmu.get_string(["estimator_mode"]) == ["full_ekf"]
    got = fmu.run(M_AFTER, first=N_BEFORE, t=t, step_sizes=M_STEPS)
    assert got == donor_continued  # bit for bit: the donor's behaviour, not the receiver's
    assert own[-1] != got[0]
    expected = reference(theirs, N_BEFORE + M_AFTER, [STEP] * N_BEFORE + M_STEPS)[N_BEFORE:]
    worst = max(max(abs(g[0] - e[0]), abs(g[1] - e[1])) for g, e in zip(got, expected))
    assert worst <= TOLERANCE


def test_more_than_8_states_is_an_error_and_freeing_one_makes_room(make):
    fmu = make()
    fmu.start({"output_feedback": 1})
    fmu.run(2)
    states = [fmu.get_state() for _ in range(MAX_STATES)]
    data = fmu.serialize(states[0])
    fmu.refused(fmu.get_state, pattern=rf"all {MAX_STATES} FMU state copies are in use; free one first")
    fmu.refused(fmu.deserialize, data, pattern=rf"all {MAX_STATES} FMU state copies are in use; free one first")
    fmu.free_state(states.pop())  # allowed in the Error state
    fmu.set_state(states[0])  # back to Step Mode at t = 2 h
    extra = fmu.get_state()  # the freed slot
    fmu.refused(fmu.get_state, pattern=rf"all {MAX_STATES} FMU state copies are in use")
    fmu.free_state(extra)
    restored = fmu.deserialize(data)  # deserialising takes the slot as well
    fmu.set_state(restored)
    got = fmu.run(3, first=2, t=2 * STEP)
    expected = reference({"output_feedback": 1}, 5)[2:]
    assert max(max(abs(g[0] - e[0]), abs(g[1] - e[1])) for g, e in zip(got, expected)) <= TOLERANCE
    for state in states + [restored]:
        fmu.free_state(state)
    # held states survive a reset (model_reset_instance keeps the pool); a fresh run is the library's
    check_fresh_run(fmu)
