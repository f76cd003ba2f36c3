"""Where a sweep's runs go: a local pool of processes, ``local:N`` (a Dask ``LocalCluster``
of N worker processes on loopback), or ``tcp://HOST:PORT`` (a running Dask scheduler).
Dask is an optional extra (``pip install -e '.[cluster]'``); a worker that dies has its
batches run again by the scheduler. A scheduler's address is checked before any run: its
form, that its host resolves and that a Dask scheduler answers there, each within
:data:`CONNECT_TIMEOUT_S` (one line naming ``--scheduler`` otherwise)."""

from __future__ import annotations

import contextlib
import re
import socket
import threading
from collections.abc import Callable, Iterator
from typing import Any

from rehab_app.errors import InvalidInputError
from rehab_app.files import printable

CONNECT_TIMEOUT_S = 5.0
"""How long finding the scheduler's host and hearing from the scheduler may take, each."""
SCHEDULER_RE = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,252})):"
                          r"(\d{1,5})", re.ASCII)
"""``tcp://HOST:PORT``: a host name, an IPv4 address or an IPv6 address in brackets."""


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
        if not (count.isascii() and count.isdigit() and 1 <= int(count) <= 256):
            raise InvalidInputError.single("--scheduler", scheduler,
                                           "local:N with N workers from 1 to 256")
        cluster = LocalCluster(n_workers=int(count), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
        where = f"a local Dask cluster of {count} worker processes"
    else:
        client = _scheduler_client(scheduler, Client)
        where = f"the Dask scheduler at {scheduler}"
    try:
        n = max(1, sum(client.nthreads().values()))
        yield client.get_executor(pure=False), n, f"{where} ({n} worker threads)"
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _scheduler_client(address: str, client_type: Callable[..., Any]) -> Any:
    """A Dask client of the scheduler at ``address`` (``tcp://HOST:PORT``), or one
    :class:`InvalidInputError` naming ``--scheduler``: a malformed address, a host that
    does not resolve, no answer, or a peer that does not speak Dask's protocol."""
    def refused(why: str) -> InvalidInputError:
        return InvalidInputError.single("--scheduler", address, why)

    match = SCHEDULER_RE.fullmatch(address)
    if match is None or not 1 <= int(match[2]) <= 65535:
        raise refused("tcp://HOST:PORT (a port from 1 to 65535) or local:N")
    host, port = match[1].strip("[]"), int(match[2])
    found: list[BaseException | None] = []

    def resolve() -> None:
        try:
            socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
            found.append(None)
        except (OSError, UnicodeError) as exc:
            found.append(exc)

    resolver = threading.Thread(target=resolve, daemon=True, name="resolve scheduler")
    resolver.start()
    resolver.join(CONNECT_TIMEOUT_S)
    if not found:
        raise refused(f"a host that resolves: {host} did not within {CONNECT_TIMEOUT_S:g} s")
    if found[0] is not None:
        raise refused(f"a host that resolves: {host} does not ({_why(found[0])})")
    try:
        return client_type(address, timeout=f"{CONNECT_TIMEOUT_S:g}s")
    except OSError as exc:
        raise refused(f"a running Dask scheduler: none answered ({_why(exc)})") from None
    except Exception as exc:  # what a peer speaking something else makes the client raise
        raise refused("a running Dask scheduler: what answers there does not speak Dask's "
                      f"protocol ({type(exc).__name__}: {_why(exc)})") from None


def _why(exc: BaseException) -> str:
    text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return printable(str(text))[:120]
