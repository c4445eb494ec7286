"""Parameters of the system FMU and how they map onto the component parameters.

The system FMU exposes

* ``scenario`` (String): the name of an SSV parameter set in ``resources/``;
* short *aliases* for the parameters one changes most often (:data:`ALIASES`);
  an alias sets every component parameter it lists, so the estimator's and the
  controller's design parameters stay equal (``u0`` sets ``plant.u0``,
  ``estimator.u0`` and ``controller.u0``);
* every component parameter under its SSV name ``<component>.<parameter>``
  (the entries of :data:`auv_cosim.parameters.SCHEMAS`), so a new schema entry
  appears in the system FMU without editing it;
* ``step_size`` (s), the inner master's communication step.

Precedence, lowest first: the FMUs' defaults (the schema), the scenario's SSV
values, aliases, qualified names.  Only values set explicitly through FMI
override the scenario; the master (:func:`orchestrator.master.parameter_list`)
applies them as start values.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from auv_cosim.parameters import SCHEMAS
from auv_cosim.scenarios import COMPONENTS

#: Alias -> the component parameters it sets (``<component>.<parameter>``).
ALIASES = {
    "u0": ("plant.u0", "estimator.u0", "controller.u0"),
    "R_c": ("estimator.R_c", "controller.R_c"),
    "R_o": ("estimator.R_o", "controller.R_o"),
    "A_d": ("estimator.A_d", "controller.A_d"),
    "G_d": ("estimator.G_d", "controller.G_d"),
    "hydro_scale": ("estimator.hydro_scale", "controller.hydro_scale"),
    "beta_max": ("controller.beta_max",),
    "controller_kind": ("controller.kind",),
    "estimator_mode": ("estimator.mode", "controller.estimator_mode"),
    "y_d": ("plant.y_d",),
    "altitude_offset": ("plant.altitude_offset",),
    "theta_c0": ("plant.theta_c0",),
    "noise_std": ("plant.noise_std",),
    "seed": ("plant.seed",),
    "seabed_kind": ("plant.seabed_kind",),
}

DEFAULT_SCENARIO = "fig07"
DEFAULT_STEP_SIZE = 0.05  # s, the project's default communication step


@dataclass(frozen=True)
class SystemParameter:
    """One parameter of the system FMU: name, Python type, default, unit, description."""

    name: str
    type: type
    default: object
    unit: str
    description: str


@functools.lru_cache(maxsize=None)
def _schema_entry(qualified: str):
    component, _, name = qualified.partition(".")
    for entry in SCHEMAS[component]:
        if entry[0] == name:
            return entry
    raise KeyError(qualified)


@functools.lru_cache(maxsize=1)
def system_parameters() -> tuple[SystemParameter, ...]:
    """All parameters of the system FMU, in declaration order (no duplicate names)."""
    out = [
        SystemParameter("scenario", str, DEFAULT_SCENARIO, "",
                        "scenario: name of an SSV parameter set in resources/ (e.g. fig07, fig08)"),
        SystemParameter("step_size", float, DEFAULT_STEP_SIZE, "s",
                        "communication step of the inner master; each outer step is a whole number of these"),
    ]
    for alias, targets in ALIASES.items():
        _name, typ, default, unit, description = _schema_entry(targets[0])
        out.append(SystemParameter(alias, typ, default, unit,
                                   f"{description} (sets {', '.join(targets)}; default: the scenario's value)"))
    seen = {p.name for p in out}
    for component in COMPONENTS:
        for name, typ, default, unit, description in SCHEMAS[component]:
            qualified = f"{component}.{name}"
            if qualified in seen:  # a schema may list a name twice (shared sub-schemas)
                continue
            seen.add(qualified)
            out.append(SystemParameter(qualified, typ, default, unit,
                                       f"{description} (default: the scenario's value)"))
    return tuple(out)


def start_values(overrides: dict) -> dict:
    """The master's start values ``{"<component>.<parameter>": value}`` from explicitly set system parameters.

    Aliases expand to every component parameter they list; qualified names
    pass through and win over an alias setting the same parameter.  Other
    names (``scenario``, ``step_size``) are not component parameters and are left out.
    """
    out = {}
    for alias, targets in ALIASES.items():
        if alias in overrides:
            out.update({target: overrides[alias] for target in targets})
    out.update({name: value for name, value in overrides.items() if "." in name})
    return out


def effective_value(name: str, scenario_values: dict, overrides: dict):
    """The value a system parameter has for a run, as ``fmi2Get*`` reports it.

    ``scenario_values`` is ``{"plant": {...}, "estimator": {...}, "controller": {...}}``
    (:func:`auv_cosim.scenarios.read_ssv`); for an alias the value of its first target.
    """
    if name in overrides:
        return overrides[name]
    qualified = ALIASES.get(name, (name,))[0]
    value = start_values(overrides).get(qualified)
    if value is not None:
        return value
    component, _, pname = qualified.partition(".")
    if pname in scenario_values.get(component, {}):
        return scenario_values[component][pname]
    return _schema_entry(qualified)[2]
