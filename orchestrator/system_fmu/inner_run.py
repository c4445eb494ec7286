"""The inner co-simulation of the system FMU, advanced one outer step at a time.

The system FMU's ``do_step(t, H)`` runs ``H / h`` communication steps of the
project's Gauss-Seidel master (``h`` = parameter ``step_size``) over the three
FMUs in its own ``resources/``.  This is a thin session over the master's own
pieces (:mod:`orchestrator.master`): the SSD reader, the scenario and
start-value resolution, :class:`~orchestrator.master.FmuSystem` and its
``step``; only the outer loop lives in the FMU, which calls :meth:`InnerRun.step`.
"""

from __future__ import annotations

import shutil
import tempfile

from auv_cosim.signals import SIGNAL_NAMES


def check_with_library(values: dict) -> None:
    """Build each component's library object from its values once, so a bad value fails here, by name.

    The component FMUs refuse the same values, but only at their first step and
    with the message in their log; building :func:`auv_cosim.parameters.make_plant`
    (and the estimator, controller) first turns it into an initialisation error
    that names the parameter.
    """
    from auv_cosim.parameters import make_controller, make_estimator, make_plant
    from orchestrator.errors import UserError

    for component, make in (("plant", make_plant), ("estimator", make_estimator), ("controller", make_controller)):
        if component in values:
            try:
                make(values[component])
            except (ValueError, TypeError, ArithmeticError) as exc:
                raise UserError(f"{component}: invalid parameter: {exc}") from None


class InnerRun:
    """The SSP's FMUs instantiated and initialised by the master, stepped on request.

    Parameters
    ----------
    ssp_dir : str
        Directory holding ``SystemStructure.ssd`` and the ``resources/`` it names.
    scenario : str or None
        Scenario SSV in ``resources/`` applied instead of the SSD's bindings (None: the bindings).
    start_values : {"<component>.<parameter>": value}
        Overrides, applied last.
    step_size : float
        Communication step h (s); time is counted in whole steps, t_k = k h from 0.

    Raises
    ------
    orchestrator.errors.UserError
        One line naming the bad scenario, parameter or value, or the FMU that refused.
    """

    def __init__(self, ssp_dir: str, scenario, start_values: dict, step_size: float):
        from orchestrator.master import FmuSystem, parameter_list, typed_values
        from orchestrator.ssp_files import read_ssd, scenarios_in

        self.step_size = float(step_size)
        self.steps_done = 0
        self._workdir = tempfile.mkdtemp(prefix="auv_system_inner_")
        self.fmus = None
        try:
            system = read_ssd(ssp_dir)
            scenarios = scenarios_in(system) if scenario is not None else {}
            self.scenario, params = parameter_list(system, scenarios, scenario, start_values)
            self.fmus = FmuSystem(system, self._workdir)
            values = typed_values(params, self.fmus.parameter_types())
            check_with_library(values)
            self.fmus.instantiate(values, None)
        except BaseException:
            self.close()
            raise

    @property
    def time(self) -> float:
        """Time of the last communication point (s), from the integer step count."""
        return self.steps_done * self.step_size

    def step(self) -> None:
        """One communication step of the master's Gauss-Seidel loop (:meth:`FmuSystem.step`)."""
        t = self.time
        try:
            self.fmus.step(t, self.step_size)
        except Exception as exc:  # noqa: BLE001 - the master turns it into one line naming the FMU
            raise self.fmus.failure(exc, t) from None
        self.steps_done += 1

    def signals(self) -> dict:
        """The recorded signals (:data:`auv_cosim.closed_loop.SIGNALS`) at the last communication point."""
        return dict(zip(SIGNAL_NAMES, self.fmus.row(self.time)[1:]))

    def close(self) -> None:
        """Terminate and free the FMUs; remove the extracted copies."""
        if self.fmus is not None:
            self.fmus.free()
            self.fmus = None
        shutil.rmtree(self._workdir, ignore_errors=True)
