"""``auv-cosim report``: run the paper's scenario matrix and write ``build/report/``.

Examples::

    auv-cosim report                         # whole matrix, reference loop, 2 workers
    auv-cosim report --only fig03 fig07      # a subset
    auv-cosim report --cosim                 # through the FMU co-simulation master
    auv-cosim report --regenerate-references # rewrite tests/reference/*_ref.{csv,opt}
"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    from .. import report

    p = subparsers.add_parser("report", help="run the scenario matrix, check the paper's claims, write build/report/",
                              description=__doc__.split("\n")[0], epilog=__doc__.split("\n", 1)[1],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    report.add_arguments(p)
    p.set_defaults(func=report.run_from_args)
