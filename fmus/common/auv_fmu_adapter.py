"""FMI 2.0 co-simulation adapter shared by plant.fmu, estimator.fmu and controller.fmu.

Every FMU script defines one subclass of :class:`ComponentSlave` that names its
component (a key of :data:`auv_cosim.parameters.SCHEMAS`), its inputs and
outputs and how one step maps onto the library object.  Everything else, the
parameter registration from the schema, building the component in
``exit_initialization_mode``, validating inputs, the whole-hidden-state
``fmi2GetFMUstate``/``fmi2SetFMUstate`` and status handling, lives here once.

This module is bundled, byte for byte the same, into each FMU as the top-level
module ``auv_fmu_adapter``: when several pythonfmu FMUs load into one Python
process the first imported copy of a module name serves all of them, so a
module name shared by FMUs must carry the very same code (see docs/fmus.md).

Status codes (pythonfmu 0.7.0): ``do_step`` returning False gives fmi2Discard,
a Python exception escaping a callback gives fmi2Fatal and releases the
instance's Python objects.  So no exception is ever allowed out of a callback:
bad values are logged with status fmi2Error (category ``logStatusError``,
visible when the host turns logging on) and the step is refused.  The native
status shim that build_fmus links in front of the pythonfmu library (see
``orchestrator/fmu_build.py``) turns those refusals into fmi2Error through the
local variable :data:`STATUS_VARIABLE`.
"""

from __future__ import annotations

import copy
import json
import math
import pickle
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from auv_cosim.parameters import SCHEMAS, defaults

#: Name of the local Integer variable holding the FMI status the adapter wants
#: reported for the last call (0 ok, 3 error).  It has value reference 0 so the
#: native status shim can read it without parsing the model description.
STATUS_VARIABLE = "fmi_status"
STATUS_OK, STATUS_ERROR = 0, 3

#: DefaultExperiment of every FMU (the project's default run).
DEFAULT_START_TIME, DEFAULT_STOP_TIME, DEFAULT_STEP = 0.0, 100.0, 0.05


def start_values_file(component: str) -> str:
    """Name of the resource file with the default-parameter start values of ``component``."""
    return f"{component}_start_values.json"


class ComponentSlave(Fmi2Slave):
    """Thin FMI adapter around one ``auv_cosim`` component.

    Subclasses set :attr:`component`, :attr:`inputs` and :attr:`outputs` (tuples of
    ``(name, unit, description, default start)``), and implement :meth:`build`,
    :meth:`advance` and :meth:`read_outputs`.
    """

    component = ""
    inputs: tuple = ()
    outputs: tuple = ()

    # -- component-specific hooks ------------------------------------------------
    @classmethod
    def build(cls, parameters: dict):
        """The library object for flat parameter values; raises ``ValueError`` for a bad value."""
        raise NotImplementedError

    def advance(self, step_size: float) -> None:
        """Advance :attr:`model` over ``step_size`` seconds with the current inputs."""
        raise NotImplementedError

    @classmethod
    def read_outputs(cls, model, parameters: dict) -> dict:
        """Output values of ``model``, by name."""
        raise NotImplementedError

    @classmethod
    def start_values(cls) -> dict:
        """Inputs' defaults and the outputs of the component built from default parameters."""
        values = {name: start for name, _u, _d, start in cls.inputs}
        values.update(cls.read_outputs(cls.build(defaults(cls.component)), defaults(cls.component)))
        return values

    # -- FMI callbacks -------------------------------------------------------------
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(
            start_time=DEFAULT_START_TIME, stop_time=DEFAULT_STOP_TIME, step_size=DEFAULT_STEP
        )
        self.parameters = defaults(self.component)
        self.values = self._load_start_values()
        self.model = None
        self.failure: str | None = None
        self.fmi_status = STATUS_OK
        self.register_variable(
            Integer(
                STATUS_VARIABLE,
                causality=Fmi2Causality.local,
                variability=Fmi2Variability.discrete,
                description="FMI status of the last call as the FMU sees it: 0 ok, 3 error (read by the status shim)",
                getter=lambda: self.fmi_status,
                setter=None,
            ),
            nested=False,
        )
        registered = set()
        for name, typ, _default, _unit, description in SCHEMAS[self.component]:
            # A name listed twice in a schema (controller: beta_max is also a
            # vehicle coefficient) is one value in coerce(), so one variable here.
            if name in registered:
                continue
            registered.add(name)
            var_class = {float: Real, int: Integer, str: String}[typ]
            self.register_variable(
                var_class(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    initial=Fmi2Initial.exact,
                    description=description,
                    getter=self._parameter_getter(name),
                    setter=self._parameter_setter(name),
                ),
                nested=False,
            )
        for name, _unit, description, _start in self.inputs:
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous,
                    description=description,
                    getter=self._value_getter(name),
                    setter=self._value_setter(name),
                ),
                nested=False,
            )
        for name, _unit, description, _start in self.outputs:
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.continuous,
                    initial=Fmi2Initial.exact,
                    description=description,
                    getter=self._value_getter(name),
                    setter=None,
                ),
                nested=False,
            )

    def _load_start_values(self) -> dict:
        # The built FMU carries the values in a resource file, so that
        # instantiation does not pay for a design at default parameters.
        path = Path(self.resources or ".") / start_values_file(self.component)
        if path.is_file():
            return json.loads(path.read_text())
        return self.start_values()

    def _parameter_getter(self, name):
        return lambda: self.parameters[name]

    def _parameter_setter(self, name):
        def set_parameter(value):
            self.parameters[name] = value

        return set_parameter

    def _value_getter(self, name):
        return lambda: self.values[name]

    def _value_setter(self, name):
        def set_value(value):
            self.values[name] = value

        return set_value

    def _error(self, message: str) -> None:
        self.fmi_status = STATUS_ERROR
        self.log(message, Fmi2Status.error)

    def exit_initialization_mode(self):
        self.fmi_status = STATUS_OK
        try:
            self.model = self.build(self.parameters)
            self.values.update(self.read_outputs(self.model, self.parameters))
            self.failure = None
        except Exception as exc:  # a bad parameter must never escape as fmi2Fatal
            self.model = None
            self.failure = f"{self.instance_name}: invalid parameter: {exc}"
            self._error(self.failure)

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.fmi_status = STATUS_OK
        if self.model is None:
            self._error(self.failure or f"{self.instance_name}: doStep before a successful initialization")
            return False
        if not (math.isfinite(step_size) and step_size > 0.0):
            self._error(f"{self.instance_name}: communication step {step_size!r} s must be finite and > 0")
            return False
        for name, *_ in self.inputs:
            value = self.values[name]
            if not math.isfinite(value):
                self._error(f"{self.instance_name}: input {name}={value!r} is not a finite number")
                return False
        try:
            self.advance(step_size)
            self.values.update(self.read_outputs(self.model, self.parameters))
        except Exception as exc:  # a library refusal is a refused step, not a dead instance
            self._error(f"{self.instance_name}: step at t={current_time!r} s refused: {exc}")
            return False
        return True

    # -- whole hidden state ------------------------------------------------------------
    def _get_fmu_state(self):
        # pythonfmu's default saves only the registered variables; the
        # component's hidden state (filter covariance, integrators, RNG) is
        # what makes a restore exact.
        return {
            "parameters": dict(self.parameters),
            "values": dict(self.values),
            "failure": self.failure,
            "fmi_status": self.fmi_status,
            "model": None if self.model is None else copy.deepcopy(self.model.get_state()),
        }

    def _set_fmu_state(self, state):
        self.parameters = dict(state["parameters"])
        self.values = dict(state["values"])
        self.failure = state["failure"]
        self.fmi_status = state["fmi_status"]
        if state["model"] is None:
            self.model = None
        else:
            if self.model is None:
                self.model = self.build(self.parameters)
            self.model.set_state(copy.deepcopy(state["model"]))

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return pickle.loads(state)
