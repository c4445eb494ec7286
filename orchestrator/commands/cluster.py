"""``auv-cosim cluster``: a local Dask cluster for sweeps, kept up until Ctrl-C.

Example::

    auv-cosim cluster --workers 2                 # prints the scheduler's address, e.g. tcp://127.0.0.1:40123
    auv-cosim sweep --scheduler tcp://127.0.0.1:40123 --scenario fig07 --monte-carlo 16 ...

A sweep with ``--workers N`` starts and stops its own cluster, and every
fresh process pays the imports, the first loading of the FMUs and Dask's
start (1.5 s of a 16-run sweep on 2 cores, docs/benchmarks.md); a cluster
kept up pays them once, so each later sweep costs its runs and the
command's own start.
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

from ..errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("cluster", help="local Dask cluster for sweeps (--scheduler), kept up until Ctrl-C",
                              description=__doc__.split("\n")[0])
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--host", default="127.0.0.1", help="scheduler host (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=0, help="scheduler port (default: a free one)")
    p.add_argument("--ssp", type=Path, default=None,
                   help="warm the workers up with this system.ssp (default build/system.ssp, if it exists)")
    p.add_argument("--worker-start", choices=("fork", "spawn", "forkserver"), default=None,
                   help="how the workers start (default: fork on Linux, after this process has loaded the FMUs)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import sweep

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be >= 1")
    if not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: must be in 0..65535 (0: a free port)")
    ssp = args.ssp or sweep.DEFAULT_SSP
    if args.ssp is not None and not Path(ssp).is_file():
        raise UserError(f"--ssp {ssp}: no such file")
    warm = None
    if Path(ssp).is_file():
        warm = sweep.make_specs("fig07", [{}], 0.05, 0.05, monolithic=False, ssp_path=ssp)[0]
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    with sweep.local_cluster(args.workers, args.worker_start, warm, host=args.host,
                             scheduler_port=args.port) as cluster:
        if warm is not None:
            from distributed import Client

            with Client(cluster) as client:
                client.run(sweep.warm_up, warm)  # spawned workers load the FMUs now, not in the first sweep
        workers = len(cluster.scheduler_info["workers"])
        sys.stdout.write(f"scheduler {cluster.scheduler_address} ({workers} workers"
                         f"{', warmed up with ' + str(ssp) if warm is not None else ''}); "
                         f"use: auv-cosim sweep --scheduler {cluster.scheduler_address} ...; Ctrl-C stops it\n")
        sys.stdout.flush()
        while not stop.wait(1.0):
            pass
    sys.stdout.write("cluster stopped\n")
    return 0
