"""The distributed engine of sweeps and `reproduce`: Dask distributed.

By default an embedded LocalCluster on loopback: one single-threaded worker process per
core (at most one per task), HTTP endpoints on free loopback ports, workers that die with this process
(bounded_force.app.dask_preload). With a scheduler address, an existing Dask cluster.
"""

from __future__ import annotations

import contextlib
import logging
import os

MAX_SCHEDULER_ADDRESS = 200


def check_scheduler(address: str | None) -> str | None:
    if address is None:
        return None
    if not isinstance(address, str) or not address.strip() or len(address) > MAX_SCHEDULER_ADDRESS \
            or any(c.isspace() for c in address):
        raise ValueError(f"--scheduler must be an address like tcp://HOST:8786, got {address!r}")
    return address


def local_workers(workers: int | None, tasks: int) -> int:
    """At most one per CPU and per task; 0 or less is refused."""
    cpus = os.cpu_count() or 1
    if workers is None:
        return max(1, min(cpus, tasks))
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers must be a whole number >= 1, got {workers!r}")
    return max(1, min(workers, cpus, tasks))


@contextlib.contextmanager
def open_client(*, workers: int | None = None, tasks: int = 1, scheduler: str | None = None,
                client=None):
    """Yields a distributed.Client: `client` itself when given, one connected to
    `scheduler`, or one of an embedded LocalCluster that is closed on exit."""
    if client is not None:
        yield client
        return
    import dask
    from distributed import Client, LocalCluster

    dask.config.set({"distributed.worker.daemon": True,
                     "distributed.scheduler.work-stealing": False,
                     "distributed.admin.tick.limit": "10s"})
    for name in ("distributed", "distributed.nanny", "distributed.worker", "distributed.scheduler",
                 "distributed.core", "distributed.comm", "distributed.batched"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    if scheduler is not None:
        try:
            remote = Client(check_scheduler(scheduler), timeout="10s")
        except OSError as err:
            raise ValueError(f"--scheduler {scheduler}: cannot connect: {err}") from None
        with remote:
            yield remote
        return
    n = local_workers(workers, tasks)
    # multiprocessing's resource tracker (a child process) warns about the workers'
    # semaphores when an interrupted command exits at once; they are freed all the same.
    quiet = "ignore:resource_tracker:UserWarning"
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, [os.environ.get("PYTHONWARNINGS"), quiet]))
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", worker_dashboard_address="127.0.0.1:0",
                      preload=["bounded_force.app.dask_preload"], silence_logs=logging.CRITICAL) as cluster:
        with Client(cluster) as local:
            yield local


def map_unordered(client, function, items: list):
    """Yields (index, result) as each task finishes; on any exception (Ctrl-C, SIGTERM)
    the remaining tasks are cancelled."""
    from distributed import as_completed

    futures = client.map(function, items, pure=False)
    index = {future.key: i for i, future in enumerate(futures)}
    try:
        for future in as_completed(futures):
            yield index[future.key], future.result()
    finally:
        client.cancel([f for f in futures if not f.done()])
