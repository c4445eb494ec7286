"""The system FMU: ``build/system.ssp`` seen as one FMI 2.0 co-simulation FMU.

``auv_system_fmu.py`` is the pythonfmu slave script (bundled at the root of
the FMU's ``resources/``); :mod:`.system_parameters` maps its parameters onto
the three components' parameters, :mod:`.inner_run` steps the project's master
over the FMUs in ``resources/`` one outer communication step at a time.
"""
