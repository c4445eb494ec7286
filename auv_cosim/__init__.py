"""AUV bottom following: the vehicle, floors, altimeter, designs and estimators (the physics library).

The Python API that runs the closed loop lives in :mod:`orchestrator.api` and
is importable from here, loaded only when first used (the FMUs bundle this
package without the orchestrator)::

    from auv_cosim import simulate
    run = simulate("fig07", u0=3)
    run.to_pandas()
"""

#: The API's names, loaded from orchestrator.api on first access.
_API = ("simulate", "list_scenarios", "parameter_table")


def __getattr__(name):
    if name in _API:
        from orchestrator import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
