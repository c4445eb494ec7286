"""Flat parameter schemas of the three components and builders from flat values.

The FMUs register exactly these variables, the SSV files set them, and the
in-process reference run builds its components from them, so a parameter name
means the same thing on every simulation path.  A schema entry is
``(name, python type, default, unit, description)``; the FMI type follows the
Python type (float: Real, int: Integer, str: String).
"""

from __future__ import annotations

import math
from dataclasses import fields

from .controller import CONTROLLER_KINDS, Controller, SpeedLoopParams
from .estimation import ESTIMATOR_MODES, EstimatorModelParams, GatingParams, StateEstimator
from .fwlqg import FrequencyWeights
from .linear_model import propeller_moment_bias
from .lqg import DesignParams, lqg_ltr_design
from .nmpc import NmpcParams
from .plant import Plant, PlantConfig
from .vehicle import VehicleParams


def _schema(cls, prefix: str = ""):
    return [
        (prefix + f.name, type(f.default), f.default, f.metadata.get("unit", ""), f.metadata.get("description", ""))
        for f in fields(cls)
    ]


VEHICLE_SCHEMA = _schema(VehicleParams)
PLANT_SCHEMA = VEHICLE_SCHEMA + _schema(PlantConfig)
DESIGN_SCHEMA = _schema(DesignParams)
ESTIMATOR_SCHEMA = (
    [("mode", str, "linear", "", "estimator: " + ", ".join(ESTIMATOR_MODES))] + DESIGN_SCHEMA + VEHICLE_SCHEMA
    + _schema(GatingParams)
    + _schema(EstimatorModelParams)
)
CONTROLLER_SCHEMA = (
    [
        ("kind", str, "lqg_ltr", "", "design: " + ", ".join(CONTROLLER_KINDS)),
        ("output_feedback", int, 0, "1", "1: internal estimator from the measured altitude; 0: state feedback from x_hat"),
        ("estimator_mode", str, "linear", "", "internal estimator in output feedback: " + ", ".join(ESTIMATOR_MODES)),
        ("beta_max", float, math.radians(90.0), "rad", "wing-angle saturation |beta| <= beta_max"),
    ]
    + DESIGN_SCHEMA
    + _schema(SpeedLoopParams)
    + _schema(FrequencyWeights)
    # The controller's beta_max above is its saturation; the vehicle's actuator
    # limit of the same name belongs to the plant only.
    + [entry for entry in VEHICLE_SCHEMA if entry[0] != "beta_max"]
    + _schema(GatingParams)
    # after every earlier entry, so that the earlier ones keep their order (and the FMUs their value references)
    + _schema(EstimatorModelParams)
    + _schema(NmpcParams)
)

#: The FMI 2.0 Integer range (fmi2Integer is a 32-bit int): every path refuses an int parameter outside it.
INTEGER_MIN, INTEGER_MAX = -(2**31), 2**31 - 1

SCHEMAS = {"plant": PLANT_SCHEMA, "estimator": ESTIMATOR_SCHEMA, "controller": CONTROLLER_SCHEMA}


def defaults(component: str) -> dict:
    """Default values of a component's parameters, by name."""
    return {name: default for name, _t, default, _u, _d in SCHEMAS[component]}


def coerce(component: str, values: dict) -> dict:
    """Defaults overlaid with ``values``, each converted to its schema type.

    Raises ``ValueError`` naming an unknown parameter or a value of the wrong type.
    """
    schema = {name: typ for name, typ, *_ in SCHEMAS[component]}
    out = defaults(component)
    for name, value in values.items():
        if name not in schema:
            raise ValueError(f"{component} has no parameter {name!r}")
        typ = schema[name]
        try:
            if typ is int:
                if isinstance(value, str) or float(value) != int(float(value)):
                    raise ValueError
                value = int(value) if isinstance(value, int) else int(float(value))
                if not INTEGER_MIN <= value <= INTEGER_MAX:  # an FMU's fmi2Integer would cut it silently
                    raise ValueError(f"{component} parameter {name}={value!r} is outside the FMI Integer range "
                                     f"[{INTEGER_MIN}, {INTEGER_MAX}]")
            elif typ is float:
                value = float(value)
            else:
                value = str(value)
        except (TypeError, ValueError, OverflowError) as exc:
            if "FMI Integer range" in str(exc):
                raise
            raise ValueError(f"{component} parameter {name}={value!r} is not a valid {typ.__name__}") from None
        out[name] = value
    return out


def _pick(cls, values: dict):
    return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})


def make_plant(values: dict) -> Plant:
    """A :class:`Plant` from flat plant parameters (defaults for the missing ones)."""
    v = coerce("plant", values)
    return Plant(_pick(VehicleParams, v), _pick(PlantConfig, v))


def make_estimator(values: dict) -> StateEstimator:
    """A :class:`StateEstimator` from flat estimator parameters."""
    v = coerce("estimator", values)
    if v["mode"] not in ESTIMATOR_MODES:
        raise ValueError(f"estimator parameter mode={v['mode']!r} is not one of {', '.join(ESTIMATOR_MODES)}")
    vehicle = _pick(VehicleParams, v)
    design_params = _pick(DesignParams, v)
    design = lqg_ltr_design(vehicle, design_params)
    model_vehicle = vehicle.with_scaled_hydrodynamics(design_params.hydro_scale)
    model = _pick(EstimatorModelParams, v)
    model.validate()
    # the propeller's moment at the trim the speed loop holds (the unscaled vehicle's, docs/modelling.md)
    bias = propeller_moment_bias(vehicle, design_params.u0) if model.propeller_moment_model else None
    return StateEstimator(model_vehicle, design.model, design.Q_o, design.R_o, v["mode"], _pick(GatingParams, v),
                          bias)


def make_controller(values: dict) -> Controller:
    """A :class:`Controller` from flat controller parameters."""
    v = coerce("controller", values)
    if v["output_feedback"] not in (0, 1):
        raise ValueError(f"controller parameter output_feedback={v['output_feedback']!r} must be 0 or 1")
    # checked in state feedback too (where the estimator is not built): a misspelt mode is an error either way
    if v["estimator_mode"] not in ESTIMATOR_MODES:
        raise ValueError(f"controller parameter estimator_mode={v['estimator_mode']!r} is not one of "
                         f"{', '.join(ESTIMATOR_MODES)}")
    return Controller(
        _pick(VehicleParams, v),
        _pick(DesignParams, v),
        beta_max=v["beta_max"],
        output_feedback=bool(v["output_feedback"]),
        estimator_mode=v["estimator_mode"],
        kind=v["kind"],
        speed_loop=_pick(SpeedLoopParams, v),
        weights=_pick(FrequencyWeights, v),
        gating=_pick(GatingParams, v),
        nmpc=_pick(NmpcParams, v),
        estimator_model=_pick(EstimatorModelParams, v),
    )
