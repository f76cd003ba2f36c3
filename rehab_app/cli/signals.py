"""Signals during a run: Ctrl-C while the engine loads is deferred; SIGINT, SIGTERM and
SIGHUP while it runs stop it like Stop (safe stop, record finished)."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

SIGNAL_REASONS: dict[int, str] = {
    signal.SIGINT: "interrupted (Ctrl-C)",
    signal.SIGTERM: "terminated (SIGTERM)",
    **({signal.SIGHUP: "hung up (SIGHUP)"} if hasattr(signal, "SIGHUP") else {}),
}
"""Signals that end a run like Stop (safe stop, record finished), with the reason."""


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Ctrl-C while the engine loads is acted on when it has loaded (a KeyboardInterrupt
    raised inside the compiler's callbacks would be swallowed there, and the run go on)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started ignoring it: it stays so
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


@contextlib.contextmanager
def signals_stop(runner) -> Iterator[list[int]]:
    """While running, SIGINT, SIGTERM and SIGHUP stop ``runner`` (its safe stop, then the
    record is finished); a repeated signal changes nothing. Yields the signals received.
    A signal the tool was started with ignored stays ignored (``nohup``: SIGHUP; a
    background job: SIGINT)."""
    received: list[int] = []

    def handler(signum, frame) -> None:
        if not received:
            runner.stop(SIGNAL_REASONS[signum], source="signal")
        received.append(signum)

    previous = {s: signal.signal(s, handler) for s in SIGNAL_REASONS
                if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield received
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
