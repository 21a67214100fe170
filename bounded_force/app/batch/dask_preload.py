"""Loaded by Dask into each nanny and worker process of the embedded LocalCluster: the
process dies with its parent (Linux PR_SET_PDEATHSIG), so a killed command leaves none
behind, and it ignores the terminal's SIGINT and SIGHUP (the command handles those)."""

import ctypes
import signal

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def dask_setup(server) -> None:
    die_with_parent()
    for signum in (signal.SIGINT, signal.SIGHUP):
        try:
            signal.signal(signum, signal.SIG_IGN)
        except ValueError:  # not the main thread: the blocked mask it inherited stays
            pass
    from bounded_force.diagrams.arm_plant import quiet_drake_logging  # in the worker, once

    quiet_drake_logging()
