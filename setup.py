"""Build of the optional C extension orchestrator._stepper (everything else is in pyproject.toml).

``optional=True``: without a C compiler the install still succeeds and the
master steps the FMUs in Python (orchestrator/master.py, same results).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("orchestrator._stepper", sources=["orchestrator/_stepper.c"], optional=True)])
