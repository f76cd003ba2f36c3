"""Live-loop benchmark: how far simulated time falls behind wall time while a session is
streamed to 0, 1, 3… connected clients.

For each client count, the therapist dashboard (:class:`rehab_app.dashboard.Dashboard`)
is started in this process on a free port with the speed benchmark's session loaded
(its run recorded into a temporary folder, as a live session is). The clients connect
first — raw websocket clients in their own process (:mod:`rehab_app.bench.ws_clients`),
or headless Chromium tabs rendering the page (:mod:`rehab_app.bench.browser_clients`),
counted only once the dashboard's viser server has registered them — then the session
is started as the Start button starts it (``dashboard.state.start()``: in its own
process) and runs paced to the wall clock for ``--live-seconds``; the session is a
little longer than that and is stopped when the window is over. The figures are

- the pacer's lag after each wake-up, over the whole session
  (:meth:`rehab_app.timing.Pacer.lag_stats`: p50/p99/max);
- the lag the session reports every 0.05 s, sampled every 0.1 s: its p99 and its drift,
  the sustained change in ms per minute (:func:`lag_drift_ms_per_min`).

A headless Chromium tab renders the 3D view in software: about a core of its own on
this kind of machine, competing with the session for the CPU.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import pathlib
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from rehab_app.bench.common import markdown_table
from rehab_app.bench.workload import speed_session
from rehab_app.protocols import Session

LAG_P99_TARGET_MS = 2.0
LAG_MAX_TARGET_MS = 20.0
DRIFT_LIMIT_MS = 1.0
"""Drift target: the lag's trend, extrapolated over 10 minutes, stays within this."""
TARGET_CLIENTS = 3
SAMPLE_EVERY_S = 0.1
CONNECT_TIMEOUT_S = 30.0
SESSION_MARGIN_S = 5.0
"""The session lasts this much longer than the window, so every window ends the same way."""


class LiveServer(Protocol):
    """What the live benchmark needs from a server."""

    kind: str  # what is measured, for the report
    url: str  # websocket URL of the server

    def connected_clients(self) -> int:
        """Clients the server counts as connected."""

    def start_session(self):  # -> LiveSession
        """Start the server's session live (paced, in its own process)."""

    def close(self) -> None:
        """Stop the session if it still runs, and the server."""


class DashboardServer:
    """The therapist dashboard (:class:`rehab_app.dashboard.Dashboard`) on a free port,
    with ``session`` loaded and recorded into ``folder`` as a live session would be.

    Args:
        session: The session to run (loaded into the dashboard's form).
        folder: Empty folder for the dashboard's session files and run records.
    """

    kind = "rehab_app dashboard"

    def __init__(self, session: Session, folder: pathlib.Path) -> None:
        from rehab_app.dashboard import Dashboard
        from rehab_app.dashboard.desk import DEMO
        from rehab_app.dashboard.server import TICK_HZ

        (folder / "sessions").mkdir(parents=True, exist_ok=True)
        self.dashboard = Dashboard(host="127.0.0.1", port=0, sessions_dir=folder / "sessions",
                                   runs_dir=folder / "runs", session=session,
                                   data_dir=folder / "clinic", patient=DEMO)
        self.kind = f"rehab_app dashboard (UI tick {TICK_HZ:g} Hz, session recorded)"
        self.url = self.dashboard.link.replace("http://", "ws://")
        self._closed = threading.Event()

    def connected_clients(self) -> int:
        return len(self.dashboard.server.get_clients())

    def start_session(self):
        # The benchmark watches as a screen of its own (no websocket is opened: the client
        # count is unchanged) that operates and sends a page's heartbeat: the clients
        # connected before it send none, and the dashboard's watchdog would stop the
        # session after 5 s without an operator screen alive.
        state = self.dashboard.state
        state.connect(BENCH_SCREEN)
        if state.operator != BENCH_SCREEN:
            state.take_control(BENCH_SCREEN)
            state.answer_takeover(state.operator, hand_over=True, asked=BENCH_SCREEN)
        threading.Thread(target=self._heartbeat, name="bench-heartbeat", daemon=True).start()
        return state.start()

    def _heartbeat(self) -> None:
        from rehab_app.dashboard.heartbeat import HEARTBEAT_PERIOD_S

        while not self._closed.wait(HEARTBEAT_PERIOD_S):
            self.dashboard.state.heartbeat(BENCH_SCREEN)

    def close(self) -> None:
        self._closed.set()
        with contextlib.redirect_stdout(io.StringIO()):
            self.dashboard.close(reason="benchmark: measurement window over")


BENCH_SCREEN = 1_000_000
"""The client id the benchmark watches the dashboard as (viser's ids start at 0)."""


def open_server(session: Session, folder: pathlib.Path) -> LiveServer:
    """The server to measure: the dashboard, with ``session`` loaded."""
    return DashboardServer(session, folder)


class ClientProcess:
    """``n`` clients in a child process: raw websocket clients
    (:mod:`rehab_app.bench.ws_clients`, the default) or Chromium tabs
    (:mod:`rehab_app.bench.browser_clients`). The child prints ``connected N`` once they
    are, reads them until its input is closed, then prints a JSON report."""

    def __init__(self, url: str, n: int, module: str = "rehab_app.bench.ws_clients") -> None:
        self.n = n
        self.proc = subprocess.Popen(
            [sys.executable, "-m", module, url, str(n)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )

    def wait_connected(self, timeout_s: float) -> str | None:
        """Block until the clients report they are open; an error message otherwise."""
        stdout = self.proc.stdout
        assert stdout is not None  # Popen(stdout=PIPE)
        result: list[str] = []
        reader = threading.Thread(target=lambda: result.append(stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout_s)
        line = result[0].strip() if result else ""
        if line == f"connected {self.n}":
            return None
        return f"clients did not connect: {line or 'timeout'}"

    def finish(self) -> dict[str, Any]:
        """Close their input (they stop reading) and return what they received."""
        try:
            out, _ = self.proc.communicate(input="", timeout=15.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        for line in reversed(out.strip().splitlines()):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
        return {"error": f"no report from the clients (exit code {self.proc.returncode})"}


@dataclasses.dataclass
class LiveResult:
    """Lag of one live measurement (milliseconds) and what the clients received."""

    clients: int
    server: str
    browsers: int = 0
    measured_s: float = 0.0
    p50_ms: float = math.nan
    p99_ms: float = math.nan
    max_ms: float = math.nan
    wakeups: int = 0
    drift_ms_per_min: float = math.nan
    sampled_p99_ms: float = math.nan
    status: str = ""
    messages_per_client: list[int] = dataclasses.field(default_factory=list)
    kib_per_s_per_client: list[float] = dataclasses.field(default_factory=list)
    error: str | None = None

    def as_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def lag_drift_ms_per_min(t_s: np.ndarray, lag_s: np.ndarray) -> float:
    """Sustained change of the lag, ms per minute: the median lag of the last fifth of the
    samples minus that of the first fifth, over the time between them. Medians ignore
    isolated late wake-ups; a loop that cannot keep up shows as a steady positive drift."""
    n = len(t_s)
    if n < 5 or np.ptp(t_s) <= 0.0:
        return math.nan
    k = max(1, n // 5)
    span_s = float(np.median(t_s[-k:]) - np.median(t_s[:k]))
    change_s = float(np.median(lag_s[-k:]) - np.median(lag_s[:k]))
    return change_s / span_s * 60.0 * 1000.0


def measure_one(
    n_clients: int,
    window_s: float,
    browsers: int = 0,
    server_factory: Callable[[Session, pathlib.Path], LiveServer] = open_server,
) -> LiveResult:
    """One live measurement with ``n_clients`` websocket clients or ``browsers`` Chromium
    tabs connected (see the module docstring)."""
    session = speed_session(window_s + SESSION_MARGIN_S)
    with tempfile.TemporaryDirectory(prefix="rehab-live-") as tmp:
        server = server_factory(session, pathlib.Path(tmp))
        result = LiveResult(n_clients, server.kind, browsers=browsers)
        clients = None
        expected = n_clients + browsers
        try:
            if n_clients:
                clients = ClientProcess(server.url, n_clients)
            elif browsers:
                clients = ClientProcess(server.url.replace("ws://", "http://"), browsers,
                                        module="rehab_app.bench.browser_clients")
            if clients is not None:
                result.error = clients.wait_connected(CONNECT_TIMEOUT_S * max(browsers, 1))
                deadline = time.monotonic() + CONNECT_TIMEOUT_S
                while result.error is None and server.connected_clients() < expected:
                    if time.monotonic() > deadline:
                        result.error = (f"the server counts {server.connected_clients()} of "
                                        f"{expected} clients as connected")
                    time.sleep(0.05)
                if result.error is not None:
                    return result
            _run_window(server.start_session(), window_s, result)
        finally:
            if clients is not None:
                report = clients.finish()
                if "error" in report and result.error is None:
                    result.error = f"clients: {report['error']}"
                result.messages_per_client = report.get("messages", [])
                if result.measured_s > 0:
                    result.kib_per_s_per_client = [
                        round(b / 1024.0 / result.measured_s, 1) for b in report.get("bytes", [])
                    ]
            server.close()
    return result


def _run_window(live, window_s: float, result: LiveResult) -> None:
    """Sample the lag of a live session for ``window_s`` (or until it ends), stop it, and
    put its figures into ``result``."""
    t0 = time.perf_counter()
    times, lags = [], []
    while live.result is None and time.perf_counter() - t0 < window_s:
        time.sleep(SAMPLE_EVERY_S)
        times.append(time.perf_counter() - t0)
        lags.append(live.snapshot(0.0).lag_s)
    result.measured_s = time.perf_counter() - t0
    ran_through = live.result is None
    live.stop("benchmark: measurement window over", source="benchmark")
    final = live.wait(timeout=30.0)
    if final is None:
        result.error = "the session did not end after Stop"
        return
    stats = final.metrics.lag or {}
    result.p50_ms = 1000.0 * stats.get("p50_s", math.nan)
    result.p99_ms = 1000.0 * stats.get("p99_s", math.nan)
    result.max_ms = 1000.0 * stats.get("max_s", math.nan)
    result.wakeups = int(stats.get("samples", 0))
    result.drift_ms_per_min = lag_drift_ms_per_min(np.array(times), np.array(lags))
    if lags:
        result.sampled_p99_ms = 1000.0 * float(np.percentile(lags, 99))
    if ran_through:
        result.status = "ran the whole window"
    else:
        result.status = f"{final.status.value}: {final.reason}"


def measure_live(client_counts: list[int], window_s: float, browsers: int = 0,
                 progress: Callable[[str], None] | None = None) -> list[LiveResult]:
    """:func:`measure_one` for each client count, then with ``browsers`` tabs."""
    plan = [(n, 0) for n in client_counts] + ([(0, browsers)] if browsers else [])
    results = []
    for n, tabs in plan:
        who = f"{tabs} Chromium tab(s)" if tabs else f"{n} client(s)"
        if progress is not None:
            progress(f"  live: {who}, {window_s:g} s …")
        r = measure_one(n, window_s, browsers=tabs)
        if progress is not None:
            progress(f"  live: {who}: p99 {r.p99_ms:.2f} ms, max {r.max_ms:.1f} ms"
                     + (f" ({r.error})" if r.error else ""))
        results.append(r)
    return results


def live_markdown(results: list[LiveResult]) -> str:
    if not results:
        return "## Live loop\n\nNot measured."
    servers = sorted({r.server for r in results})
    rows = [[f"{r.browsers} tabs" if r.browsers else r.clients, f"{r.p50_ms:.3f}",
             f"{r.p99_ms:.3f}", f"{r.max_ms:.2f}",
             f"{r.sampled_p99_ms:.3f}", f"{r.drift_ms_per_min:+.4f}", f"{r.measured_s:.0f}",
             r.wakeups,
             ", ".join(f"{k:g}" for k in r.kib_per_s_per_client) or "–",
             r.error or r.status]
            for r in results]
    return "\n".join([
        "## Live loop (simulated time behind wall time)",
        "",
        "Server: " + "; ".join(servers) + ". Clients: raw websocket clients in a separate "
        "process, or headless Chromium tabs rendering the page; each counted as connected "
        "by the server before the session starts. The session runs in its own process.",
        "",
        "Lag p50/p99/max: the pacer's, after each wake-up, over the whole session; sampled "
        "p99 and drift: the session's reported lag read every 0.1 s over the window.",
        "",
        markdown_table(["clients", "lag p50 ms", "p99 ms", "max ms", "sampled p99 ms",
                        "drift ms/min", "measured s", "wake-ups", "KiB/s per client",
                        "outcome"], rows),
    ])
