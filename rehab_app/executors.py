"""Where a sweep's runs go: a local pool of processes, ``local:N`` (a Dask ``LocalCluster``
of N worker processes on loopback), or ``tcp://HOST:PORT`` (a running Dask scheduler).
Dask is an optional extra (``pip install -e '.[cluster]'``); a worker that dies has its
batches run again by the scheduler."""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from typing import Any

from rehab_app.errors import InvalidInputError


@contextlib.contextmanager
def executor(scheduler: str | None, workers: int | None) -> Iterator[tuple[Any, int, str]]:
    """``(executor, workers, description)`` for a sweep: ``None`` a local pool of
    processes (the engine's), ``local:N`` a Dask LocalCluster, ``tcp://…`` a Dask
    scheduler. The executor is shut down (and a LocalCluster closed) on leaving."""
    from rehab_app.machine import usable_cores

    if scheduler is None:
        from rehab_app.engine.sweep import process_pool

        n = workers or usable_cores()
        if n == 1:
            yield None, 1, "1 process (this one)"
            return
        pool = process_pool(n)
        try:
            yield pool, n, f"{n} local processes"
        finally:
            pool.shutdown(cancel_futures=True)
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InvalidInputError.single(
            "--scheduler", scheduler,
            "Dask's distributed scheduler installed: pip install -e '.[cluster]'") from None
    cluster = None
    if scheduler.startswith("local:"):
        count = scheduler.partition(":")[2]
        if not (count.isdigit() and 1 <= int(count) <= 256):
            raise InvalidInputError.single("--scheduler", scheduler,
                                           "local:N with N workers from 1 to 256")
        cluster = LocalCluster(n_workers=int(count), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
        where = f"a local Dask cluster of {count} worker processes"
    elif re.fullmatch(r"tcp://[\w.\-\[\]:]+:\d+", scheduler):
        client = Client(scheduler, timeout="20s")
        where = f"the Dask scheduler at {scheduler}"
    else:
        raise InvalidInputError.single("--scheduler", scheduler,
                                       "tcp://HOST:PORT or local:N")
    try:
        n = max(1, sum(client.nthreads().values()))
        yield client.get_executor(pure=False), n, f"{where} ({n} worker threads)"
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
